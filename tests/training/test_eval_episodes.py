"""Evaluations from fixed start angles, and the per-episode figures they log (the study's reliable reach)."""

import math

import gymnasium as gym
import numpy as np
import torch

import md_envs
from md_bench.agents.dreamerv3 import DreamerV3, DreamerV3Config
from md_bench.training.evaluate import evaluate_episodes


class _FirstObs(gym.Wrapper):
    """Keeps every episode's first observation."""

    def __init__(self, env):
        super().__init__(env)
        self.firsts = []

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.firsts.append(obs)
        return obs, info


def test_episodes_start_at_the_given_angles_and_carry_the_envs_figures():
    env = _FirstObs(md_envs.make("three_ring_medium", obs_type="state", episode_length=50))
    torch.manual_seed(0)
    agent = DreamerV3(DreamerV3Config.preset("tiny"), env.observation_space, env.action_space, "cpu")
    options = [{"angle": 0.0}, {"angle": math.pi / 2}]
    result = evaluate_episodes(agent, env, 3, seed=7, device=torch.device("cpu"), reset_options=options)
    radius = env.unwrapped.geometry.centre_radii[0]
    starts = np.array([obs[:2] for obs in env.firsts])
    np.testing.assert_allclose(starts, [[radius, 0], [0, radius], [radius, 0]], atol=1e-6)  # k mod 2
    assert [s["angle"] for s in result.stats] == [0.0, math.pi / 2, 0.0]
    assert all({"ring_max", "ring2_step", "ring3_step"} <= set(s) for s in result.stats)
    assert result.lengths == [50, 50, 50]


def test_without_options_the_episodes_are_those_of_before():
    env = md_envs.make("three_ring_medium", obs_type="state", episode_length=20)
    torch.manual_seed(0)
    agent = DreamerV3(DreamerV3Config.preset("tiny"), env.observation_space, env.action_space, "cpu")
    a = evaluate_episodes(agent, env, 2, seed=3, device=torch.device("cpu"))
    b = evaluate_episodes(agent, env, 2, seed=3, device=torch.device("cpu"), reset_options=None)
    assert a.returns == b.returns and "angle" not in a.stats[0]
