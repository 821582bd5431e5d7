
import gymnasium as gym
import numpy as np
import pytest
import torch

from md_bench import agents
from md_bench.agents.dreamerv3 import DreamerV3, DreamerV3Config
from md_bench.config import apply_overrides, from_dict, to_dict
from md_bench.errors import UserError

B, T = 2, 8
IMAGE = gym.spaces.Box(0, 255, (64, 64, 3), np.uint8)
VECTOR = gym.spaces.Box(-np.inf, np.inf, (5,), np.float32)
BOX = gym.spaces.Box(-1.0, 1.0, (6,), np.float32)
DISCRETE = gym.spaces.Discrete(4)
REQUIRED = ("loss/world_model", "loss/actor", "loss/critic", "kl/dyn", "kl/rep", "loss/reward", "loss/cont",
            "actor/entropy", "return/scale", "grad_norm/world_model", "grad_norm/actor", "grad_norm/critic")


def random_batch(obs_space, act_space, seed=0):
    g = torch.Generator().manual_seed(seed)
    if obs_space.dtype == np.uint8:
        obs = torch.randint(0, 256, (B, T, *obs_space.shape), generator=g, dtype=torch.uint8)
    else:
        obs = torch.randn(B, T, *obs_space.shape, generator=g)
    if isinstance(act_space, gym.spaces.Discrete):
        action = torch.randint(0, act_space.n, (B, T), generator=g)
    else:
        action = torch.rand(B, T, *act_space.shape, generator=g) * 2 - 1
    is_first = torch.zeros(B, T, dtype=torch.bool)
    is_first[:, 0] = True
    is_terminal = torch.zeros(B, T, dtype=torch.bool)
    return {"obs": obs, "action": action, "reward": torch.randn(B, T, generator=g), "is_first": is_first,
            "is_last": is_terminal.clone(), "is_terminal": is_terminal}


def make_agent(obs_space=IMAGE, act_space=BOX, seed=0, **overrides):
    torch.manual_seed(seed)
    cfg = apply_overrides(DreamerV3Config.preset("tiny"), [f"{k}={v}" for k, v in overrides.items()])
    return DreamerV3(cfg, obs_space, act_space, torch.device("cpu"))


def snapshot(module):
    return [p.detach().clone() for p in module.parameters()]


def unchanged(module, snap):
    return all(torch.equal(p, q) for p, q in zip(module.parameters(), snap, strict=True))


def test_registry_and_presets():
    assert agents.get("dreamerv3") == (DreamerV3, DreamerV3Config)
    with pytest.raises(UserError, match="unknown algo 'dreamer'; known: dreamerv3"):
        agents.get("dreamer")
    with pytest.raises(UserError, match="allowed: tiny, small, dmc, paper"):
        DreamerV3Config.preset("large")
    small, paper = DreamerV3Config.preset("small"), DreamerV3Config.preset("paper")
    rssm = small.world_model.rssm
    assert (rssm.deter, rssm.hidden, rssm.stoch, rssm.classes) == (512, 512, 32, 32)
    assert small.world_model.encoder.cnn_depth == 32 and small.world_model.reward.units == 512
    assert (paper.world_model.reward.layers, paper.world_model.reward.units) == (5, 1024)
    assert paper.actor_critic.actor.layers == paper.actor_critic.critic.layers == 2
    ac = paper.actor_critic
    assert (paper.world_model.optim.lr, ac.actor_optim.lr, ac.critic_optim.lr) == (1e-4, 3e-5, 3e-5)
    assert (paper.world_model.optim.clip, ac.actor_optim.clip, ac.critic_optim.clip) == (1000.0, 100.0, 100.0)
    assert (ac.horizon, ac.discount, ac.lam, ac.actor.entropy) == (15, 0.997, 0.95, 3e-4)


def test_config_round_trips_and_rejects_bad_choices():
    cfg = DreamerV3Config.preset("tiny")
    assert from_dict(DreamerV3Config, to_dict(cfg)) == cfg
    changed = apply_overrides(cfg, ["world_model.rssm.deter=32", "actor_critic.actor.grad_cont=reinforce"])
    assert changed.world_model.rssm.deter == 32 and changed.actor_critic.actor.grad_cont == "reinforce"
    with pytest.raises(UserError, match="precision='fp16' is not allowed; choose one of: fp32, bf16"):
        apply_overrides(cfg, ["precision=fp16"])


@pytest.mark.parametrize("obs_space,act_space,precision", [
    (IMAGE, BOX, "fp32"), (VECTOR, DISCRETE, "fp32"), (IMAGE, DISCRETE, "bf16"), (VECTOR, BOX, "bf16")])
def test_update_returns_finite_detached_scalars(obs_space, act_space, precision):
    agent = make_agent(obs_space, act_space, precision=precision)
    metrics = agent.update(random_batch(obs_space, act_space))
    rec = "loss/image" if obs_space is IMAGE else "loss/vector"
    assert set(REQUIRED) | {rec} <= set(metrics)
    for name, value in metrics.items():
        assert value.ndim == 0 and not value.requires_grad and torch.isfinite(value), name
    assert agent.updates == 1 and agent.ac.updates == 1


def test_world_model_step_leaves_actor_and_critic_alone():
    agent = make_agent()
    actor, critic = snapshot(agent.ac.actor), snapshot(agent.ac.critics)
    out = agent.wm.loss(random_batch(IMAGE, BOX))
    agent.wm_opt.step(out.loss)
    assert unchanged(agent.ac.actor, actor) and unchanged(agent.ac.critics, critic)
    assert all(p.grad is None for p in agent.ac.parameters())


@pytest.mark.parametrize("obs_space,act_space", [(IMAGE, BOX), (VECTOR, DISCRETE)])
def test_state_dict_round_trip_gives_identical_next_update(obs_space, act_space, tmp_path):
    data = random_batch(obs_space, act_space)
    agent = make_agent(obs_space, act_space)
    agent.update(data)
    torch.save(agent.state_dict(), tmp_path / "agent.pt")
    restored = make_agent(obs_space, act_space, seed=123)
    restored.load_state_dict(torch.load(tmp_path / "agent.pt", weights_only=False))
    assert restored.updates == 1 and restored.ac.updates == 1
    torch.testing.assert_close(restored.ac.normalizers["extr"].high, agent.ac.normalizers["extr"].high)
    for p, q in zip(agent.ac.slow_critics.parameters(), restored.ac.slow_critics.parameters(), strict=True):
        assert torch.equal(p, q)
    torch.manual_seed(5)
    first = agent.update(data)
    torch.manual_seed(5)
    second = restored.update(data)
    for name in first:
        assert torch.equal(first[name], second[name]), name
    for p, q in zip(agent.state_dict().values(), restored.state_dict().values(), strict=True):
        if isinstance(p, torch.Tensor):
            assert torch.equal(p, q)


def test_act_formats_and_uses_the_training_preprocessing():
    agent = make_agent(IMAGE, BOX)
    data = random_batch(IMAGE, BOX)
    state = agent.init_policy_state(B)
    torch.manual_seed(9)
    action, state = agent.act(data["obs"][:, 0], torch.ones(B, dtype=torch.bool), state)
    assert action.dtype == torch.float32 and action.shape == (B, 6) and float(action.abs().max()) <= 1.0
    torch.manual_seed(9)
    with torch.no_grad():
        post, _, _ = agent.wm.observe(data)
    torch.testing.assert_close(state.latent.logits, post.logits[:, 0])  # the training posterior at t = 0
    torch.testing.assert_close(state.action, action)
    discrete = make_agent(VECTOR, DISCRETE)
    obs = torch.randn(3, 5)
    first = torch.ones(3, dtype=torch.bool)
    index, dstate = discrete.act(obs, first, discrete.init_policy_state(3), mode=True)
    assert index.dtype == torch.int64 and index.shape == (3,) and int(index.max()) < 4
    assert torch.equal(dstate.action.argmax(-1), index)


def test_act_resets_the_carry_where_is_first():
    agent = make_agent(VECTOR, BOX)
    obs = torch.randn(2, 5)
    state = agent.init_policy_state(2)
    _, state = agent.act(obs, torch.ones(2, dtype=torch.bool), state)
    _, carried = agent.act(obs, torch.zeros(2, dtype=torch.bool), state, mode=True)
    torch.manual_seed(4)
    _, fresh = agent.act(obs, torch.tensor([True, False]), carried, mode=True)
    torch.manual_seed(4)
    _, reset = agent.act(obs, torch.ones(2, dtype=torch.bool), agent.init_policy_state(2), mode=True)
    torch.testing.assert_close(fresh.latent.deter[0], reset.latent.deter[0])
    assert not torch.allclose(fresh.latent.deter[1], reset.latent.deter[1])
