"""A printable catalogue of the registered tasks and their spaces (what ``md-bench envs`` shows)."""

from __future__ import annotations

from collections.abc import Iterable

import gymnasium as gym

from md_envs.suites import TaskSpec

__all__ = ["describe_space", "describe_tasks"]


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
