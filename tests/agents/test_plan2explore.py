"""Plan2Explore: presets, which learner sees which reward, who acts, the zero-shot phase, resume."""

import copy

import pytest
import torch

from md_bench import agents
from md_bench.agents.base import predicted_reward
from md_bench.agents.dreamerv3 import DreamerV3Config
from md_bench.agents.plan2explore import Plan2Explore, Plan2ExploreConfig, Plan2ExploreV3Config
from md_bench.config import apply_overrides, from_dict, to_dict
from md_bench.errors import UserError
from md_bench.nn.actor_critic import Trajectory
from tests.resume import kill_and_resume

from .test_dreamerv3_agent import BOX, DISCRETE, IMAGE, VECTOR, random_batch, snapshot, unchanged


def make_agent(obs_space=VECTOR, act_space=BOX, seed=0, config_cls=Plan2ExploreConfig, **overrides):
    torch.manual_seed(seed)
    cfg = apply_overrides(config_cls.preset("tiny"), [f"{k}={v}" for k, v in overrides.items()])
    return Plan2Explore(cfg, obs_space, act_space, torch.device("cpu"))


def test_registry_presets_and_validation():
    assert agents.get("plan2explore") == (Plan2Explore, Plan2ExploreConfig)
    cfg = Plan2ExploreConfig.preset("paper")
    ens = cfg.ensemble
    assert (ens.members, ens.layers, ens.units, ens.act, ens.target, ens.action_cond) == (
        10, 4, 400, "elu", "stoch", True)
    assert (ens.disagreement, cfg.intr_scale, cfg.extr_scale, cfg.acting) == ("std", 1.0, 0.0, "explore")
    assert cfg.task == cfg.explore and cfg.task.actor.dist == "trunc_normal"  # both DreamerV2 learners
    assert cfg.world_model.kl.dyn_scale == 0.8 and cfg.world_model.rssm.deter == 200
    assert from_dict(Plan2ExploreConfig, to_dict(cfg)) == cfg
    with pytest.raises(UserError, match="acting='random' is not allowed; choose one of: explore, task, mix"):
        apply_overrides(cfg, ["acting=random"])
    with pytest.raises(UserError, match="agent.explore.retnorm='x' is not allowed"):
        apply_overrides(cfg, ["explore.retnorm=x"])
    with pytest.raises(UserError, match="members must be at least 2"):
        apply_overrides(cfg, ["ensemble.members=1"])


@pytest.mark.parametrize("obs_space,act_space", [(IMAGE, BOX), (VECTOR, DISCRETE)])
def test_update_trains_every_part_with_finite_metrics(obs_space, act_space):
    agent = make_agent(obs_space, act_space)
    parts = {name: snapshot(getattr(agent, name)) for name in ("wm", "ensemble", "ac", "explore_ac")}
    metrics = agent.update(random_batch(obs_space, act_space))
    for key in ("loss/world_model", "loss/ensemble", "loss/actor", "loss/critic", "loss/explore_actor",
                "loss/explore_critic", "explore/reward/imagined", "grad_norm/ensemble"):
        assert key in metrics, key
    assert all(v.ndim == 0 and torch.isfinite(v) and not v.requires_grad for v in metrics.values())
    assert all(not unchanged(getattr(agent, name), snap) for name, snap in parts.items())
    assert float(metrics["explore/reward/imagined"]) > 0  # members disagree from their random init
    ens_params = {id(p) for p in agent.ensemble.parameters()}
    assert {id(p) for p in agent.ensemble_opt.params} == ens_params  # the optimiser holds the ensemble only


@pytest.mark.parametrize("target,action_cond,dim",
                         [("deter", False, 64), ("feat", True, 128), ("embed", True, 64)])
def test_other_ensemble_targets(target, action_cond, dim):
    agent = make_agent(**{"ensemble.target": target, "ensemble.action_cond": action_cond})
    assert agent.ensemble.net.weights[-1].shape[-1] == dim  # [K, units, out]
    assert agent.ensemble.net.weights[0].shape[1] == 128 + (6 if action_cond else 0)  # [K, feat + a, units]
    agent.update(random_batch(VECTOR, BOX))
    agent.update(random_batch(VECTOR, BOX, seed=1))


def test_the_ensemble_learns_next_latent_from_state_and_action_of_the_batch(monkeypatch):
    agent = make_agent()
    before = copy.deepcopy(agent.wm)  # the world model as the update's loss saw it
    data = random_batch(VECTOR, BOX)
    data["is_first"][1, 4] = True  # an episode starts inside row 1
    seen = {}
    real = agent.ensemble.loss

    def spy(inputs, target, mask=None):
        seen.update(inputs=inputs, target=target, mask=mask)
        return real(inputs, target, mask)

    monkeypatch.setattr(agent.ensemble, "loss", spy)
    torch.manual_seed(1)
    agent.update(data)
    torch.manual_seed(1)
    with torch.no_grad():
        post, _, _ = before.observe(data)
    feat_dim = agent.wm.feat_dim
    torch.testing.assert_close(seen["inputs"][..., :feat_dim], post.feat()[:, :-1].detach())
    torch.testing.assert_close(seen["inputs"][..., feat_dim:], data["action"][:, :-1])  # a_t taken at o_t
    torch.testing.assert_close(seen["target"], post.stoch.flatten(-2)[:, 1:])  # z_{t+1}
    assert seen["mask"].shape == (2, 7) and not bool(seen["mask"][1, 3]) and int((~seen["mask"]).sum()) == 1


def test_intrinsic_reward_reaches_only_the_exploration_learner():
    data = random_batch(VECTOR, BOX)
    results = []
    for noise in (0.0, 0.5):
        agent = make_agent()
        with torch.no_grad():
            for p in agent.ensemble.parameters():
                p.add_(noise * torch.randn_like(p))  # a different disagreement everywhere
        torch.manual_seed(7)
        metrics = agent.update(data)
        results.append((agent, metrics))
    (a, ma), (b, mb) = results
    for name in ("wm", "ac"):  # world model and task actor-critic: bit-identical
        for p, q in zip(getattr(a, name).parameters(), getattr(b, name).parameters(), strict=True):
            assert torch.equal(p, q), name
    for key in ("loss/actor", "loss/critic", "reward/imagined", "return/mean"):
        assert torch.equal(ma[key], mb[key]), key
    assert not torch.equal(ma["explore/reward/imagined"], mb["explore/reward/imagined"])
    moved = [not torch.equal(p, q) for p, q in zip(a.explore_ac.actor.parameters(),
                                                   b.explore_ac.actor.parameters(), strict=True)]
    assert all(moved)  # the exploration actor's update depends on the ensemble in every layer


def test_reward_gradient_flows_from_disagreement_to_the_exploration_actor_only():
    agent = make_agent()
    start = agent.wm.rssm.initial(4)
    actor = agent.explore_ac.actor
    states, actions = agent.wm.imagine(start, lambda s: actor(s.feat().detach()).sample(), 3)
    from md_bench.nn.actor_critic import Trajectory

    traj = Trajectory(states, states.feat(), actions, torch.ones(4, 4), torch.ones(4, 4))
    reward = agent._explore_reward(traj)
    assert reward.shape == (3, 4)
    grads = torch.autograd.grad(reward.sum(), list(actor.parameters()) + list(agent.ac.actor.parameters()),
                                allow_unused=True)
    n = len(list(actor.parameters()))
    assert all(g is not None and float(g.abs().sum()) > 0 for g in grads[:n])
    assert all(g is None for g in grads[n:])


def _act(agent, obs, first, state, mode=False, seed=3):
    torch.manual_seed(seed)
    return agent.act(obs, first, state, mode=mode)


def _expected(agent, actor, obs, first, state, sample, seed=3):
    torch.manual_seed(seed)
    with torch.no_grad():
        post, _ = agent.wm.rssm.obs_step(state.latent, state.action, agent.wm.encode(obs), first)
        dist = actor(post.feat())
        return actor.env_action(dist.sample() if sample else dist.mode)


def test_exploration_policy_collects_and_the_task_policy_is_evaluated():
    obs, first = torch.randn(3, 5), torch.ones(3, dtype=torch.bool)
    agent = make_agent()
    state = agent.init_policy_state(3)
    action, new = _act(agent, obs, first, state)
    torch.testing.assert_close(action, _expected(agent, agent.explore_ac.actor, obs, first, state, True))
    assert bool(new.explore.all()) and agent.policy_steps == 3
    action, _ = _act(agent, obs, first, state, mode=True)  # the evaluation path
    torch.testing.assert_close(action, _expected(agent, agent.ac.actor, obs, first, state, False))
    assert agent.policy_steps == 3  # evaluation steps do not count
    task = make_agent(acting="task")
    action, new = _act(task, obs, first, state)
    torch.testing.assert_close(action, _expected(task, task.ac.actor, obs, first, state, True))
    assert not bool(new.explore.any())


def test_mix_draws_the_policy_per_episode_and_explore_until_hands_over():
    obs = torch.randn(4, 5)
    agent = make_agent(acting="mix", mix_explore=0.5)
    torch.manual_seed(0)
    _, state = agent.act(obs, torch.ones(4, dtype=torch.bool), agent.init_policy_state(4))
    flags = state.explore.clone()
    for _ in range(3):  # no episode starts: every env keeps its policy
        _, state = agent.act(obs, torch.zeros(4, dtype=torch.bool), state)
        assert torch.equal(state.explore, flags)
    always = make_agent(acting="mix", mix_explore=1.0)
    _, s = always.act(obs, torch.ones(4, dtype=torch.bool), always.init_policy_state(4))
    assert bool(s.explore.all())
    few_shot = make_agent(explore_until=8)
    state = few_shot.init_policy_state(4)
    for step in range(3):
        _, state = few_shot.act(obs, torch.zeros(4, dtype=torch.bool), state)
        assert bool(state.explore.all()) == (step < 2)  # 8 policy steps of exploration, then the task policy


def test_zero_shot_phase_hides_rewards_from_the_agent():
    data = random_batch(VECTOR, BOX)
    agent = make_agent(reward_free_until=1, **{"world_model.optim.weight_decay": 0.0})
    reward_head, task = snapshot(agent.wm.reward), snapshot(agent.ac)
    metrics = agent.update(data)
    assert unchanged(agent.wm.reward, reward_head) and unchanged(agent.ac, task) and agent.ac.updates == 0
    assert "loss/actor" not in metrics and "loss/explore_actor" in metrics
    assert agent.wm.cfg.reward_scale == 1.0  # the hidden phase left the config as it was
    metrics = agent.update(data)  # rewards visible from update reward_free_until on
    assert not unchanged(agent.wm.reward, reward_head) and agent.ac.updates == 1 and "loss/actor" in metrics


def test_state_dict_round_trip_restores_ensemble_learners_and_counters(tmp_path):
    data = random_batch(VECTOR, BOX)
    agent = make_agent()
    agent.update(data)
    agent.act(torch.randn(2, 5), torch.ones(2, dtype=torch.bool), agent.init_policy_state(2))
    torch.save(agent.state_dict(), tmp_path / "agent.pt")
    restored = make_agent(seed=123)
    restored.load_state_dict(torch.load(tmp_path / "agent.pt", weights_only=False))
    assert (restored.updates, restored.policy_steps, restored.explore_ac.updates) == (1, 2, 1)
    torch.manual_seed(5)
    first = agent.update(data)
    torch.manual_seed(5)
    second = restored.update(data)
    for name in first:
        assert torch.equal(first[name], second[name]), name
    for (key, p), q in zip(agent.state_dict().items(), restored.state_dict().values(), strict=True):
        if isinstance(p, torch.Tensor):
            assert torch.equal(p, q), key


FAST = ["run.steps=300", "run.checkpoint_every=150", "run.eval_every=150", "run.eval_episodes=1",
        "run.prefill=50", "run.train_ratio=16", "replay.batch_size=4", "replay.batch_length=8",
        "agent.task.horizon=5", "agent.explore.horizon=5", "run.log_every=10", "run.tensorboard=false",
        "run.progress=false"]


def test_plan2explore_kill_and_resume(tmp_path, monkeypatch):
    # killed at update 80, past the checkpoint at 150 env steps (50 updates)
    result = kill_and_resume(tmp_path, monkeypatch, "plan2explore", Plan2Explore, FAST, kill_at_update=80)
    resumed, reference, meta, rows = result.resumed, result.reference, result.meta(), result.rows()
    assert resumed.resumed_from == 150 and resumed.env_steps == 300 and reference.env_steps == 300
    assert all("loss/ensemble" in r and "loss/explore_actor" in r for r in rows)
    sd = torch.load(tmp_path / "run" / "checkpoint" / "agent.pt", weights_only=False)
    ref_sd = torch.load(tmp_path / "reference" / "checkpoint" / "agent.pt", weights_only=False)
    updates = meta["updates"]
    assert sd["_extra_state"]["updates"] == updates  # counted on from the checkpoint, not from 0
    steps, ref_steps = sd["_extra_state"]["policy_steps"], ref_sd["_extra_state"]["policy_steps"]
    assert ref_steps >= 250 and abs(steps - ref_steps) <= 2  # the few-shot clock survived (reset rows aside)
    # Adam's step count = all updates: the ensemble's and both learners' moments survived the kill.
    optimisers = [sd["_extra_state"]["ensemble_opt"], sd["ac._extra_state"]["actor_opt"],
                  sd["ac._extra_state"]["critic_opt"], sd["explore_ac._extra_state"]["actor_opt"],
                  sd["explore_ac._extra_state"]["critic_opt"]]
    for opt in optimisers:
        assert {int(s["step"]) for s in opt["state"].values()} == {updates}


# --- the two variants: plan2explore (Sekar et al. on V2), plan2explore_v3 (DreamerV3's 2023 code) ---------


def test_plan2explore_v3_is_dreamerv3s_2023_explorer():
    assert agents.get("plan2explore_v3") == (Plan2Explore, Plan2ExploreV3Config)
    cfg = Plan2ExploreV3Config.preset("dmc")
    v3 = DreamerV3Config.preset("dmc")
    assert cfg.world_model == v3.world_model and cfg.task == v3.actor_critic == cfg.explore  # V3 backbone
    ens = cfg.ensemble
    assert (ens.members, ens.layers, ens.units, ens.norm, ens.act, ens.target, ens.action_cond) == (
        8, 2, 512, "layer", "silu", "stoch", True)  # disag_models 8, disag_head under dmc_vision
    assert (ens.optim.lr, ens.optim.eps, ens.optim.clip, ens.disagreement) == (1e-4, 1e-5, 100.0, "std")
    scales = (cfg.extr_scale, cfg.intr_scale, cfg.explore_critics, cfg.acting)
    assert scales == (1.0, 0.1, "separate", "explore")  # expl_rewards {extr: 1.0, disag: 0.1}, expl_until 0
    assert Plan2ExploreV3Config.preset("paper").ensemble.units == 1024  # V3-23's default disag_head
    assert from_dict(Plan2ExploreV3Config, to_dict(cfg)) == cfg
    v2 = Plan2ExploreConfig.preset("dmc")
    assert (v2.extr_scale, v2.intr_scale, v2.explore_critics) == (0.0, 1.0, "summed")
    with pytest.raises(UserError, match="intr_scale and agent.extr_scale must be >= 0, not both 0"):
        apply_overrides(v2, ["intr_scale=0"])


def _trajectory(agent, n=4, horizon=3):
    start = agent.wm.rssm.initial(n)
    actor = agent.explore_ac.actor
    states, actions = agent.wm.imagine(start, lambda s: actor(s.feat().detach()).sample(), horizon)
    return Trajectory(states, states.feat(), actions, torch.ones(horizon + 1, n), torch.ones(horizon + 1, n))


@pytest.mark.parametrize("config_cls,streams", [(Plan2ExploreConfig, {"intr": 1.0}),
                                                (Plan2ExploreV3Config, {"extr": 1.0, "intr": 0.1})])
def test_which_explorer_critic_sees_which_reward(config_cls, streams):
    agent = make_agent(config_cls=config_cls)
    assert agent.explore_ac.scales == streams and set(agent.explore_ac.critics) == set(streams)
    assert agent.ac.scales == {"extr": 1.0}  # the task learner: the reward head only, in both
    traj = _trajectory(agent)
    fns = agent._explore_reward_fns()
    assert set(fns) == set(streams)
    with torch.no_grad():
        disag = agent.ensemble.reward(torch.cat([traj.feat[:-1], traj.action[:-1]], -1))
        task = predicted_reward(agent.wm, traj.feat)
        # V2: one critic on 1.0 x disagreement + 0.0 x reward head; V3-23: a critic per reward, their
        # advantages weighted 1.0 / 1.1 and 0.1 / 1.1 by ActorCritic
        torch.testing.assert_close(fns["intr"](traj), disag)
        if "extr" in streams:
            torch.testing.assert_close(fns["extr"](traj), task)


def test_v3_explorer_extrinsic_critic_is_blind_to_the_ensemble():
    data = random_batch(VECTOR, BOX)
    runs = []
    for noise in (0.0, 0.5):
        agent = make_agent(config_cls=Plan2ExploreV3Config)
        with torch.no_grad():
            for p in agent.ensemble.parameters():
                p.add_(noise * torch.randn_like(p))
        torch.manual_seed(7)
        runs.append((agent, agent.update(data)))
    (a, ma), (b, mb) = runs

    def equal(x, y):
        return all(torch.equal(p, q) for p, q in zip(x.parameters(), y.parameters(), strict=True))

    assert equal(a.wm, b.wm) and equal(a.ac, b.ac)  # world model and task learner: no disagreement
    assert equal(a.explore_ac.critics["extr"], b.explore_ac.critics["extr"])  # the explorer's extr critic
    assert not equal(a.explore_ac.critics["intr"], b.explore_ac.critics["intr"])  # sees the disagreement
    assert not equal(a.explore_ac.actor, b.explore_ac.actor)  # the actor sees both
    assert torch.equal(ma["explore/reward/imagined_extr"], mb["explore/reward/imagined_extr"])
    assert not torch.equal(ma["explore/reward/imagined_intr"], mb["explore/reward/imagined_intr"])


def test_run_json_says_which_policy_each_curve_comes_from():
    curves = Plan2ExploreConfig.preset("tiny").curve_policies()
    assert curves == {"eval.csv": "mode of the task policy", "scores.csv": "sampled exploration policy"}
    few_shot = apply_overrides(Plan2ExploreConfig.preset("tiny"), ["explore_until=5000"]).curve_policies()
    assert few_shot["scores.csv"] == "sampled exploration policy; the task policy after 5000 policy steps"
