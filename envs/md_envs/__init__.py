"""md-bench environments: the Three-Ring toy (pymunk) and the DMC20 vision tasks, as plain Gymnasium envs.

Importing the package registers the ``md_envs/...`` ids with Gymnasium, so both
``gymnasium.make("md_envs/ThreeRing-v0")`` after ``import md_envs`` and
``gymnasium.make("md_envs:md_envs/ThreeRing-v0")`` work. This package never imports torch: it is the
``md-envs`` distribution (``pip install ./envs``; the ``dmc`` extra adds the DMC20 tasks' dependencies).
"""

from __future__ import annotations

import os

# MUJOCO_GL is read once, when dm_control is first imported; egl renders headless (on a CPU too).
os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium  # noqa: E402

from md_envs.catalog import three_ring_level_ids  # noqa: E402
from md_envs.errors import MissingExtraError, UnknownEnvError  # noqa: E402
from md_envs.suites import (  # noqa: E402
    DMC20,
    SUITES,
    THREE_RING_EPISODE_LENGTH,
    TaskSpec,
    all_tasks,
    find_task,
    suite_tasks,
)

#: The md-envs distribution's version, its own (not md-bench's). A change to an env's dynamics also bumps
#: that env's id (``-v0`` to ``-v1``), as Gymnasium does: docs/three_ring.md, "Version history".
__version__ = "0.1.0"

__all__ = [
    "DMC20",
    "SUITES",
    "MissingExtraError",
    "TaskSpec",
    "UnknownEnvError",
    "__version__",
    "action_repeat",
    "all_tasks",
    "find_task",
    "make",
    "suite_tasks",
]


def _register() -> None:
    ring = "md_envs.three_ring:ThreeRingEnv"
    ids = {
        "md_envs/ThreeRing-v0": (ring, {}),
        "md_envs/ThreeRingState-v0": (ring, {"obs_type": "state"}),
        "md_envs/ThreeRingSparse-v0": (ring, {"sparse": True}),
        "md_envs/SignMatch-v0": ("md_envs.probes:SignMatchEnv", {}),
    }
    ids.update({f"md_envs/dmc-{task}-v0": ("md_envs.dmc:make_dmc", {"task": task}) for task in DMC20})
    ids.update(three_ring_level_ids())  # md_envs/ThreeRing-Easy-v0, ThreeRingState-Easy-v0, -Medium-v0
    for env_id, (entry_point, kwargs) in ids.items():
        if env_id not in gymnasium.registry:
            # Three-Ring's episodes are 500 steps (it truncates them itself); the spec says so, as Gymnasium
            # specs do (a TimeLimit at the same step); another episode_length needs max_episode_steps too
            steps = THREE_RING_EPISODE_LENGTH if entry_point == ring else None
            gymnasium.register(id=env_id, entry_point=entry_point, kwargs=kwargs, disable_env_checker=True,
                               max_episode_steps=steps)


_register()


def make(name: str, obs_type: str | None = None, **kwargs) -> gymnasium.Env:
    """Make a suite task (``walker_walk``, ``three_ring``) or any registered Gymnasium id.

    ``obs_type`` picks the observation (``pixels`` / ``proprio`` for DMC, ``pixels`` / ``state`` for
    Three-Ring); the task's default when None. Unknown names raise UnknownEnvError with one line.
    """
    try:
        spec = find_task(name)
    except UnknownEnvError:
        if name not in gymnasium.registry:
            raise
        if obs_type is not None:
            kwargs["obs_type"] = obs_type
        return gymnasium.make(name, **kwargs)
    obs_type = obs_type or spec.default_obs
    if obs_type not in spec.obs_types:
        raise UnknownEnvError(f"observation type for {spec.task}", obs_type, spec.obs_types)
    if "episode_length" in kwargs and "max_episode_steps" not in kwargs:  # the spec's TimeLimit follows it
        kwargs["max_episode_steps"] = kwargs["episode_length"]
    return gymnasium.make(spec.gym_id, obs_type=obs_type, **kwargs)


def action_repeat(env: gymnasium.Env) -> int:
    """Env frames per agent step (1 where the env does not say): env steps = agent steps x repeat."""
    try:
        return int(env.get_wrapper_attr("action_repeat"))
    except AttributeError:
        return 1
