"""Evaluation episodes with the agent's mode policy on a separate env instance."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

__all__ = ["evaluate", "to_tensor"]


def to_tensor(array: np.ndarray, device: torch.device) -> torch.Tensor:
    """Numpy -> torch on ``device`` without changing the dtype (uint8 images stay uint8)."""
    return torch.as_tensor(array).to(device, non_blocking=True)


@torch.no_grad()
def evaluate(
    agent, env: gym.Env, episodes: int, seed: int, device: torch.device, mode: bool = True
) -> list[float]:
    """Returns of ``episodes`` full episodes, the first reset seeded with ``seed``."""
    returns = []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        state = agent.init_policy_state(1)
        is_first, total, done = True, 0.0, False
        while not done:
            action, state = agent.act(
                to_tensor(obs[None], device), to_tensor(np.array([is_first]), device), state, mode=mode
            )
            obs, reward, terminated, truncated, _ = env.step(action[0].cpu().numpy())
            total += float(reward)
            is_first, done = False, terminated or truncated
        returns.append(total)
    return returns
