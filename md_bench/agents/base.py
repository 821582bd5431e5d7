"""The agent interface of docs/architecture.md, and the policy carry shared by the RSSM agents."""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

import torch

from md_bench.nn.rssm import LatentState

__all__ = ["Agent", "PolicyState"]


class PolicyState(NamedTuple):
    """What ``act`` carries between env steps for N envs: the posterior and the action taken there."""

    latent: LatentState  # [N] posterior after the last observation
    action: torch.Tensor  # [N, A] that step's action in RSSM format (one-hot for discrete spaces)


class Agent(Protocol):
    """What the training loop calls (docs/architecture.md, "Agents")."""

    def init_policy_state(self, n: int) -> Any:
        """Carry for ``n`` parallel envs."""

    def act(self, obs: torch.Tensor, is_first: torch.Tensor, state: Any,
            mode: bool) -> tuple[torch.Tensor, Any]:
        """Env-format actions for a batch of observations, and the next carry."""

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """One training update on a replay batch [B, T]; 0-dim detached metrics."""

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume: networks, optimisers, normalisers, slow critics, counters."""

    def load_state_dict(self, state_dict: dict[str, Any]) -> Any:
        """Restore :meth:`state_dict` exactly."""
