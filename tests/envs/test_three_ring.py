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


# --- difficulty levels -------------------------------------------------------------------------------------


def _level_env(name: str) -> ThreeRingEnv:
    from md_envs.suites import THREE_RING_LEVELS

    return ThreeRingEnv(obs_type="state", **THREE_RING_LEVELS[name].env_kwargs())


@pytest.mark.parametrize(("stiffness", "distance"), [(10.0, 0.119), (2.0, 0.119), (1.0, 0.05)])
def test_attractor_stiffness_sets_the_radial_pull(stiffness, distance):
    """From rest, one step under pull F = -k d moves the ball at v = F dt / m = -k d dt (m = 1 kg)."""
    env = ThreeRingEnv(obs_type="state", attractor_stiffness=stiffness)
    c1, out = GEOMETRY.centre_radii[0], np.array([math.cos(GATE_1), math.sin(GATE_1)])
    env.reset(seed=0)
    # in the middle of gateway 1->2, so no wall touches the ball even at the edge of ring 1
    for d in (distance, 0.1199):  # 0.1199: just inside the edge, where the pull is 0.12 k (1.2 N by default)
        env._dynamics.reset(*(c1 + d) * out)
        x, y, vx, vy = env._dynamics.step(0.0, 0.0)
        np.testing.assert_allclose([vx, vy], -stiffness * d * 0.05 * out, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("level", ["easy", "medium"])
def test_a_push_above_the_edge_pull_passes_the_gateway_and_one_below_settles(level):
    """At gateway 1->2 an outward push a settles where k (r - c1) = F a, or passes when F a > 0.12 k."""
    env = _level_env(level)
    k, c1 = env.attractor_stiffness, GEOMETRY.centre_radii[0]
    edge_push = k * 0.12 / MAX_FORCE  # the push (in action units) that just balances the pull at the edge
    env.reset(seed=0, options={"angle": GATE_1})
    for _ in range(3000):  # the spring relaxes with time constant drag / k = 10 s / k [N/m]: 10 at k = 1
        _, _, _, _, info = env.step(_radial(GATE_1, 0.8 * edge_push))
    assert info["ring"] == 1
    assert np.hypot(*info["position"]) == pytest.approx(c1 + MAX_FORCE * 0.8 * edge_push / k, abs=1e-4)
    env.reset(seed=0, options={"angle": GATE_1})
    for _ in range(3000):
        _, _, _, _, info = env.step(_radial(GATE_1, 1.2 * edge_push))
    # Both gateways face 22.5 deg at these levels, and ring 2's pull at its edge is the same 0.12 k, so the
    # push carries on into ring 3 and rests where ring 3's spring balances it or on the outer wall.
    outer_contact = GEOMETRY.wall_radii[3] - GEOMETRY.wall_half_thickness - GEOMETRY.ball_radius
    expected = min(GEOMETRY.centre_radii[2] + MAX_FORCE * 1.2 * edge_push / k, outer_contact)
    assert info["ring"] == 3
    assert np.hypot(*info["position"]) == pytest.approx(expected, abs=2e-3)


def test_gateway_width_sets_the_opening_angle():
    """A 0.48 m opening on wall 1 (r = 0.46 m) spans 0.48 / 0.46 rad = 59.8 deg; 0.24 m (default) 29.9 deg."""
    wide = ThreeRingEnv(obs_type="state", gateway_width=0.48)
    assert 2 * wide.geometry.gateway_half_angle(0) == pytest.approx(0.48 / 0.46)
    assert math.degrees(2 * GEOMETRY.gateway_half_angle(0)) == pytest.approx(29.894, abs=1e-3)
    radius, start, extent = wide.geometry.wall_arcs()[1]
    assert (radius, start, extent) == pytest.approx((0.46, GATE_1 + 0.24 / 0.46, 2 * math.pi - 0.48 / 0.46))
    # A full radial push 35 deg off the gateway's centre. The default opening ends 14.9 deg off, so wall 1
    # stands in the ball's way, 0.46 sin(20.1 deg) = 0.158 m from the wall end (more than the ball radius
    # plus the wall half thickness, 0.085 m). A 0.9 m opening ends 56.0 deg off, 0.46 sin(21.0 deg) =
    # 0.165 m from the ball's line: it passes.
    wider = ThreeRingEnv(obs_type="state", gateway_width=0.9)
    assert math.degrees(wider.geometry.gateway_half_angle(0)) == pytest.approx(56.05, abs=0.01)
    angle = GATE_1 + math.radians(35.0)
    for env, ring in ((ThreeRingEnv(obs_type="state"), 1), (wider, 2)):
        env.reset(seed=0, options={"angle": angle})
        for _ in range(60):
            _, _, _, _, info = env.step(_radial(angle, 1.0))
        assert info["ring"] == ring


def test_gateway_angles_place_the_openings():
    env = ThreeRingEnv(obs_type="state", gateway_angles_deg=(90.0, 90.0))
    assert env.geometry.gateway_angles == pytest.approx((math.pi / 2, math.pi / 2))
    env.reset(seed=0, options={"angle": math.pi / 2})  # straight up, under both openings
    for _ in range(200):
        _, _, _, _, info = env.step(np.array([0.0, 1.0], np.float32))
    assert info["ring"] == 3  # a constant push passes both; with the defaults it stops in ring 2 (see above)


def test_default_arguments_are_todays_env():
    env = ThreeRingEnv()
    assert env.geometry == RingGeometry() and env.attractor_stiffness == ATTRACTOR_STIFFNESS == 10.0
    assert GEOMETRY.gateway_angles == (math.pi / 8, math.pi / 8 + math.pi) and GEOMETRY.gateway_width == 0.24
    assert gymnasium.spec("md_envs/ThreeRingState-v0").kwargs == {"obs_type": "state"}


def test_pickled_copy_keeps_the_difficulty():
    env = _level_env("easy")
    env.reset(seed=4)
    for _ in range(30):
        env.step(_radial(1.0, 1.0))
    copy = pickle.loads(pickle.dumps(env))
    assert copy.attractor_stiffness == 1.0 and copy.geometry == env.geometry
    for action in np.random.default_rng(3).uniform(-1, 1, (50, 2)).astype(np.float32):
        assert np.array_equal(env.step(action)[0], copy.step(action)[0])


def test_bad_difficulty_arguments():
    with pytest.raises(ValueError, match="stiffness must be > 0"):
        ThreeRingEnv(attractor_stiffness=0.0)
    with pytest.raises(ValueError, match="gateway_width must be > 0"):
        ThreeRingEnv(gateway_width=-0.1)
    with pytest.raises(ValueError, match="takes 2 angles"):
        ThreeRingEnv(gateway_angles_deg=(10.0,))


def test_level_ids_and_tasks_are_registered():
    import md_envs
    from md_envs.suites import THREE_RING_LEVELS

    for level in THREE_RING_LEVELS.values():
        pixels, state = gymnasium.make(level.pixels_id), gymnasium.make(level.state_id)
        assert pixels.observation_space.shape == (64, 64, 3) and state.observation_space.shape == (4,)
        made = md_envs.make(level.task, obs_type="state").unwrapped
        assert made.attractor_stiffness == state.unwrapped.attractor_stiffness
        assert made.geometry == state.unwrapped.geometry == pixels.unwrapped.geometry
    assert md_envs.find_task("three_ring_easy").gym_id == "md_envs/ThreeRing-Easy-v0"
    easy = gymnasium.make("md_envs/ThreeRingState-Easy-v0").unwrapped
    assert easy.attractor_stiffness == 1.0 and easy.geometry.gateway_width == 0.48
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gymnasium.make("md_envs/ThreeRing-Medium-v0", render_mode="rgb_array").unwrapped)
    assert [str(w.message) for w in caught] == []


@pytest.mark.parametrize("name", ["easy", "medium", "hard"])
def test_calibrated_random_reach_rates_reproduce_on_other_seeds(name):
    """400 episodes on seeds the calibration did not use land within 3 binomial standard deviations."""
    from md_envs.suites import THREE_RING_LEVELS
    from md_envs.three_ring.reach import random_reach

    level, n = THREE_RING_LEVELS[name], 400
    count = random_reach(n, first_seed=100_000, **level.env_kwargs())
    for rate, measured in ((level.ring2_rate, count.ring2_rate), (level.ring3_rate, count.ring3_rate)):
        tolerance = 3 * math.sqrt(max(rate * (1 - rate), 1 / n) / n)  # at least 3 of n where rate is ~0
        assert abs(measured - rate) <= tolerance, (name, rate, measured, tolerance)
