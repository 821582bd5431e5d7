"""The 20 DeepMind Control tasks of the paper (DMC20) as Gymnasium envs, through Shimmy's dm-control bindings.

dm_control and shimmy are imported inside functions, so ``import md_envs`` stays fast and works without
them (they come with the md-envs ``dmc`` extra); MUJOCO_GL is set before that first import (it is read
once, then), and egl is the default because it renders headless on a CPU as well as on a GPU.
"""

from __future__ import annotations

import contextlib
import logging
import os

os.environ.setdefault("MUJOCO_GL", "egl")

from dataclasses import dataclass  # noqa: E402
from typing import Any  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

from md_envs.errors import MissingExtraError, UnknownEnvError  # noqa: E402
from md_envs.suites import DMC20  # noqa: E402
from md_envs.wrappers import ActionRepeat, NormalizeAction  # noqa: E402

__all__ = ["EPISODE_FRAMES", "OBS_TYPES", "RENDER_MODES", "DMCTask", "dmc_task", "make_dmc", "markdown_table"]

#: Observation types: 64x64 RGB frames, or the flattened dm_control state vector.
OBS_TYPES = ("pixels", "proprio")
#: Render modes offered for videos (``env.render()``); None renders nothing.
RENDER_MODES = (None, "rgb_array")
#: Control steps (frames) in every suite episode; at action repeat 2 that is 500 agent steps.
EPISODE_FRAMES = 1000

# The paper's "cup_catch" is dm_control's ball_in_cup domain, the one domain whose name has underscores.
_DOMAIN_ALIASES = {"cup": "ball_in_cup"}
# Quadruped's camera 2 ("y") is a side view 4 m away that tracks the body; camera 0 there is a distant
# fixed one. DreamerV3, dreamerv3-torch and DrQ-v2 use camera 2 for quadruped, 0 elsewhere.
_CAMERAS = {"quadruped": 2}
# dm_control logs MuJoCo's compiler warnings through absl; cheetah's model sets the compiler attribute
# settotalmass, which MuJoCo 3.16 deprecated, so every cheetah load logged this one known, harmless line.
_SETTOTALMASS_WARNING = "compiler attribute 'settotalmass' is deprecated"


@dataclass(frozen=True)
class DMCTask:
    """Where a DMC20 task name points in dm_control, and which camera observes it."""

    name: str
    domain: str
    task: str
    camera: int

    @property
    def shimmy_id(self) -> str:
        """The Gymnasium id Shimmy registers for this task."""
        return f"dm_control/{self.domain}-{self.task}-v0"


def dmc_task(name: str) -> DMCTask:
    """Resolve a DMC20 name (``cup_catch``, ``cartpole_balance_sparse``); others raise UnknownEnvError."""
    if name not in DMC20:
        raise UnknownEnvError("DMC task", name, DMC20)
    domain, _, task = name.partition("_")
    domain = _DOMAIN_ALIASES.get(domain, domain)
    return DMCTask(name=name, domain=domain, task=task, camera=_CAMERAS.get(domain, 0))


class _PixelObservation(gym.ObservationWrapper):
    """Replace the state dict by one RGB frame from a fixed camera, rendered once per agent step.

    Wrapping ActionRepeat makes the frame come after the repeat, not after every physics step. The camera
    (its MjvScene) is kept between frames instead of being rebuilt by ``physics.render`` each time. It is
    made at the first frame, not here: making it opens the GL context, and an env built only to read its
    spaces (as gymnasium's AsyncVectorEnv does in the parent process) must not hold one when workers fork.
    """

    def __init__(self, env: gym.Env, size: int, camera: int):
        super().__init__(env)
        n_cameras = env.unwrapped.physics.model.ncam
        if not -1 <= camera < n_cameras:
            raise ValueError(f"camera must be in -1..{n_cameras - 1} (-1 is the free camera), got {camera}")
        self.observation_space = gym.spaces.Box(0, 255, (size, size, 3), np.uint8)
        self._size, self._camera_id = size, camera
        self._camera = None

    def observation(self, observation: Any) -> np.ndarray:
        """Render the current physics state; the camera's buffer is reused, so the frame is copied."""
        if self._camera is None:
            from dm_control.mujoco.engine import Camera

            physics = self.env.unwrapped.physics
            self._camera = Camera(physics, height=self._size, width=self._size, camera_id=self._camera_id)
        return np.ascontiguousarray(self._camera.render())

    def close(self) -> None:
        """Free the cached scene before the physics it points to."""
        if self._camera is not None:
            self._camera.scene.free()
            self._camera = None
        super().close()


class _ProprioObservation(gym.ObservationWrapper):
    """Concatenate the dm_control observation dict into one float32 vector, keys in sorted order."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        spaces = env.observation_space.spaces
        self.proprio_keys = tuple(sorted(spaces))
        dim = sum(int(np.prod(spaces[k].shape)) for k in self.proprio_keys)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float32)

    def observation(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        """Flatten each entry (scalars become one element) and join them in ``proprio_keys`` order."""
        parts = [np.asarray(observation[k], dtype=np.float32).reshape(-1) for k in self.proprio_keys]
        return np.concatenate(parts)


def _not_settotalmass(record: logging.LogRecord) -> bool:
    return _SETTOTALMASS_WARNING not in record.getMessage()


@contextlib.contextmanager
def _without_settotalmass_warning():
    """Drop that one absl warning while a model loads; every other log record still goes through."""
    absl_logger = logging.getLogger("absl")
    absl_logger.addFilter(_not_settotalmass)
    try:
        yield
    finally:
        absl_logger.removeFilter(_not_settotalmass)


def _import_shimmy():
    """Shimmy with dm_control, or a one-line MissingExtraError where the ``dmc`` extra is not installed."""
    try:
        import dm_control.suite  # noqa: F401
        import shimmy
    except ImportError as exc:
        raise MissingExtraError("the DMC20 tasks", "dmc", exc.name) from None
    return shimmy


def _make_shimmy(
    spec: DMCTask,
    seed: int | None,
    render_mode: str | None = None,
    render_kwargs: dict[str, Any] | None = None,
) -> gym.Env:
    """The raw Shimmy env: dict observations, the task's own action bounds, one physics control step each."""
    gym.register_envs(_import_shimmy())
    with _without_settotalmass_warning():
        return gym.make(
            spec.shimmy_id,
            task_kwargs={"random": seed},
            render_mode=render_mode,
            render_kwargs=render_kwargs,
            disable_env_checker=True,
        )


def make_dmc(
    task: str,
    obs_type: str = "pixels",
    action_repeat: int = 2,
    size: int = 64,
    camera: int | None = None,
    seed: int | None = None,
    render_mode: str | None = None,
    render_size: int = 256,
) -> gym.Env:
    """Make one DMC20 task.

    Observation space: ``pixels`` gives ``Box(0, 255, (size, size, 3), uint8)`` HWC frames from ``camera``
    (the task's default camera when None: 2 for quadruped, 0 otherwise); ``proprio`` gives
    ``Box(-inf, inf, (D,), float32)``, the dm_control observation entries flattened and joined with their
    keys in sorted order (``env.get_wrapper_attr("proprio_keys")``).

    Action space: ``Box(-1, 1, (A,), float32)``, clipped and mapped affinely onto the task's bounds (all
    [-1, 1] except quadruped, whose joints range over [-1, 1.1] and [-0.8, 0.8]).

    Rewards: dm_control's per-frame reward in [0, 1], summed over the ``action_repeat`` frames of an agent
    step, so an episode returns at most 1000.

    Starting state: drawn by the task from its RandomState; ``reset(seed=s)`` restarts that stream, and
    ``seed`` here seeds it for the first reset, so ``make_dmc(t, seed=s).reset()`` equals
    ``make_dmc(t).reset(seed=s)``.

    Episode end: after 1000 frames (``EPISODE_FRAMES``; 500 agent steps at repeat 2) with
    ``truncated=True``. None of these tasks terminates.

    Rendering: ``render_mode="rgb_array"`` makes ``env.render()`` return ``(render_size, render_size, 3)``
    uint8 frames from the same camera for videos, separate from the observation. Needs an OpenGL backend
    (``MUJOCO_GL``, egl by default). The GL context opens at the first frame; it cannot be pickled or
    forked, so make the env inside each worker process.

    Version history: v0, shimmy 2.1 / dm_control 1.0.52.
    """
    spec = dmc_task(task)
    if obs_type not in OBS_TYPES:
        raise UnknownEnvError("obs_type", obs_type, OBS_TYPES)
    if render_mode not in RENDER_MODES:
        raise UnknownEnvError("render_mode", str(render_mode), [str(m) for m in RENDER_MODES])
    for name, value in (("action_repeat", action_repeat), ("size", size), ("render_size", render_size)):
        if not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    camera = spec.camera if camera is None else camera
    render_kwargs = {"height": render_size, "width": render_size, "camera_id": camera}
    env = _make_shimmy(spec, seed, render_mode, render_kwargs if render_mode else None)
    control_timestep = env.unwrapped.control_timestep()
    # The spec gymnasium.make gave the raw env names Shimmy's id, which does not rebuild this env; when this
    # function runs as the entry point of an md_envs id, gymnasium.make sets the right spec afterwards.
    env.unwrapped.spec = None
    env = ActionRepeat(NormalizeAction(env), action_repeat)
    try:
        env = _PixelObservation(env, size, camera) if obs_type == "pixels" else _ProprioObservation(env)
    except ValueError:
        env.close()
        raise
    # One rendered video frame per agent step.
    env.metadata = {"render_modes": ["rgb_array"], "render_fps": 1.0 / (control_timestep * action_repeat)}
    return env


def _bounds(space: gym.spaces.Box) -> str:
    if np.all(space.low == -1) and np.all(space.high == 1):
        return "[-1, 1]"
    low, high = (" ".join(f"{v:g}" for v in side) for side in (space.low, space.high))
    return f"[{low}] to [{high}]"


def markdown_table() -> str:
    """The DMC20 task table of docs/dmc.md, built from the envs themselves so it cannot drift."""
    rows = [
        "| task | domain | dm_control task | camera | action dim | action bounds | proprio dim "
        "| proprio keys (sorted) | control dt (s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name in DMC20:
        spec = dmc_task(name)
        with _make_shimmy(spec, seed=0) as raw:
            act, obs = raw.action_space, raw.observation_space.spaces
            cells = (
                name,
                spec.domain,
                spec.task,
                spec.camera,
                act.shape[0],
                _bounds(act),
                sum(int(np.prod(obs[k].shape)) for k in obs),
                ", ".join(sorted(obs)),
                f"{raw.unwrapped.control_timestep():g}",
            )
        rows.append("| " + " | ".join(str(c) for c in cells) + " |")
    return "\n".join(rows)
