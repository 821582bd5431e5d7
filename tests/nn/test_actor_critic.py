import copy
import math

import pytest
import torch

from md_bench.nn.actor_critic import Actor, ActorConfig, ActorCritic, ActorCriticConfig
from md_bench.nn.heads import HeadConfig

H = 4


@pytest.fixture
def make_learner(make_model, make_batch):
    def setup(discrete: bool, grad: str | None = None, rewards=None, seed: int = 0):
        wm = make_model(False, discrete, seed)
        actor = ActorConfig(units=16, layers=1)
        if grad:
            actor.grad_cont = actor.grad_disc = grad
        cfg = ActorCriticConfig(actor=actor, critic=HeadConfig(units=16, layers=1), horizon=H)
        ac = ActorCritic(cfg, wm.feat_dim, wm.action_dim, discrete, rewards=rewards)
        data = make_batch(False, discrete, seed)
        out = wm.loss(data)
        start = out.post.detach().map(lambda x: x.flatten(0, 1))
        start_cont = 1.0 - data["is_terminal"].float().flatten()
        return wm, ac, start, start_cont

    return setup


def task_reward(wm):
    return lambda traj: wm.reward(traj.feat[1:]).pred()


def randomise_reward_head(wm):
    torch.manual_seed(7)
    with torch.no_grad():
        wm.reward.out.weight.normal_(0, 1.0)


def snapshot(module):
    return {k: v.detach().clone() for k, v in module.state_dict().items() if isinstance(v, torch.Tensor)}


def same(module, snap):
    now = snapshot(module)
    return all(torch.equal(now[k], snap[k]) for k in snap)


def test_continuous_actor_distribution():
    actor = Actor(6, 2, False, ActorConfig(units=8, layers=1))
    raw = torch.tensor([[0.3, -2.0, -1e4, 1e4]])
    dist = actor.dist(raw)
    torch.testing.assert_close(dist.mean, torch.tanh(torch.tensor([[0.3, -2.0]])))
    torch.testing.assert_close(dist.std, torch.tensor([[0.1, 1.0]]))
    at_zero = actor.dist(torch.zeros(1, 4)).std
    torch.testing.assert_close(at_zero, torch.full((1, 2), 0.9 / (1 + math.exp(-2)) + 0.1))
    torch.testing.assert_close(actor.env_action(torch.tensor([[1.7, -0.2]])), torch.tensor([[1.0, -0.2]]))
    disc = Actor(6, 3, True, ActorConfig(units=8, layers=1))
    assert torch.equal(disc.env_action(torch.tensor([[0.0, 1.0, 0.0]])), torch.tensor([1]))
    probs = disc.dist(torch.tensor([[100.0, 0.0, 0.0]])).probs
    torch.testing.assert_close(probs[0, 1], torch.tensor(0.01 / 3))


@pytest.mark.parametrize("discrete", [False, True])
def test_trajectory_weights_and_shapes(discrete, make_learner):
    wm, ac, start, start_cont = make_learner(discrete)
    traj, metrics = ac.update(wm, start, start_cont, {"extr": task_reward(wm)})
    n = start.deter.shape[0]
    assert traj.feat.shape == (H + 1, n, wm.feat_dim) and traj.action.shape == (H + 1, n, wm.action_dim)
    torch.testing.assert_close(traj.cont[0], start_cont)
    assert set(traj.cont.unique().tolist()) <= {0.0, 1.0}  # the continue head's mode
    torch.testing.assert_close(traj.weight, torch.cumprod(0.997 * traj.cont, 0) / 0.997)
    assert all(v.ndim == 0 and torch.isfinite(v) for v in metrics.values())


@pytest.mark.parametrize("discrete,grad", [(False, "backprop"), (False, "reinforce"), (True, "reinforce")])
def test_actor_step_changes_only_the_actor(discrete, grad, make_learner):
    wm, ac, start, start_cont = make_learner(discrete, grad)
    randomise_reward_head(wm)
    before_wm, before_critic, before_slow = snapshot(wm), snapshot(ac.critics), snapshot(ac.slow_critics)
    before_actor = snapshot(ac.actor)
    ac.critic_opt.step = lambda loss, retain_graph=False: torch.zeros(())  # isolate the actor's step
    ac.update(wm, start, start_cont, {"extr": task_reward(wm)})
    assert same(wm, before_wm) and same(ac.critics, before_critic) and same(ac.slow_critics, before_slow)
    assert not same(ac.actor, before_actor)
    assert all(p.grad is None for p in wm.parameters())
    assert all(p.grad is None for p in ac.critics.parameters())


@pytest.mark.parametrize("discrete,grad", [(False, "backprop"), (True, "reinforce")])
def test_critic_step_changes_only_the_critic_and_the_slow_critic_follows_by_ema(discrete, grad, make_learner):
    wm, ac, start, start_cont = make_learner(discrete, grad)
    randomise_reward_head(wm)
    before_wm, before_actor, before_slow = snapshot(wm), snapshot(ac.actor), snapshot(ac.slow_critics["extr"])
    before_critic = snapshot(ac.critics)
    ac.actor_opt.step = lambda loss, retain_graph=False: torch.zeros(())  # isolate the critic's step
    ac.update(wm, start, start_cont, {"extr": task_reward(wm)})
    assert same(wm, before_wm) and same(ac.actor, before_actor) and not same(ac.critics, before_critic)
    assert all(p.grad is None for p in wm.parameters())
    critic = snapshot(ac.critics["extr"])
    for name, slow in snapshot(ac.slow_critics["extr"]).items():
        torch.testing.assert_close(slow, before_slow[name] + 0.02 * (critic[name] - before_slow[name]))
    assert all(not p.requires_grad and p.grad is None for p in ac.slow_critics.parameters())


@pytest.mark.parametrize("grad", ["backprop", "reinforce"])
def test_actor_gradient_comes_from_the_reward_through_imagination(grad, make_learner):
    wm, ac, start, start_cont = make_learner(False, grad)
    ac.cfg.actor.entropy = 0.0
    _, zero = ac.update(wm, start, start_cont, {"extr": task_reward(wm)})
    assert float(zero["grad_norm/actor"]) == 0.0  # zero reward and critic outputs: nothing to learn from
    randomise_reward_head(wm)
    _, some = ac.update(wm, start, start_cont, {"extr": task_reward(wm)})
    assert float(some["grad_norm/actor"]) > 0.0
    assert float(ac.normalizers["extr"].high - ac.normalizers["extr"].low) > 0.0


def test_two_reward_streams_get_their_own_critics_and_normalisers(make_learner):
    wm, ac, start, start_cont = make_learner(False, rewards={"extr": 1.0, "expl": 0.1})
    assert set(ac.critics) == set(ac.slow_critics) == set(ac.normalizers) == {"extr", "expl"}
    rewards = {"extr": task_reward(wm), "expl": lambda traj: traj.feat[1:].pow(2).mean(-1)}
    _, metrics = ac.update(wm, start, start_cont, rewards)
    assert {"return/scale_extr", "return/scale_expl", "loss/critic", "loss/actor"} <= set(metrics)
    assert float(ac.normalizers["expl"].high) > 0.0 and float(ac.normalizers["extr"].high) == 0.0


def test_state_dict_carries_optimisers_and_counter(make_learner):
    wm, ac, start, start_cont = make_learner(True)
    ac.update(wm, start, start_cont, {"extr": task_reward(wm)})
    state = copy.deepcopy(ac.state_dict())
    assert state["_extra_state"]["updates"] == 1 and state["_extra_state"]["actor_opt"]["state"]
    _, other, _, _ = make_learner(True, seed=1)
    other.load_state_dict(state)
    assert other.updates == 1
    for a, b in zip(ac.parameters(), other.parameters(), strict=True):
        assert torch.equal(a, b)
    key = next(iter(ac.actor_opt.opt.state))
    idx = ac.actor_opt.params.index(key)
    assert torch.equal(other.actor_opt.opt.state[other.actor_opt.params[idx]]["exp_avg"],
                       ac.actor_opt.opt.state[key]["exp_avg"])
