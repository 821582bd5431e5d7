"""The Three-Ring difficulty ids to register, and a printable catalogue of the tasks (``md-bench envs``)."""

from __future__ import annotations

import inspect
from collections.abc import Iterable

import gymnasium as gym
import numpy as np

from md_envs.suites import THREE_RING_LEVELS, TaskSpec

__all__ = ["describe_space", "describe_tasks", "gym_id_for", "three_ring_level_ids"]

_THREE_RING = "md_envs.three_ring:ThreeRingEnv"


def three_ring_level_ids() -> dict[str, tuple[str, dict]]:
    """``{gym id: (entry point, kwargs)}`` of the Three-Ring difficulty levels beyond the default env.

    ``md_envs`` registers these beside ``md_envs/ThreeRing-v0`` (the level ``hard``, registered there).
    """
    ids: dict[str, tuple[str, dict]] = {}
    for level in THREE_RING_LEVELS.values():
        if level.kwargs:
            ids[level.pixels_id] = (_THREE_RING, level.env_kwargs())
            ids[level.state_id] = (_THREE_RING, {**level.env_kwargs(), "obs_type": "state"})
    return ids


def describe_space(space: gym.Space) -> str:
    """``Box(0, 255, (64, 64, 3), uint8)`` style, compact for vectors with infinite bounds."""
    if isinstance(space, gym.spaces.Box):
        low, high = space.low.min(), space.high.max()
        return f"Box({low:g}, {high:g}, {space.shape}, {space.dtype})"
    return str(space)


def gym_id_for(spec: TaskSpec, obs_type: str) -> str:
    """The registered id that gives ``spec`` with ``obs_type`` (``ThreeRingState-v0`` for state rows).

    An id registered with the same entry point and keyword arguments plus ``obs_type`` is that id;
    otherwise the task's own id, with the ``obs_type=`` argument it takes.
    """
    from md_envs.suites import find_task

    if obs_type == find_task(spec.gym_id).default_obs:  # what the id gives without obs_type
        return spec.gym_id
    base = gym.spec(spec.gym_id)
    wanted = {**base.kwargs, "obs_type": obs_type}
    for env_id, other in gym.registry.items():
        if other.entry_point == base.entry_point and other.kwargs == wanted:
            return env_id
    return f"{spec.gym_id} obs_type={obs_type}"


def _spaces(spec: TaskSpec, obs_type: str, cache: dict[str, tuple[str, str]]) -> tuple[str, str]:
    """Observation and action space of one row, constructing as few envs as possible.

    A DMC task's pixel frames are ``make_dmc``'s ``size`` square (its default, as ``md_envs.make`` uses it),
    and its action space is the proprio env's; so each DMC task builds one env, its cheap proprio one,
    rather than a rendering one (seconds each).
    """
    import md_envs

    if spec.suite in ("dmc20", "dmc-proprio-cpu"):
        if spec.task not in cache:
            env = md_envs.make(spec.task, obs_type="proprio")
            cache[spec.task] = (describe_space(env.observation_space), describe_space(env.action_space))
            env.close()
        proprio, action = cache[spec.task]
        if obs_type == "pixels":
            from md_envs.dmc import make_dmc

            size = inspect.signature(make_dmc).parameters["size"].default
            return describe_space(gym.spaces.Box(0, 255, (size, size, 3), np.uint8)), action
        return proprio, action
    env = md_envs.make(spec.task, obs_type=obs_type)
    spaces = describe_space(env.observation_space), describe_space(env.action_space)
    env.close()
    return spaces


def describe_tasks(specs: Iterable[TaskSpec]) -> str:
    """One line per (task, observation type): the id that gives it, repeat, observation and action spaces."""
    header = ("suite", "task", "gym id", "obs", "repeat", "observation space", "action space")
    rows = []
    cache: dict[str, tuple[str, str]] = {}
    for spec in specs:
        for obs_type in spec.obs_types:
            observation, action = _spaces(spec, obs_type, cache)
            rows.append((spec.suite, spec.task, gym_id_for(spec, obs_type), obs_type, str(spec.action_repeat),
                         observation, action))
    widths = [max(len(r[i]) for r in rows + [header]) for i in range(len(header))]
    lines = [
        "  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip()
        for row in [header] + rows
    ]
    return "\n".join(lines)
