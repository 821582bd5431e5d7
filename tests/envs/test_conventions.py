"""Gymnasium conventions: render_mode on every env, max_episode_steps on the specs, ids on `md-bench envs`."""

from __future__ import annotations

import gymnasium as gym
import pytest

import md_envs
from md_envs.catalog import describe_tasks, gym_id_for

THREE_RING_IDS = ["md_envs/ThreeRing-v0", "md_envs/ThreeRingState-v0", "md_envs/ThreeRingSparse-v0",
                  "md_envs/ThreeRing-Easy-v0", "md_envs/ThreeRingState-Easy-v0",
                  "md_envs/ThreeRing-Medium-v0", "md_envs/ThreeRingState-Medium-v0"]


def _episode_length(env: gym.Env) -> int:
    env.reset(seed=0)
    steps = 0
    while True:
        steps += 1
        *_, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            return steps


@pytest.mark.parametrize("env_id", THREE_RING_IDS)
def test_three_ring_specs_say_their_episode_length(env_id):
    assert gym.spec(env_id).max_episode_steps == 500


def test_the_spec_limit_is_the_episode_length_and_follows_a_longer_one():
    assert _episode_length(md_envs.make("three_ring", obs_type="state")) == 500
    assert _episode_length(md_envs.make("three_ring", obs_type="state", episode_length=700)) == 700


def test_sign_match_takes_render_mode():
    env = gym.make("md_envs/SignMatch-v0", render_mode="ansi")
    env.reset(seed=0)
    assert env.render().startswith("sign ")
    plain = gym.make("md_envs/SignMatch-v0", render_mode=None)
    plain.reset(seed=0)
    assert plain.render() is None
    with pytest.raises(md_envs.UnknownEnvError):
        gym.make("md_envs/SignMatch-v0", render_mode="human")


def test_envs_rows_name_the_id_that_gives_their_observation():
    ring = md_envs.find_task("three_ring")
    assert gym_id_for(ring, "pixels") == "md_envs/ThreeRing-v0"
    assert gym_id_for(ring, "state") == "md_envs/ThreeRingState-v0"
    assert gym_id_for(md_envs.find_task("three_ring_easy"), "state") == "md_envs/ThreeRingState-Easy-v0"
    rows = describe_tasks(md_envs.suite_tasks("three-ring")).splitlines()[1:]
    for row in rows:
        cells = row.split()
        gym_id, obs = cells[2], cells[4] if cells[3].startswith("obs_type=") else cells[3]
        env = md_envs.make(gym_id, **({"obs_type": obs} if "obs_type=" in row else {}))
        assert env.observation_space.shape == ((4,) if obs == "state" else (64, 64, 3)), row
