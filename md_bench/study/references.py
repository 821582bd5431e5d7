"""The study's upper and lower references: the scripted expert and uniformly random actions, run in the env.

Each reference policy runs in ``md_envs.make(task, obs_type="state")``, the task of the runs' difficulty
level (the dynamics do not depend on the observation type), for the same seeds and the same env-step budget
as the trained runs, episode after episode, and reports the first hitting times of rings 2 and 3 and its
episode returns. The first reset of a seed is seeded with that seed; later resets continue the env's own
random stream.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import md_envs
from md_bench.errors import UserError
from md_bench.study.hitting import RINGS, HittingTime
from md_bench.study.three_ring import TASK

__all__ = ["POLICIES", "ReferenceRollout", "run_reference"]

POLICIES = ("expert", "random")


@dataclass(frozen=True)
class ReferenceRollout:
    """What one reference policy did with one seed within the budget."""

    policy: str
    seed: int
    budget: int
    env_steps: int  # steps actually run (a rollout stops early once every ring has been reached)
    first_hits: dict[int, int | None]  # ring -> env step of its first hit (None: never)
    returns: tuple[float, ...]  # return of every complete episode

    def hitting_times(self) -> list[HittingTime]:
        """One record per ring, censored at the budget where never reached."""
        return [HittingTime(self.policy, self.seed, ring, self.first_hits[ring], self.budget)
                for ring in RINGS]


def run_reference(policy: str, seed: int, budget: int, task: str = TASK) -> ReferenceRollout:
    """Up to ``budget`` env steps of ``policy`` on ``task``; stops after the episode that reaches ring 3."""
    if policy not in POLICIES:
        raise UserError(f"unknown reference policy {policy!r}; allowed: {', '.join(POLICIES)}")
    env = md_envs.make(task, obs_type="state")
    base = env.unwrapped
    rng = np.random.default_rng(seed)
    hits: dict[int, int | None] = {ring: None for ring in RINGS}
    returns: list[float] = []
    steps = 0
    env.reset(seed=seed)
    episode_return = 0.0
    while steps < budget:
        action = base.expert_action() if policy == "expert" else rng.uniform(-1.0, 1.0, 2).astype(np.float32)
        _, reward, terminated, truncated, info = env.step(action)
        steps += 1
        episode_return += float(reward)
        ring = int(info["ring"])
        for k in RINGS:
            if ring == k and hits[k] is None:
                hits[k] = steps
        if terminated or truncated:
            returns.append(episode_return)
            episode_return = 0.0
            if all(hit is not None for hit in hits.values()):
                break
            env.reset()
    env.close()
    return ReferenceRollout(policy, seed, budget, steps, hits, tuple(returns))
