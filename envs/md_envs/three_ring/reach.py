"""How often undirected actions leave ring 1: the measurement that calibrates the difficulty levels.

The case study needs rare but observed transitions (docs/three_ring.md, "Difficulty levels"): the levels
are tuned so that uniformly random actions reach ring 2 in a stated share of 500-step episodes. This is
the one function that measures it, for ``benchmarks/bench_three_ring.py --check`` and the tests.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from md_envs.three_ring.env import ThreeRingEnv

__all__ = ["POLICIES", "ReachCount", "random_reach"]

#: Undirected action distributions: uniform on the box, and N(0, 1) per component clipped to it (closer
#: to an untrained Gaussian actor: more mass at the bounds, variance 0.6 instead of 1/3).
POLICIES: dict[str, Callable[[np.random.Generator, int], np.ndarray]] = {
    "uniform": lambda rng, n: rng.uniform(-1.0, 1.0, (n, 2)),
    "clipped normal": lambda rng, n: np.clip(rng.normal(0.0, 1.0, (n, 2)), -1.0, 1.0),
}


@dataclass(frozen=True)
class ReachCount:
    """Episodes of one undirected policy and how many of them reached rings 2 and 3."""

    episodes: int
    ring2: int
    ring3: int
    max_radius: float  # largest radius [m] the ball's centre reached in any episode

    @property
    def ring2_rate(self) -> float:
        """Share of episodes that reached ring 2."""
        return self.ring2 / self.episodes

    @property
    def ring3_rate(self) -> float:
        """Share of episodes that reached ring 3."""
        return self.ring3 / self.episodes


def random_reach(episodes: int, first_seed: int = 0, policy: str = "uniform", angle: float | None = None,
                 **env_kwargs) -> ReachCount:
    """Run ``episodes`` full episodes of an undirected ``policy`` in ``ThreeRingEnv(**env_kwargs)``.

    Episode i is reset with seed ``first_seed + i`` (its start angle; ``angle`` [rad] fixes it instead),
    and actions come from ``numpy.random.default_rng(first_seed)``, so a seed range is one fixed sample.
    """
    if policy not in POLICIES:
        raise ValueError(f"unknown policy {policy!r}; allowed: {', '.join(POLICIES)}")
    env = ThreeRingEnv(obs_type="state", **env_kwargs)
    rng = np.random.default_rng(first_seed)
    options = None if angle is None else {"angle": angle}
    ring2 = ring3 = 0
    max_radius = 0.0
    for episode in range(episodes):
        env.reset(seed=first_seed + episode, options=options)
        for action in POLICIES[policy](rng, env.episode_length).astype(np.float32):
            info = env.step(action)[-1]
            max_radius = max(max_radius, float(np.hypot(*info["position"])))
        ring2 += int(info["first_reach"][1] >= 0)
        ring3 += int(info["first_reach"][2] >= 0)
    env.close()
    return ReachCount(episodes, ring2, ring3, max_radius)
