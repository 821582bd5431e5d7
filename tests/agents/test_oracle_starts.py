"""The oracle ladder's start pickers: the rows they choose, by hand-checked positions."""

import io
import math

import gymnasium as gym
import numpy as np
import pytest
import torch

import md_envs
from md_bench import agents
from md_bench.agents.oracle_starts import DreamerV3StartsConfig, gateway_rows
from md_bench.errors import UserError
from md_envs.three_ring.geometry import RingGeometry

OBS = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
ACT = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)


def _polar(r, deg):
    return [r * math.cos(math.radians(deg)), r * math.sin(math.radians(deg))]


def test_gateway_rows_by_hand():
    geometry = RingGeometry(gateway_angles=(math.radians(22.5), math.radians(202.5)))  # the hard level's
    points = np.array([
        _polar(0.46, 22.5),   # gateway 1->2 centre, on wall 1
        _polar(0.55, 22.5),   # just past it into ring 2 (0.09 m)
        _polar(0.36, 22.5),   # ring 1 side, 0.10 m
        _polar(0.33, 22.5),   # ring 1 centre-ish, 0.13 m: too far
        _polar(0.70, 202.5),  # gateway 2->3 centre, on wall 2
        _polar(0.46, 202.5),  # wall 1 on the far side: closed there
        _polar(0.46, 40.0),   # 0.14 m round wall 1 from gateway 1's centre
    ])
    assert gateway_rows(points, geometry, 0.12).tolist() == [True, True, True, False, True, False, False]
    assert gateway_rows(torch.as_tensor(points), geometry, 0.12).tolist() == [True, True, True, False, True,
                                                                               False, False]


def test_the_geometry_comes_from_the_level():
    agent = _agent()
    agent.bind_env(md_envs.make("three_ring_medium", obs_type="state"))  # both gateways at 22.5 deg
    flag, _ = agent.replay_favour
    obs = np.array([[*_polar(0.70, 22.5), 0, 0], [*_polar(0.70, 202.5), 0, 0]])  # on wall 2
    assert flag(obs).tolist() == [True, False]
    with pytest.raises(UserError, match="Three-Ring"):
        agent.bind_env(gym.make("CartPole-v1"))


def _agent(algo="dreamerv3_oracle", **oracle):
    agent_cls, cfg_cls = agents.get(algo)
    cfg = cfg_cls.preset("tiny")
    for key, value in oracle.items():
        setattr(cfg.oracle, key, value)
    agent = agent_cls(cfg, OBS, ACT, "cpu")
    agent.bind_env(md_envs.make("three_ring", obs_type="state"))  # gateways at 22.5 and 202.5 deg
    return agent


def test_gateway_picks_only_gateway_rows_into_distinct_slots():
    agent = _agent(fraction=0.25)
    positions = torch.tensor([_polar(0.34, 180.0)] * 60 + [_polar(0.46, 22.5)] * 2 + [_polar(0.34, 90)] * 2)
    pick, slots = agent._oracle_rows(positions.float())
    assert len(pick) == len(slots) == 16  # 25% of 64
    assert set(pick.tolist()) <= {60, 61}
    assert len(set(slots.tolist())) == 16


def test_gateway_without_gateway_rows_replaces_nothing():
    agent = _agent()
    pick, slots = agent._oracle_rows(torch.tensor([_polar(0.34, 180.0)] * 32).float())
    assert pick.numel() == slots.numel() == 0


def test_coverage_gives_every_occupied_bin_the_same_mass():
    agent = _agent("dreamerv3_coverage", fraction=1.0)
    crowded = [_polar(0.34, 180.0)] * 90  # one bin holds 90 rows
    spread = [_polar(0.58, a) for a in range(0, 360, 36)]  # ten rows in ten bins
    positions = torch.tensor(crowded + spread).float()
    counts = np.zeros(100)
    for _ in range(200):
        pick, _ = agent._oracle_rows(positions)
        counts += np.bincount(pick.numpy(), minlength=100)
    share_crowded = counts[:90].sum() / counts.sum()
    assert abs(share_crowded - 1 / 11) < 0.02, share_crowded  # uniform over the 11 bins, not over rows


def test_update_marks_and_copies_the_oracle_starts():
    torch.manual_seed(0)
    agent = _agent(fraction=0.5)
    b, t = 2, 8
    obs = torch.zeros(b, t, 4)
    obs[..., :2] = torch.tensor(_polar(0.34, 180.0))
    obs[1, 3, :2] = torch.tensor(_polar(0.46, 22.5))  # the one gateway row: flat index 11
    batch = {"obs": obs, "action": torch.zeros(b, t, 2), "reward": torch.zeros(b, t),
             "is_first": torch.zeros(b, t, dtype=torch.bool), "is_last": torch.zeros(b, t, dtype=torch.bool),
             "is_terminal": torch.zeros(b, t, dtype=torch.bool)}
    batch["is_first"][:, 0] = True
    seen = {}
    original = agent.policy_step

    def spy(start, cont, generated):
        seen.update(start=start, generated=generated)
        return original(start, cont, generated)

    agent.policy_step = spy
    metrics = agent.update(batch)
    generated = seen["generated"]
    assert int(generated.sum()) == 8 and float(metrics["oracle/starts_replaced"]) == 0.5
    deter = seen["start"].deter
    torch.testing.assert_close(deter[generated], deter[11].expand(8, -1))


def test_start_rng_travels_in_the_state_dict():
    agent = _agent()
    agent._oracle_rows(torch.tensor([_polar(0.46, 22.5)] * 8).float())
    buffer = io.BytesIO()
    torch.save(agent.state_dict(), buffer)
    buffer.seek(0)
    other = _agent()
    other.load_state_dict(torch.load(buffer, weights_only=True))
    positions = torch.tensor([_polar(0.46, 22.5)] * 8 + [_polar(0.34, 0)] * 8).float()
    for a, b in zip(agent._oracle_rows(positions), other._oracle_rows(positions), strict=True):
        torch.testing.assert_close(a, b)


def test_pixel_observations_are_refused_in_one_line():
    with pytest.raises(UserError, match="--obs state"):
        agents.get("dreamerv3_oracle")[0](DreamerV3StartsConfig.preset("tiny"),
                                          gym.spaces.Box(0, 255, (64, 64, 3), np.uint8), ACT, "cpu")


@pytest.mark.parametrize("algo", ["dreamerv3", "dreamerv3_oracle", "dreamerv3_coverage", "md"])
def test_the_mech_preset_gives_every_arm_the_same_schedule_and_rates(algo):
    from md_bench.training.config import make_config

    cfg = make_config(algo, "three-ring-mech", "three_ring_medium")
    schedule = (cfg.replay.batch_size, cfg.replay.batch_length, cfg.run.train_ratio, cfg.run.prefill)
    assert schedule == (16, 32, 128, 1000)
    assert cfg.agent.world_model.optim.lr == 6e-4 and cfg.agent.actor_critic.critic_optim.lr == 2e-4
    assert cfg.env.obs == "state" and len(cfg.env.eval_angles) == cfg.run.eval_episodes == 8
    if algo == "md":
        assert cfg.agent.md.generator.optim.lr == 6e-4 and cfg.agent.md.relay_optim.lr == 2e-4
