"""Three-Ring env: conformance, determinism, physics by hand, rewards, info, and the random-vs-expert gap."""

from __future__ import annotations

import math
import pickle
import subprocess
import sys
import time
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from md_envs.errors import UnknownEnvError
from md_envs.three_ring import RingGeometry, ThreeRingEnv, expert_action
from md_envs.three_ring.env import RING_REWARDS, SPARSE_RING_REWARDS, VELOCITY_SCALE
from md_envs.three_ring.physics import ATTRACTOR_STIFFNESS, MAX_FORCE
from md_envs.three_ring.render import BALL_COLOUR

GEOMETRY = RingGeometry()
GATE_1 = GEOMETRY.gateway_angles[0]


def _radial(angle: float, magnitude: float) -> np.ndarray:
    """A constant push of ``magnitude`` (in units of MAX_FORCE) pointing outward at ``angle``."""
    return np.array([magnitude * math.cos(angle), magnitude * math.sin(angle)], dtype=np.float32)


def _rollout(env: ThreeRingEnv, seed: int, actions: np.ndarray) -> tuple[list, list, list]:
    obs, info = env.reset(seed=seed)
    observations, rewards, infos = [obs], [], [info]
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        rewards.append(reward)
        infos.append(info)
    return observations, rewards, infos


def _same(a: tuple[list, list, list], b: tuple[list, list, list]) -> bool:
    obs_a, rew_a, info_a = a
    obs_b, rew_b, info_b = b
    return (
        all(np.array_equal(x, y) for x, y in zip(obs_a, obs_b, strict=True))
        and rew_a == rew_b
        and all(
            x["ring"] == y["ring"]
            and np.array_equal(x["position"], y["position"])
            and np.array_equal(x["first_reach"], y["first_reach"])
            for x, y in zip(info_a, info_b, strict=True)
        )
    )


@pytest.mark.parametrize("obs_type", ["pixels", "state"])
def test_gymnasium_env_checker_passes_without_warnings(obs_type):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(ThreeRingEnv(obs_type=obs_type, render_mode="rgb_array"), skip_render_check=False)
    # The only warning: a bare env has no spec, so the checker cannot try other render modes.
    assert [str(w.message) for w in caught if "spec" not in str(w.message)] == []


def test_spaces_and_state_observation_scaling():
    pixels, state = ThreeRingEnv(), ThreeRingEnv(obs_type="state")
    assert pixels.action_space == gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)
    assert pixels.observation_space == gymnasium.spaces.Box(0, 255, (64, 64, 3), np.uint8)
    assert state.observation_space == gymnasium.spaces.Box(-1.0, 1.0, (4,), np.float32)
    obs, info = state.reset(seed=0, options={"angle": 0.0})
    np.testing.assert_allclose(obs, [0.34, 0.0, 0.0, 0.0], atol=1e-7)  # ring 1's centre line, at rest
    for action in np.random.default_rng(0).uniform(-1, 1, (50, 2)).astype(np.float32):
        obs, _, _, _, info = state.step(action)
        assert obs in state.observation_space
    np.testing.assert_array_equal(obs[:2], info["position"])  # field half size is 1 m
    x, y, vx, vy = state._state
    np.testing.assert_allclose(obs[2:], np.array([vx, vy]) / VELOCITY_SCALE, rtol=1e-6)


def test_action_repeat_is_one_and_visible_through_wrappers():
    env = gymnasium.wrappers.ClipAction(ThreeRingEnv(obs_type="state"))
    assert ThreeRingEnv.action_repeat == 1
    assert env.get_wrapper_attr("action_repeat") == 1


def test_same_seed_same_trajectory_in_two_envs():
    actions = np.random.default_rng(1).uniform(-1, 1, (200, 2)).astype(np.float32)
    for obs_type in ("pixels", "state"):
        a = _rollout(ThreeRingEnv(obs_type=obs_type), 5, actions)
        b = _rollout(ThreeRingEnv(obs_type=obs_type), 5, actions)
        assert _same(a, b)
    other = _rollout(ThreeRingEnv(obs_type="state"), 6, actions)
    assert not np.array_equal(other[0][0], b[0][0])  # the seed draws the start angle


def test_reset_forgets_earlier_episodes_even_after_wall_contact():
    actions = np.random.default_rng(2).uniform(-1, 1, (200, 2)).astype(np.float32)
    used = ThreeRingEnv(obs_type="state")
    used.reset(seed=0, options={"angle": 0.0})
    for _ in range(30):  # ends just as the ball hits wall 1, while pymunk is correcting the overlap
        used.step(_radial(GATE_1 + math.pi / 2, 1.0))
    assert _same(_rollout(used, 9, actions), _rollout(ThreeRingEnv(obs_type="state"), 9, actions))


def test_pickled_copy_continues_identically():
    env = ThreeRingEnv(obs_type="pixels")
    env.reset(seed=4)
    for _ in range(30):
        env.step(_radial(1.0, 1.0))  # ends pressed on wall 1: the copy must carry the contact
    copy = pickle.loads(pickle.dumps(env))
    actions = np.random.default_rng(3).uniform(-1, 1, (50, 2)).astype(np.float32)
    for action in actions:
        a, b = env.step(action), copy.step(action)
        assert np.array_equal(a[0], b[0]) and a[1:4] == b[1:4]
        assert np.array_equal(a[4]["position"], b[4]["position"])


def test_attractor_equilibrium_and_gateway_threshold():
    """At the gateway a constant outward push a settles where the spring balances it: k (r - c1) = F a."""
    env = ThreeRingEnv(obs_type="state")
    c1 = GEOMETRY.centre_radii[0]
    env.reset(seed=0, options={"angle": GATE_1})
    for _ in range(200):
        _, _, _, _, info = env.step(_radial(GATE_1, 0.4))
    assert info["ring"] == 1
    assert np.hypot(*info["position"]) == pytest.approx(c1 + MAX_FORCE * 0.4 / ATTRACTOR_STIFFNESS, abs=1e-4)
    # The edge of ring 1 is 0.12 m out, where the pull is 1.2 N: a push of 0.6 x 2.4 N = 1.44 N passes.
    env.reset(seed=0, options={"angle": GATE_1})
    for _ in range(200):
        _, _, _, _, info = env.step(_radial(GATE_1, 0.6))
    assert info["ring"] == 2  # and, pushed on at 22.5 deg, it rests on wall 2 (its gateway is opposite)
    contact = GEOMETRY.wall_radii[2] - GEOMETRY.wall_half_thickness - GEOMETRY.ball_radius
    assert np.hypot(*info["position"]) == pytest.approx(contact, abs=2e-3)


def test_wall_stops_a_full_push_away_from_the_gateway():
    env = ThreeRingEnv(obs_type="state")
    angle = GATE_1 + math.pi / 2
    env.reset(seed=0, options={"angle": angle})
    for _ in range(200):
        _, _, _, _, info = env.step(_radial(angle, 1.0))
    contact = GEOMETRY.wall_radii[1] - GEOMETRY.wall_half_thickness - GEOMETRY.ball_radius
    assert info["ring"] == 1
    assert np.hypot(*info["position"]) == pytest.approx(contact, abs=2e-3)


def test_rewards_per_ring_dense_and_sparse_along_an_expert_episode():
    dense, sparse = ThreeRingEnv(obs_type="state"), ThreeRingEnv(obs_type="state", sparse=True)
    dense.reset(seed=11)
    sparse.reset(seed=11)
    rings = []
    for _ in range(500):
        action = dense.expert_action()
        _, r_dense, _, _, info = dense.step(action)
        _, r_sparse, _, _, info_sparse = sparse.step(action)
        assert info_sparse["ring"] == info["ring"]  # the reward variant does not change the dynamics
        assert r_dense == RING_REWARDS[info["ring"] - 1]
        assert r_sparse == SPARSE_RING_REWARDS[info["ring"] - 1]
        rings.append(info["ring"])
    assert set(rings) == {1, 2, 3}
    assert RING_REWARDS == (0.1, 0.4, 1.0) and SPARSE_RING_REWARDS == (0.0, 0.0, 1.0)


def test_info_keys_and_first_reach_match_the_ring_sequence():
    env = ThreeRingEnv(obs_type="state")
    _, info = env.reset(seed=2)
    assert set(info) == {"ring", "position", "first_reach"}
    assert info["ring"] == 1 and isinstance(info["ring"], int)
    assert info["position"].dtype == np.float32 and info["position"].shape == (2,)
    assert info["first_reach"].dtype == np.int64 and info["first_reach"].tolist() == [0, -1, -1]
    rings = [1]
    for _ in range(500):
        _, _, _, _, info = env.step(env.expert_action())
        rings.append(info["ring"])
    assert info["ring"] == int(GEOMETRY.ring_of(info["position"]))
    assert info["first_reach"].tolist() == [rings.index(k) for k in (1, 2, 3)]


def test_truncates_at_episode_length_and_never_terminates():
    env = ThreeRingEnv(obs_type="state", episode_length=7)
    env.reset(seed=0)
    flags = [env.step(np.zeros(2, np.float32))[2:4] for _ in range(7)]
    assert flags == [(False, False)] * 6 + [(False, True)]


def test_expert_reaches_ring_3_in_one_episode_for_most_seeds():
    env = ThreeRingEnv(obs_type="state")
    reached = 0
    for seed in range(20):
        env.reset(seed=seed)
        truncated = False
        while not truncated:
            _, _, _, truncated, info = env.step(env.expert_action())
        reached += info["first_reach"][2] >= 0
    assert reached >= 19


def test_module_expert_matches_method():
    env = ThreeRingEnv(obs_type="state")
    env.reset(seed=0)
    for _ in range(20):
        env.step(env.expert_action())
    x, y, vx, vy = env._state
    expected = expert_action(np.array([x, y]), np.array([vx, vy]), GEOMETRY)
    np.testing.assert_array_equal(env.expert_action(), expected)


def test_random_policy_stays_in_ring_1():
    env = ThreeRingEnv(obs_type="state")
    rng = np.random.default_rng(0)
    episodes = 100_000 // env.episode_length
    reached_2 = reached_3 = 0
    for seed in range(episodes):
        env.reset(seed=seed)
        for action in rng.uniform(-1, 1, (env.episode_length, 2)).astype(np.float32):
            info = env.step(action)[-1]
        reached_2 += info["first_reach"][1] >= 0
        reached_3 += info["first_reach"][2] >= 0
    assert reached_3 == 0
    assert reached_2 <= 0.05 * episodes


def test_geometry_ring_of_and_to_pixel():
    assert GEOMETRY.centre_radii == pytest.approx((0.34, 0.58, 0.82))
    np.testing.assert_array_equal(GEOMETRY.ring_of([[0.34, 0.0], [0.0, -0.58], [-0.82, 0.0]]), [1, 2, 3])
    corners = GEOMETRY.to_pixel([[-1.0, 1.0], [0.0, 0.0], [1.0, -1.0]], 64)
    np.testing.assert_allclose(corners, [[0, 0], [32, 32], [64, 64]])  # top-left, centre, bottom-right
    assert GEOMETRY.gateway_half_angle(0) == pytest.approx(0.12 / 0.46)


def test_ball_is_drawn_where_to_pixel_says():
    env = ThreeRingEnv(obs_type="pixels")
    for angle in (0.3, 2.0, 4.0):
        obs, info = env.reset(seed=0, options={"angle": angle})
        col, row = GEOMETRY.to_pixel(info["position"], 64)
        np.testing.assert_array_equal(obs[int(row), int(col)], BALL_COLOUR)
        far = GEOMETRY.to_pixel(-info["position"], 64).astype(int)  # the opposite side of ring 1
        assert not np.array_equal(obs[far[1], far[0]], BALL_COLOUR)


def test_render_modes():
    env = ThreeRingEnv(obs_type="state", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (256, 256, 3) and frame.dtype == np.uint8
    assert ThreeRingEnv.metadata == {"render_modes": ["rgb_array"], "render_fps": 20}
    assert ThreeRingEnv(obs_type="state").render() is None


def test_bad_arguments_raise_one_line_errors():
    with pytest.raises(UnknownEnvError, match="allowed: pixels, state"):
        ThreeRingEnv(obs_type="rgb")
    with pytest.raises(UnknownEnvError, match="allowed: rgb_array"):
        ThreeRingEnv(render_mode="human")
    with pytest.raises(ValueError, match="positive integer"):
        ThreeRingEnv(episode_length=0)


def test_registered_ids():
    import md_envs

    if "md_envs/ThreeRing-v0" not in gymnasium.registry:
        pytest.skip("md_envs does not register the Three-Ring ids yet")
    env = gymnasium.make("md_envs/ThreeRing-v0")
    assert env.reset(seed=0)[0].shape == (64, 64, 3)
    assert env.get_wrapper_attr("action_repeat") == md_envs.action_repeat(env) == 1
    state = gymnasium.make("md_envs:md_envs/ThreeRingState-v0")
    assert state.reset(seed=0)[0].shape == (4,)
    assert gymnasium.make("md_envs/ThreeRingSparse-v0").unwrapped.sparse
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gymnasium.make("md_envs/ThreeRing-v0", render_mode="rgb_array").unwrapped)
    assert [str(w.message) for w in caught] == []


def test_three_ring_does_not_import_torch():
    code = "import sys, md_envs.three_ring; assert 'torch' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.slow
@pytest.mark.parametrize(("obs_type", "floor"), [("state", 20_000), ("pixels", 5_000)])
def test_throughput(obs_type, floor):
    env = ThreeRingEnv(obs_type=obs_type)
    actions = np.random.default_rng(0).uniform(-1, 1, (env.episode_length, 2)).astype(np.float32)
    start = time.perf_counter()
    for seed in range(20):
        env.reset(seed=seed)
        for action in actions:
            env.step(action)
    assert 20 * env.episode_length / (time.perf_counter() - start) > floor
