"""DMC20 through Shimmy: spaces, action repeat, episode length, rendering, seeding, docs table."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import md_envs
from md_envs.dmc import EPISODE_FRAMES, dmc_task, make_dmc, markdown_table
from md_envs.errors import UnknownEnvError
from md_envs.suites import DMC20
from md_envs.wrappers import NormalizeAction

REPO = Path(__file__).resolve().parents[2]
PIXEL_TASKS = ("cartpole_balance", "quadruped_walk", "cup_catch")


def _raw(task: str) -> gym.Env:
    """The bare Shimmy env (dict obs, task bounds, no repeat) to compare the wrappers against."""
    import shimmy

    gym.register_envs(shimmy)
    return gym.make(dmc_task(task).shimmy_id, disable_env_checker=True)


def _flat(obs: dict[str, np.ndarray]) -> np.ndarray:
    return np.concatenate([np.asarray(obs[k], np.float32).reshape(-1) for k in sorted(obs)])


def _find(env: gym.Env, cls: type) -> gym.Env:
    while not isinstance(env, cls):
        env = env.env
    return env


def test_task_names_resolve_to_shimmy_ids_and_cameras():
    assert dmc_task("cup_catch").shimmy_id == "dm_control/ball_in_cup-catch-v0"
    assert dmc_task("cartpole_balance_sparse").shimmy_id == "dm_control/cartpole-balance_sparse-v0"
    assert dmc_task("finger_turn_hard").shimmy_id == "dm_control/finger-turn_hard-v0"
    assert {t: dmc_task(t).camera for t in DMC20 if dmc_task(t).camera != 0} == {
        "quadruped_run": 2,
        "quadruped_walk": 2,
    }
    import shimmy

    gym.register_envs(shimmy)
    assert all(dmc_task(t).shimmy_id in gym.registry for t in DMC20)


@pytest.mark.parametrize(
    ("kwargs", "error", "text"),
    [
        ({"task": "walker_fly"}, UnknownEnvError, "unknown DMC task 'walker_fly'; allowed: acrobot_swingup,"),
        ({"task": "ball_in_cup_catch"}, UnknownEnvError, "cup_catch"),
        ({"task": "walker_walk", "obs_type": "rgb"}, UnknownEnvError, "allowed: pixels, proprio"),
        ({"task": "walker_walk", "render_mode": "human"}, UnknownEnvError, "allowed: None, rgb_array"),
        ({"task": "walker_walk", "action_repeat": 0}, ValueError, "action_repeat must be a positive integer"),
        ({"task": "cartpole_balance", "camera": 2}, ValueError, "camera must be in -1..1"),
    ],
)
def test_user_mistakes_raise_one_line_errors(kwargs, error, text):
    with pytest.raises(ValueError) as info:
        make_dmc(**kwargs)
    assert isinstance(info.value, error)
    assert text in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("task", DMC20)
def test_every_task_steps_with_proprio_obs(task):
    with _raw(task) as raw, make_dmc(task, obs_type="proprio", seed=0) as env:
        dim = sum(int(np.prod(s.shape)) for s in raw.observation_space.spaces.values())
        n_act = raw.action_space.shape[0]
        assert env.observation_space == gym.spaces.Box(-np.inf, np.inf, (dim,), np.float32)
        assert env.action_space == gym.spaces.Box(-1.0, 1.0, (n_act,), np.float32)
        assert env.get_wrapper_attr("action_repeat") == 2
        obs, _ = env.reset()
        assert obs.dtype == np.float32 and obs in env.observation_space
        obs, reward, terminated, truncated, _ = env.step(np.zeros(n_act, np.float32))
        assert obs.dtype == np.float32 and obs.shape == (dim,)
        assert isinstance(reward, float) and 0.0 <= reward <= 2.0  # two frames of a [0, 1] reward
        assert (terminated, truncated) == (False, False)


def test_only_quadruped_needs_action_rescaling():
    odd = []
    for task in DMC20:
        with _raw(task) as raw:
            if not (np.all(raw.action_space.low == -1) and np.all(raw.action_space.high == 1)):
                odd.append(task)
    assert odd == ["quadruped_run", "quadruped_walk"]


def test_quadruped_actions_map_onto_its_bounds():
    with make_dmc("quadruped_walk", obs_type="proprio", action_repeat=1, seed=0) as env:
        norm = _find(env, NormalizeAction)
        # Each leg: hip in [-1, 1], knee in [-1, 1.1], ankle in [-0.8, 0.8].
        np.testing.assert_allclose(norm.action(np.zeros(12)), [0.0, 0.05, 0.0] * 4, atol=1e-12)
        np.testing.assert_allclose(norm.action(np.ones(12)), [1.0, 1.1, 0.8] * 4)
        np.testing.assert_allclose(norm.action(-2 * np.ones(12)), [-1.0, -1.0, -0.8] * 4)  # clipped first
        with _raw("quadruped_walk") as raw:
            env.reset(seed=3)
            raw.reset(seed=3)
            action = np.linspace(-1, 1, 12, dtype=np.float32)
            for _ in range(3):
                obs, *_ = env.step(action)
                raw_obs, *_ = raw.step(norm.action(action))
            np.testing.assert_array_equal(obs, _flat(raw_obs))


def test_action_repeat_sums_rewards_of_the_raw_env():
    actions = np.linspace(-1, 1, 10, dtype=np.float32)[:, None]
    with make_dmc("cartpole_swingup", obs_type="proprio", seed=0) as env, _raw("cartpole_swingup") as raw:
        env.reset()
        raw.reset(seed=0)
        total = 0.0
        for action in actions:
            obs, reward, *_ = env.step(action)
            (_, r1, *_), (raw_obs, r2, *_) = (raw.step(action.astype(np.float64)) for _ in range(2))
            assert reward == r1 + r2
            np.testing.assert_array_equal(obs, _flat(raw_obs))  # the observation after the second frame
            total += reward
        assert total > 0.0


@pytest.mark.parametrize(("repeat", "agent_steps"), [(2, 500), (3, 334)])
def test_episode_is_1000_frames_and_ends_truncated(repeat, agent_steps):
    with make_dmc("cartpole_balance", obs_type="proprio", action_repeat=repeat, seed=0) as env:
        env.reset()
        steps, done = 0, False
        while not done:
            _, _, terminated, truncated, _ = env.step(np.zeros(1, np.float32))
            steps += 1
            done = terminated or truncated
        assert (steps, terminated, truncated) == (agent_steps, False, True)
        # 1000 frames of 0.01 s: the last agent step stopped at the limit instead of running into a reset.
        physics = env.unwrapped.physics
        assert physics.data.time == pytest.approx(EPISODE_FRAMES * 0.01)


@pytest.mark.parametrize("task", PIXEL_TASKS)
def test_pixels_are_64x64_frames_from_the_task_camera(task):
    with make_dmc(task, seed=0) as env:
        assert env.observation_space == gym.spaces.Box(0, 255, (64, 64, 3), np.uint8)
        first, _ = env.reset()
        obs, *_ = env.step(env.action_space.sample())
        for frame in (first, obs):
            assert frame.dtype == np.uint8 and frame.shape == (64, 64, 3) and frame.std() > 10
        physics = env.unwrapped.physics
        camera = dmc_task(task).camera
        np.testing.assert_array_equal(obs, physics.render(64, 64, camera_id=camera))
        other_camera = 0 if camera else 1
        assert not np.array_equal(obs, physics.render(64, 64, camera_id=other_camera))


def test_renders_once_per_agent_step(monkeypatch):
    from dm_control.mujoco import engine

    calls = []
    original = engine.Camera.render

    def counting(self, *args, **kwargs):
        calls.append(1)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(engine.Camera, "render", counting)
    with make_dmc("cartpole_balance", seed=0) as env:
        env.reset()
        for _ in range(5):
            env.step(env.action_space.sample())
    assert len(calls) == 1 + 5  # one for reset, one per agent step of 2 frames


def test_rgb_array_render_is_separate_from_the_observation():
    with make_dmc("cup_catch", seed=0, render_mode="rgb_array", render_size=96) as env:
        obs, _ = env.reset()
        video = env.render()
        assert obs.shape == (64, 64, 3) and video.shape == (96, 96, 3) and video.dtype == np.uint8
        assert env.metadata["render_fps"] == pytest.approx(25.0)  # 1 / (0.02 s x 2 frames)
    with make_dmc("cup_catch", obs_type="proprio", seed=0) as env:
        env.reset()
        assert env.render() is None


@pytest.mark.filterwarnings("ignore:.*(infinity|unwrapped|alternative render modes).*")
@pytest.mark.parametrize("obs_type", ["proprio", "pixels"])
def test_check_env_passes(obs_type):
    with make_dmc("cartpole_balance", obs_type=obs_type, render_mode="rgb_array") as env:
        check_env(env)


@pytest.mark.filterwarnings("ignore:.*(infinity|unwrapped).*")
def test_registered_id_builds_the_same_env():
    env_id = "md_envs/dmc-cup_catch-v0"
    if env_id not in gym.registry:
        pytest.skip(f"{env_id} is not registered by md_envs")
    with gym.make(env_id, obs_type="proprio", seed=4) as env, make_dmc("cup_catch", "proprio", seed=4) as ref:
        assert env.spec.id == env_id and env.get_wrapper_attr("action_repeat") == 2
        np.testing.assert_array_equal(env.reset()[0], ref.reset()[0])
        check_env(env)


@pytest.mark.parametrize(
    ("task", "obs_type", "steps"), [("walker_walk", "proprio", 30), ("cup_catch", "pixels", 4)]
)
def test_same_seed_same_episode(task, obs_type, steps):
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, 6)).astype(np.float32)
    with make_dmc(task, obs_type=obs_type, seed=7) as a, make_dmc(task, obs_type=obs_type) as b:
        n_act = a.action_space.shape[0]
        first_a, first_b = a.reset()[0], b.reset(seed=7)[0]
        np.testing.assert_array_equal(first_a, first_b)  # the seed argument seeds the first reset
        for action in actions[:, :n_act]:
            obs_a, rew_a, *_ = a.step(action)
            obs_b, rew_b, *_ = b.step(action)
            np.testing.assert_array_equal(obs_a, obs_b)
            assert rew_a == rew_b
        assert not np.array_equal(a.reset()[0], first_a)  # the next episode starts elsewhere
        np.testing.assert_array_equal(a.reset(seed=7)[0], first_a)
        assert not np.array_equal(a.reset(seed=8)[0], first_a)


def test_docs_table_matches_the_envs():
    assert markdown_table() in (REPO / "docs" / "dmc.md").read_text()


def _python(code: str, timeout: float = 60) -> str:
    """Run code in a fresh interpreter (no modules or GL contexts of this test session) and return stdout."""
    envs_dir = str(Path(md_envs.__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([envs_dir, os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True, timeout=timeout
    )
    return out.stdout.strip()


def test_import_stays_light():
    code = (
        "import sys, md_envs, md_envs.dmc, md_envs.wrappers; "
        "print(sorted({'dm_control', 'shimmy', 'mujoco', 'torch'} & set(sys.modules)))"
    )
    assert _python(code) == "[]"


def test_pixel_envs_run_in_forked_vector_workers():
    # AsyncVectorEnv builds one env in the parent to read its spaces; had that opened a GL context, the
    # forked workers would hang at their first frame.
    code = (
        "import functools, gymnasium as gym; from md_envs.dmc import make_dmc; "
        "fns = [functools.partial(make_dmc, 'cartpole_balance', seed=i) for i in range(2)]; "
        "venv = gym.vector.AsyncVectorEnv(fns, context='fork'); obs, _ = venv.reset(); "
        "obs, *_ = venv.step(venv.action_space.sample()); venv.close(); print(obs.shape, obs.dtype)"
    )
    assert _python(code) == "(2, 64, 64, 3) uint8"
