"""The Three-Ring difficulty ids to register, and a printable catalogue of the tasks (``md-bench envs``)."""

from __future__ import annotations

from collections.abc import Iterable

import gymnasium as gym

from md_envs.suites import THREE_RING_LEVELS, TaskSpec

__all__ = ["describe_space", "describe_tasks", "three_ring_level_ids"]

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


def describe_tasks(specs: Iterable[TaskSpec]) -> str:
    """One line per (task, observation type): id, repeat, observation and action spaces.

    Envs are constructed to read their spaces, so this takes a few seconds for the DMC suite.
    """
    import md_envs

    header = ("suite", "task", "gym id", "obs", "repeat", "observation space", "action space")
    rows = []
    for spec in specs:
        for obs_type in spec.obs_types:
            env = md_envs.make(spec.task, obs_type=obs_type)
            rows.append(
                (
                    spec.suite,
                    spec.task,
                    spec.gym_id,
                    obs_type,
                    str(spec.action_repeat),
                    describe_space(env.observation_space),
                    describe_space(env.action_space),
                )
            )
            env.close()
    widths = [max(len(r[i]) for r in rows + [header]) for i in range(len(header))]
    lines = [
        "  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip()
        for row in [header] + rows
    ]
    return "\n".join(lines)
