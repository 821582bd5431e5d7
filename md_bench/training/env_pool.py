"""Environments stepped in lockstep, producing rows in the replay convention (docs/architecture.md).

A finished episode's last row (``is_last``) is followed by its reset row (``is_first``, reward 0); the
reset consumes no env step. Each env instance gets its own seed, derived from the run seed and the
number of resumes by :func:`env_seeds` (a resumed run does not replay the episodes it already saw).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

import md_envs

__all__ = ["EnvPool", "Episode", "Rows", "env_seeds"]


def env_seeds(run_seed: int, resumes: int, n: int) -> list[int]:
    """One independent seed per env instance (``SeedSequence.spawn``), a function of the run seed."""
    seq = np.random.SeedSequence([run_seed, resumes])
    return [int(s.generate_state(1)[0]) for s in seq.spawn(n)]


@dataclass
class Rows:
    """One row per env: the current observation and the flags and reward that came with it."""

    obs: np.ndarray
    reward: np.ndarray
    is_first: np.ndarray
    is_last: np.ndarray
    is_terminal: np.ndarray


@dataclass
class Episode:
    """A finished episode: its return, length in env steps (frames after action repeat) and the env's stats.

    ``stats`` is the final step's ``info["episode_stats"]`` (a flat dict of numbers) when the env gives one,
    e.g. the Three-Ring env's ring reached and first-reach steps.
    """

    env_index: int
    ret: float
    length: int
    stats: dict = field(default_factory=dict)


class EnvPool:
    """``n`` envs of one task; ``step`` takes one action per env and returns the next rows."""

    def __init__(self, make_env: Callable[[], gym.Env], n: int, seeds: list[int]):
        assert len(seeds) == n, f"{len(seeds)} seeds for {n} envs"
        self.envs = [make_env() for _ in range(n)]
        self.seeds = seeds
        self.action_repeat = md_envs.action_repeat(self.envs[0])
        self.observation_space = self.envs[0].observation_space
        self.action_space = self.envs[0].action_space
        self._returns = np.zeros(n)
        self._lengths = np.zeros(n, np.int64)
        self.rows = self._reset_all()

    def __len__(self) -> int:
        """Number of envs."""
        return len(self.envs)

    def _reset_all(self) -> Rows:
        obs = [env.reset(seed=seed)[0] for env, seed in zip(self.envs, self.seeds, strict=True)]
        n = len(self.envs)
        return Rows(
            np.stack(obs), np.zeros(n, np.float32), np.ones(n, bool), np.zeros(n, bool), np.zeros(n, bool)
        )

    def step(self, actions: np.ndarray) -> tuple[Rows, int, list[Episode]]:
        """Step every env that is not at an episode end, reset the others.

        Returns the next rows, the number of env steps taken (frames after action repeat) and the
        episodes that finished with this step.
        """
        prev, episodes, frames = self.rows, [], 0
        out = Rows(
            prev.obs.copy(),
            np.zeros(len(self), np.float32),
            np.zeros(len(self), bool),
            np.zeros(len(self), bool),
            np.zeros(len(self), bool),
        )
        for i, env in enumerate(self.envs):
            if prev.is_last[i]:
                out.obs[i] = env.reset()[0]
                out.is_first[i] = True
                continue
            obs, reward, terminated, truncated, info = env.step(actions[i])
            taken = int(info.get("frames", self.action_repeat))  # ActionRepeat: fewer at an episode end
            frames += taken
            out.obs[i], out.reward[i] = obs, reward
            out.is_last[i], out.is_terminal[i] = terminated or truncated, terminated
            self._returns[i] += reward
            self._lengths[i] += taken
            if out.is_last[i]:
                stats = dict(info.get("episode_stats", {}))
                episodes.append(Episode(i, float(self._returns[i]), int(self._lengths[i]), stats))
                self._returns[i], self._lengths[i] = 0.0, 0
        self.rows = out
        return out, frames, episodes

    def close(self) -> None:
        """Close every env."""
        for env in self.envs:
            env.close()
