"""The agent interface of docs/architecture.md, and the policy carry shared by the RSSM agents."""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

import numpy as np
import torch

from md_bench.nn.rssm import LatentState

__all__ = ["Agent", "PolicyState", "decoded_starts"]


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


@torch.no_grad()
def decoded_starts(wm: Any, start: LatentState, generated: torch.Tensor, n: int) -> dict[str, np.ndarray]:
    """The decoded observations of ``n`` evenly spaced imagination starts [N] and whether each was generated.

    Images come back as uint8 [n, H, W, C]; vectors as float32 [n, D] (for the Three-Ring state obs the
    first two entries are the ball's position scaled to [-1, 1], which the case study plots).
    """
    index = torch.linspace(0, start.deter.shape[0] - 1, min(n, start.deter.shape[0]),
                           device=start.deter.device).long()
    obs = wm.decode(start.map(lambda x: x[index])).pred().float()
    if wm.is_image:
        obs = ((obs + 0.5) * 255.0).clamp(0, 255).to(torch.uint8)
    return {"obs": obs.cpu().numpy(), "generated": generated[index].bool().cpu().numpy()}
