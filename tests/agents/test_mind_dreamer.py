"""Mind Dreamer: target formulas by hand, pools, which module each loss moves, ablations, exact resume."""

import copy
import math

import pytest
import torch

from md_bench import agents
from md_bench.agents import mind_dreamer as md_module
from md_bench.agents.mind_dreamer import MindDreamer, MindDreamerConfig
from md_bench.config import apply_overrides
from md_bench.errors import UserError
from md_bench.nn.contrastive import hinge, weighted_info_nce
from md_bench.nn.pools import ElitePool, FifoPool
from md_bench.nn.relay import hindsight_pairs, relay_targets
from md_bench.training import resolve_config, train
from tests.agents.test_dreamerv3_agent import BOX, DISCRETE, IMAGE, VECTOR, random_batch, snapshot, unchanged
from tests.resume import kill_and_resume
from tests.training.test_learning import FAST

# --- formulas ---------------------------------------------------------------------------------------------


def _flags(length, first=(), terminal=()):
    is_first = torch.zeros(1, length, dtype=torch.bool)
    is_terminal = torch.zeros(1, length, dtype=torch.bool)
    is_first[0, list(first)] = True
    is_terminal[0, list(terminal)] = True
    return is_first, is_terminal


def test_rvf_target_by_hand():
    # rows carry the reward of the transition into them: r_{t+i} of the paper is reward[t + i + 1]
    reward = torch.tensor([[0.0, 1.0, 2.0, 3.0, 4.0]])
    value = torch.tensor([[10.0, 20.0, 30.0, 40.0, 50.0]])
    b, t, j = torch.tensor([0, 0, 0]), torch.tensor([0, 1, 2]), torch.tensor([2, 1, 2])
    target, valid = relay_targets(reward, value, *_flags(5), b, t, j, discount=0.5)
    # (t=0, j=2): 1 + 0.5 * 2 + 0.25 * 30 = 9.5; (t=1, j=1): 2 + 0.5 * 30 = 17; (t=2, j=2): 3 + 2 + 12.5
    torch.testing.assert_close(target, torch.tensor([9.5, 17.0, 17.5]))
    assert valid.all()


def test_ruf_target_uses_the_quadratic_discount():
    shock = torch.tensor([[0.0, 1.0, 2.0, 3.0, 4.0]])
    u = torch.tensor([[10.0, 20.0, 30.0, 40.0, 50.0]])
    gamma = 0.5
    target, _ = relay_targets(shock, u, *_flags(5), torch.tensor([0]), torch.tensor([0]), torch.tensor([3]),
                              discount=gamma ** 2)
    # I_1 + g^2 I_2 + g^4 I_3 + g^6 U(s_3) = 1 + 0.25 * 2 + 0.0625 * 3 + 0.015625 * 40
    assert float(target) == pytest.approx(1 + 0.5 + 0.1875 + 0.625)


def test_relay_targets_cut_at_terminals_and_drop_pairs_across_episodes():
    reward = torch.tensor([[0.0, 1.0, 2.0, 3.0, 4.0]])
    value = torch.full((1, 5), 100.0)
    b, t, j = torch.tensor([0, 0]), torch.tensor([0, 1]), torch.tensor([2, 3])
    target, valid = relay_targets(reward, value, *_flags(5, first=[4], terminal=[2]), b, t, j, discount=0.5)
    assert float(target[0]) == pytest.approx(1 + 0.5 * 2)  # s' = s_2 is terminal: no bootstrap
    assert valid.tolist() == [True, False]  # (t=1, j=3) reaches row 4, where a new episode starts


def test_hindsight_pairs_stay_inside_the_window():
    b, t, j = hindsight_pairs(4, 16, 15, 5000, generator=torch.Generator().manual_seed(0))
    assert b.min() >= 0 and b.max() <= 3
    assert j.min() == 1 and j.max() == 15
    assert t.min() == 0 and (t + j).max() == 15
    b, t, j = hindsight_pairs(2, 8, 15, 1000, generator=torch.Generator().manual_seed(1))
    assert j.max() == 7 and (t + j).max() <= 7  # k is capped by the batch length


def test_weighted_info_nce_and_hinge_by_hand():
    pos, neg = torch.tensor([1.0]), torch.tensor([[0.0, 2.0]])
    loss = weighted_info_nce(pos, neg, torch.tensor([1.0, 0.5]), temperature=1.0)
    expected = math.log(math.e + 1.0 + 0.5 * math.e ** 2) - 1.0
    assert float(loss) == pytest.approx(expected)
    # temperature 0.1 sharpens: scores and log-weights are both divided by it
    loss = weighted_info_nce(pos, neg, torch.tensor([1.0, 0.5]), temperature=0.1)
    expected = math.log(math.exp(10.0) + 1.0 + 0.5 * math.exp(20.0)) - 10.0
    assert float(loss) == pytest.approx(expected, rel=1e-5)
    assert float(hinge(pos, neg, margin=1.0)) == pytest.approx(2.0)  # 1 - (1 - 2)
    assert float(hinge(torch.tensor([5.0]), neg, margin=1.0)) == 0.0


# --- pools ------------------------------------------------------------------------------------------------


def test_fifo_pool_is_bounded_and_drops_the_oldest():
    pool = FifoPool(3, 1)
    assert len(pool) == 0 and pool.sample(4).shape == (0, 1)
    pool.add(torch.tensor([[1.0], [2.0]]))
    pool.add(torch.tensor([[3.0], [4.0]]))
    assert len(pool) == 3
    assert sorted(pool.feats.flatten().tolist()) == [2.0, 3.0, 4.0]
    pool.add(torch.arange(10.0, 20.0)[:, None])  # bigger than the pool: its last 3 states remain
    assert sorted(pool.feats.flatten().tolist()) == [17.0, 18.0, 19.0]
    assert set(pool.sample(50).flatten().tolist()) <= {17.0, 18.0, 19.0}


def test_elite_pool_keeps_the_best_scores():
    pool = ElitePool(2, 1)
    pool.add(torch.tensor([[1.0], [2.0], [3.0]]), torch.tensor([0.1, 0.5, 0.3]))
    assert len(pool) == 2 and sorted(pool.feats.flatten().tolist()) == [2.0, 3.0]
    pool.add(torch.tensor([[4.0]]), torch.tensor([0.2]))  # worse than both: rejected
    assert sorted(pool.feats.flatten().tolist()) == [2.0, 3.0]
    pool.add(torch.tensor([[5.0]]), torch.tensor([0.4]))  # beats 0.3: replaces it
    assert sorted(pool.feats.flatten().tolist()) == [2.0, 5.0]
    assert sorted(pool.scores.tolist()) == pytest.approx([0.4, 0.5])


# --- the agent --------------------------------------------------------------------------------------------


def make_md(obs_space=VECTOR, act_space=BOX, algo="md", seed=0, **overrides):
    torch.manual_seed(seed)
    _, config_cls = agents.get(algo)
    cfg = config_cls.preset("tiny")
    cfg = apply_overrides(cfg, [f"{k}={v}" for k, v in overrides.items()])
    return MindDreamer(cfg, obs_space, act_space, torch.device("cpu"))


def test_registry_has_the_variants_and_ablations():
    for name, field, value in [("md_h5", "k", 5), ("md_h10", "k", 10), ("md_h15", "k", 15), ("md", "k", 15),
                               ("md_no_rvf", "eta", 0.0), ("md_no_ruf", "beta", 0.0),
                               ("md_no_mf", "cycle_scale", 0.0), ("md_no_mf", "dyn_scale", 0.0)]:
        agent_cls, config_cls = agents.get(name)
        assert agent_cls is MindDreamer
        assert getattr(config_cls.preset("tiny").md, field) == value, name
    paper = MindDreamerConfig.preset("paper").md
    scales = (paper.temperature, paper.contrast_scale, paper.cycle_scale, paper.dyn_scale)
    assert scales == (0.1, 1.0, 0.1, 0.01)
    assert (paper.weight_replay, paper.weight_generated, paper.weight_cross, paper.weight_elite) == (
        1.0, 0.4, 0.2, 1.2)
    relay = (paper.k, paper.target_every, paper.target_fraction, paper.eta, paper.beta)
    assert relay == (15, 100, 0.05, 1, 1)
    assert (paper.generator.enc_layers, paper.generator.dyn_layers) == (2, 2)
    with pytest.raises(UserError, match="agent.md.contrast='margin' is not allowed; choose one of: infonce"):
        apply_overrides(MindDreamerConfig.preset("tiny"), ["md.contrast=margin"]).validate()


@pytest.mark.parametrize("obs_space,act_space", [(IMAGE, BOX), (VECTOR, DISCRETE)])
def test_update_reports_every_term(obs_space, act_space):
    agent = make_md(obs_space, act_space)
    metrics = agent.update(random_batch(obs_space, act_space))
    for key in ("loss/generator", "loss/contrast", "loss/manifold", "loss/rvf", "loss/ruf",
                "loss/uncertainty", "loss/epistemic", "md/psi_generated", "md/psi_replay",
                "md/cycle_err_generated", "md/cycle_err_imagined", "md/gen_share", "loss/world_model",
                "loss/actor"):
        assert key in metrics and torch.isfinite(metrics[key]), key
    starts = agent.imagination_starts(10)
    assert starts["obs"].shape[0] == 10 and starts["generated"].dtype == bool
    assert 0 < len(agent.cross_pool) and 0 < len(agent.elite_pool)


def test_the_generator_is_the_only_module_its_losses_move():
    agent = make_md()
    batch = random_batch(VECTOR, BOX)
    agent.update(batch)  # give every module non-trivial weights first
    out, _ = agent.world_model_step(batch, learn=False)
    flat = out.post.detach().map(lambda x: x.flatten(0, 1))
    agent.zero_grad(set_to_none=True)  # the optimisers leave the last step's gradients in place
    others = {name: snapshot(m) for name, m in agent.named_children() if name != "generator"}
    gen = snapshot(agent.generator)
    agent._generator_step(flat)
    assert not unchanged(agent.generator, gen)
    for name, module in agent.named_children():
        if name != "generator":
            assert unchanged(module, others[name]), f"{name} moved under the generator's losses"
    assert all(p.grad is None for name, m in agent.named_children() if name != "generator"
               for p in m.parameters())


def test_the_generator_learns_to_raise_its_score():
    """With a fixed relay landscape Psi = V_RVF(s, s'), InfoNCE steps move generated states uphill."""
    agent = make_md(**{"md.beta": 0.0, "md.cycle_scale": 0.0, "md.dyn_scale": 0.0,
                       "md.generator.optim.lr": 3e-3})
    torch.manual_seed(1)
    with torch.no_grad():
        for p in agent.rvf_target.parameters():
            p.normal_(0.0, 0.3)
    out, _ = agent.world_model_step(random_batch(VECTOR, BOX), learn=False)
    flat = out.post.detach().map(lambda x: x.flatten(0, 1))
    before = float(agent._generator_step(flat)["md/psi_generated"])
    for _ in range(60):
        after = float(agent._generator_step(flat)["md/psi_generated"])
    assert after > before + 0.1, (before, after)


def test_uncertainty_critic_discounts_with_gamma_squared(monkeypatch):
    seen = []
    real = md_module.critic_terms

    def spy(critic, slow, normalizer, traj, reward, weight, discount, cfg):
        seen.append((discount, weight))
        return real(critic, slow, normalizer, traj, reward, weight, discount, cfg)

    monkeypatch.setattr(md_module, "critic_terms", spy)
    agent = make_md(**{"actor_critic.discount": 0.9})
    agent.update(random_batch(VECTOR, BOX))
    (discount, weight), = seen
    assert discount == pytest.approx(0.81)
    torch.testing.assert_close(weight[1] / weight[0], torch.full_like(weight[0], 0.81) * (weight[1] > 0))


ABLATIONS = [("md_no_rvf", "loss/rvf", ["rvf"]),
             ("md_no_ruf", "loss/ruf", ["ruf", "uncertainty", "epistemic"]),
             ("md_no_mf", "loss/manifold", [])]


@pytest.mark.parametrize("algo,loss,frozen", ABLATIONS)
def test_each_ablation_turns_its_term_off(algo, loss, frozen):
    agent = make_md(algo=algo)
    snaps = {name: snapshot(getattr(agent, name)) for name in frozen}
    agent.zero_grad(set_to_none=True)
    for seed in range(2):
        metrics = agent.update(random_batch(VECTOR, BOX, seed=seed))
        assert float(metrics.get(loss, torch.zeros(()))) == 0.0
    for name in frozen:
        module = getattr(agent, name)
        assert unchanged(module, snaps[name]) and all(p.grad is None for p in module.parameters()), name
    if algo == "md_no_mf":  # the generator's gradient is the contrastive one alone
        out, _ = agent.world_model_step(random_batch(VECTOR, BOX), learn=False)
        state = agent.generator(out.post.detach().map(lambda x: x.flatten(0, 1)))
        dyn, cycle = agent.manifold_terms(state)
        md = agent.cfg.md
        assert md.dyn_scale * dyn.mean() + md.cycle_scale * cycle.mean() == 0.0
    full = make_md()
    assert float(full.update(random_batch(VECTOR, BOX))[loss]) > 0.0


def test_state_dict_round_trip_continues_exactly():
    """Networks, slow copies, relay targets, pools, optimisers: a restored agent takes identical steps."""
    agent = make_md(**{"md.target_every": 2})
    for seed in range(3):
        agent.update(random_batch(VECTOR, BOX, seed=seed))
    restored = make_md(seed=7, **{"md.target_every": 2})
    restored.load_state_dict(copy.deepcopy(agent.state_dict()))  # as from disk: no shared optimiser tensors
    assert restored.updates == agent.updates == 3
    torch.testing.assert_close(restored.elite_pool.scores, agent.elite_pool.scores)
    rng = torch.get_rng_state()
    steps = [agent.update(random_batch(VECTOR, BOX, seed=s)) for s in (3, 4)]
    torch.set_rng_state(rng)
    again = [restored.update(random_batch(VECTOR, BOX, seed=s)) for s in (3, 4)]
    for a, b in zip(steps, again, strict=True):
        assert a.keys() == b.keys()
        for key in a:
            torch.testing.assert_close(a[key], b[key], msg=key)
    for (name, p), q in zip(agent.state_dict().items(), restored.state_dict().values(), strict=True):
        if isinstance(p, torch.Tensor):
            torch.testing.assert_close(p, q, msg=name)


def test_md_kill_and_resume_through_train(tmp_path, monkeypatch):
    """Killed after its checkpoint, the run resumes with the generator, relay nets, targets and pools."""
    short = ["run.steps=400", "run.checkpoint_every=300", "run.log_every=10", "agent.md.target_every=20"]
    loaded = []
    real_load = MindDreamer.load_state_dict

    def spying_load(self, state_dict, *args, **kwargs):
        loaded.append(state_dict)
        return real_load(self, state_dict, *args, **kwargs)

    monkeypatch.setattr(MindDreamer, "load_state_dict", spying_load)
    # killed at update 80, past the checkpoint at 300 env steps (50 updates)
    result = kill_and_resume(tmp_path, monkeypatch, "md", MindDreamer, FAST + short, kill_at_update=80)
    assert result.resumed.resumed_from == 300 and result.resumed.env_steps == 400
    (state,) = loaded
    assert int(state["cross_pool.count"]) > 0 and torch.isfinite(state["elite_pool.scores"]).any()
    for name in ("generator.", "rvf_target.", "ruf_target.", "uncertainty_slow.", "epistemic."):
        assert any(key.startswith(name) for key in state), name
    extra = state["_extra_state"]
    assert extra["updates"] == 50
    assert {"gen_opt", "rvf_opt", "ruf_opt", "uncertainty_opt", "epistemic_opt"} <= set(extra)
    assert all(math.isfinite(r["loss/generator"]) and math.isfinite(r["loss/rvf"]) for r in result.rows())


def test_md_learns_sign_match(tmp_path):
    """The whole MD update (half the imagination starts generated) still learns the probe task.

    At FAST's raised learning rates the probe is bimodal (the actor either reads the sign or collapses to a
    constant action): DreamerV3 learned it on 4 of seeds 0-5, MD on 1 of seeds 0-2 before the issue-14
    fixes. 200 pretraining updates (run.pretrain) let the world model see the rewards before the actor
    commits; with them MD learned on 2 of seeds 0-2 (this seed among them).
    """
    result = train(resolve_config("md", "tiny", "sign_match", FAST + ["run.pretrain=200"]), tmp_path / "run")
    assert result.status == "done"
    assert result.last_eval >= 15.0, f"eval return {result.last_eval} (optimal 20, random 0)"


# --- md_literal and the defects of the issue-14 review ------------------------------------------------------


def test_md_literal_is_the_paper_read_literally_and_md_is_unchanged():
    literal = agents.get("md_literal")[1].preset("paper").md
    assert (literal.gen_fraction, literal.wm_every, literal.score_norm) == (1.0, 2, "replay_std")
    assert literal.gen_every < literal.wm_every  # G updated more often than the world model (App. D)
    md = agents.get("md")[1].preset("paper").md
    assert (md.gen_fraction, md.wm_every, md.score_norm) == (0.5, 1, "none")
    assert agents.get("md_literal")[1].REFERENCE_PRESET == "paper"


def _flat(agent, batch):
    out, _ = agent.world_model_step(batch, learn=False)
    return out, out.post.detach().map(lambda x: x.flatten(0, 1))


def test_an_anchors_own_generated_state_is_never_its_negative(monkeypatch):
    agent = make_md(**{"md.neg_generated": 64, "md.neg_replay": 4, "md.neg_cross": 0, "md.neg_elite": 0})
    _, flat = _flat(agent, random_batch(VECTOR, BOX))
    n = agent.cfg.md.anchors
    marked = torch.arange(n, dtype=torch.float32)[:, None].expand(n, agent.wm.feat_dim)  # row i holds i
    torch.manual_seed(0)
    negs, pool, own = agent._negatives(flat, marked)
    generated = pool == 1
    assert own.shape == (n, negs.shape[0]) and not own[:, ~generated].any()
    torch.testing.assert_close(own[:, generated].float(),
                               (negs[generated, 0][None] == torch.arange(n)[:, None]).float())
    assert own.any()  # 64 draws from 64 anchors: some anchor drew its own state
    seen = {}
    real_negatives, real_nce = agent._negatives, md_module.weighted_info_nce

    def negatives(*args):
        result = real_negatives(*args)
        seen["own"] = result[2]
        return result

    def nce(pos, neg, weight, temperature):
        seen["neg"] = neg
        return real_nce(pos, neg, weight, temperature)

    monkeypatch.setattr(agent, "_negatives", negatives)
    monkeypatch.setattr(md_module, "weighted_info_nce", nce)
    agent._generator_step(flat)
    own, neg = seen["own"], seen["neg"]
    assert own.any() and torch.isneginf(neg[own]).all() and torch.isfinite(neg[~own]).all()


def test_rvf_and_ruf_have_their_own_optimiser_and_clip():
    batch = random_batch(VECTOR, BOX)
    after = []
    for shock_scale in (0.0, 1e3):  # another RUF gradient must not change RVF's clipped step
        agent = make_md(seed=0, **{"md.relay_optim.clip": 1e-3})  # a clip that is active for both
        out, _ = _flat(agent, batch)
        torch.manual_seed(5)
        metrics = agent._relay_step(out.post.detach(), batch, out.kl * shock_scale)
        grads = [p.grad.clone() for p in agent.rvf.parameters()]
        after.append((snapshot(agent.rvf), grads, snapshot(agent.ruf), metrics))
    (rvf_a, grad_a, ruf_a, ma), (rvf_b, grad_b, ruf_b, mb) = after
    assert not all(torch.equal(p, q) for p, q in zip(ruf_a, ruf_b, strict=True))
    assert all(torch.equal(p, q) for p, q in zip(grad_a, grad_b, strict=True))  # clipped by its own norm
    assert all(torch.equal(p, q) for p, q in zip(rvf_a, rvf_b, strict=True))
    assert torch.equal(ma["grad_norm/rvf"], mb["grad_norm/rvf"])
    assert not torch.equal(ma["grad_norm/ruf"], mb["grad_norm/ruf"])
    assert {id(p) for p in agent.rvf_opt.params} == {id(p) for p in agent.rvf.parameters()}
    assert {id(p) for p in agent.ruf_opt.params} == {id(p) for p in agent.ruf.parameters()}


def test_an_untrained_residual_generator_returns_its_anchor():
    agent = make_md()
    _, flat = _flat(agent, random_batch(VECTOR, BOX))
    gen = agent.generator(flat)
    torch.testing.assert_close(gen.deter, flat.deter.clamp(-0.999, 0.999), atol=1e-6, rtol=0)
    torch.testing.assert_close(gen.dist().probs, flat.dist().probs, atol=1e-6, rtol=0)
    assert all(float(layer.weight.detach().abs().max()) == 0 for layer in (agent.generator.deter_out,
                                                                  agent.generator.logits_out))


def test_the_epistemic_head_skips_the_is_first_rows():
    batch = random_batch(VECTOR, BOX)
    results = []
    for first_kl in (0.0, 1e3):  # the forced first row's KL (its prior is the initial state's)
        agent = make_md()
        out, flat = _flat(agent, batch)
        kl = out.kl.clone()
        kl[batch["is_first"]] = first_kl
        metrics = agent._epistemic_step(flat, kl.flatten(), batch["is_first"].flatten())
        results.append((snapshot(agent.epistemic), metrics["loss/epistemic"]))
    (params_a, loss_a), (params_b, loss_b) = results
    assert all(torch.equal(p, q) for p, q in zip(params_a, params_b, strict=True)) and loss_a == loss_b
    agent = make_md()
    out, flat = _flat(agent, batch)
    keep = ~batch["is_first"].flatten()
    expected = agent.epistemic(flat.feat()[keep]).loss(out.kl.flatten()[keep].float()).mean()
    got = agent._epistemic_step(flat, out.kl.flatten(), batch["is_first"].flatten())["loss/epistemic"]
    torch.testing.assert_close(got, expected.detach())


def test_a_checkpoint_with_one_relay_optimiser_still_loads():
    agent = make_md()
    agent.update(random_batch(VECTOR, BOX))
    state = copy.deepcopy(agent.state_dict())
    extra = state["_extra_state"]
    shared = torch.optim.AdamW([*agent.rvf.parameters(), *agent.ruf.parameters()])
    old = shared.state_dict()  # the pre-split layout: RVF's parameters first, then RUF's
    n = len(agent.rvf_opt.params)
    old["state"] = {**extra["rvf_opt"]["state"], **{n + i: v for i, v in extra["ruf_opt"]["state"].items()}}
    state["_extra_state"] = {k: v for k, v in extra.items() if k not in ("rvf_opt", "ruf_opt")}
    state["_extra_state"]["relay_opt"] = old
    other = make_md(seed=1)
    other.load_state_dict(state)
    for mine, theirs in ((agent.rvf_opt, other.rvf_opt), (agent.ruf_opt, other.ruf_opt)):
        for p, q in zip(mine.params, theirs.params, strict=True):
            assert torch.equal(mine.opt.state[p]["exp_avg"], theirs.opt.state[q]["exp_avg"])
