"""The study's precondition check: ring means with episode-cluster intervals, pushes, and its verdict."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

import md_envs
from md_bench.agents.dreamerv3 import DreamerV3, DreamerV3Config
from md_bench.nn.rssm import LatentState
from md_bench.study import precondition
from md_bench.study.checkpoints import LoadedRun
from md_bench.training.replay import Replay
from md_envs.three_ring.env import VELOCITY_SCALE
from md_envs.three_ring.physics import RingDynamics

TASK = "three_ring_easy"


def test_cluster_ring_means_by_hand():
    # episode 0: ring 1 values 1, 1 and ring 2 value 4; episode 1: ring 1 value 3
    values = np.array([1.0, 1.0, 4.0, 3.0])
    rings = np.array([1, 1, 2, 1])
    episode = np.array([0, 0, 0, 1])
    means = precondition.cluster_ring_means(values, rings, episode, boot=500)
    assert means.mean[0] == pytest.approx(5 / 3) and means.mean[1] == 4.0 and math.isnan(means.mean[2])
    assert means.rows == (3, 1, 0) and means.episodes == (2, 1, 0)
    assert means.diff21[0] == pytest.approx(4 - 5 / 3)
    # resampling whole episodes: ring 1's mean is 1 (episode 0 twice), 5/3 or 3 (episode 1 twice)
    assert means.lo[0] == pytest.approx(1.0) and means.hi[0] == pytest.approx(3.0)
    assert math.isnan(means.diff32[0])


class _Head:
    def __init__(self, fn):
        self.fn = fn

    def __call__(self, feat):
        return SimpleNamespace(pred=lambda: self.fn(feat))


class _PerfectModel:
    """A world model that knows Three-Ring exactly: its state is the true observation."""

    def __init__(self, env):
        base = env.unwrapped
        self.geometry, self.stiffness = base.geometry, base.attractor_stiffness
        rewards = torch.tensor(base.rewards)
        ring = lambda feat: torch.as_tensor(self.geometry.ring_of(feat[..., :2].double().numpy()))  # noqa: E731
        self.reward = _Head(lambda feat: rewards[ring(feat) - 1])
        self.critic = _Head(lambda feat: rewards[ring(feat) - 1] / (1 - 0.997))
        self.rssm = SimpleNamespace(img_step=self.img_step)
        self.dynamics = RingDynamics(self.geometry, self.stiffness)

    @staticmethod
    def _state(obs):
        zeros = torch.zeros(*obs.shape[:-1], 1, 1)
        return LatentState(obs.float(), zeros, zeros)

    def observe(self, batch):
        return self._state(batch["obs"]), None, None

    def action_input(self, action):
        return action.float()

    def decode(self, state):
        return SimpleNamespace(pred=lambda: state.deter)

    def img_step(self, state, action):
        out = []
        for o, a in zip(state.deter.numpy(), action.numpy(), strict=True):
            d = self.dynamics
            d.reset(float(o[0]), float(o[1]))
            d.set_velocity(float(o[2]) * VELOCITY_SCALE, float(o[3]) * VELOCITY_SCALE)
            x, y, vx, vy = d.step(float(a[0]), float(a[1]))
            out.append([x, y, vx / VELOCITY_SCALE, vy / VELOCITY_SCALE])
        return self._state(torch.tensor(out))


def _run_dir(tmp_path, env):
    """A run directory's replay: 2 random episodes and 2 scripted-expert ones (every ring, both gateways)."""
    replay = Replay(10_000, 1, (4,), np.float32, (2,), np.float32)
    rng = np.random.default_rng(0)
    for k in range(4):
        obs, _ = env.reset(seed=k)
        for t in range(500):
            action = env.unwrapped.expert_action() if k >= 2 else rng.uniform(-1, 1, 2)
            action = np.asarray(action, np.float32)
            next_obs, reward, _, _, _ = env.step(action)
            replay.add(0, {"obs": obs, "action": action, "reward": reward, "is_first": t == 0,
                           "is_last": t == 499, "is_terminal": False})
            obs = next_obs
    replay.flush(tmp_path / "replay")
    return {"counters": {"env_steps": 2000, "updates": 0}, "replay": replay.state_dict()}


def _patch(monkeypatch, agent, env, state):
    cfg = SimpleNamespace(algo="fixture", env=SimpleNamespace(task=TASK, obs="state"))
    monkeypatch.setattr("md_bench.study.checkpoints.load_run_agent",
                        lambda run_dir, checkpoint=None: LoadedRun(agent, cfg, env, state))


def test_a_perfect_model_passes(tmp_path, monkeypatch):
    env = md_envs.make(TASK, obs_type="state")
    state = _run_dir(tmp_path, env)
    model = _PerfectModel(env)
    agent = SimpleNamespace(wm=model, ac=SimpleNamespace(critics={"extr": model.critic}))
    _patch(monkeypatch, agent, env, state)
    result = precondition.check_run(tmp_path, boot=200)
    assert result.passed, result.checks
    assert result.reward["replay"].mean[:2] == pytest.approx((0.1, 0.4), abs=1e-6)
    assert result.push_starts > 0 and result.push_model == result.push_true
    assert result.wall_true > 0 and result.wall_model == 0


def test_an_untrained_agent_fails(tmp_path, monkeypatch):
    env = md_envs.make(TASK, obs_type="state")
    state = _run_dir(tmp_path, env)
    torch.manual_seed(0)
    agent = DreamerV3(DreamerV3Config.preset("tiny"), env.observation_space, env.action_space, "cpu").eval()
    _patch(monkeypatch, agent, md_envs.make(TASK, obs_type="state"), state)
    result = precondition.check_run(tmp_path, boot=200)
    assert not result.passed
    assert result.checks["replay holds ring-2 rows"]
    failed = [name for name, ok in result.checks.items() if not ok]
    assert any(name.startswith("reward head: ring 2 > ring 1") for name in failed)  # a zero-initialised head


def test_replay_without_ring_two_fails_on_that_line(tmp_path, monkeypatch):
    env = md_envs.make(TASK, obs_type="state")
    replay = Replay(1000, 1, (4,), np.float32, (2,), np.float32)
    obs, _ = env.reset(seed=0, options={"angle": math.pi})
    for t in range(200):
        replay.add(0, {"obs": obs, "action": np.zeros(2, np.float32), "reward": 0.1, "is_first": t == 0,
                       "is_last": False, "is_terminal": False})
        obs, *_ = env.step(np.zeros(2, np.float32))
    replay.flush(tmp_path / "replay")
    model = _PerfectModel(env)
    agent = SimpleNamespace(wm=model, ac=SimpleNamespace(critics={"extr": model.critic}))
    _patch(monkeypatch, agent, env, {"counters": {"env_steps": 200}, "replay": replay.state_dict()})
    result = precondition.check_run(tmp_path, boot=100)
    assert not result.checks["replay holds ring-2 rows"] and not result.passed
    # the expert episodes still show what the (perfect) heads know about rings 2 and 3
    assert result.reward["expert"].mean == pytest.approx((0.1, 0.4, 1.0), abs=1e-6)
