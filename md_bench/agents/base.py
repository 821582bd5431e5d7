"""The agent interface of docs/architecture.md, and the policy carry shared by the RSSM agents."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple, Protocol

import numpy as np
import torch

from md_bench.errors import UserError
from md_bench.nn.rssm import RSSM, LatentState

__all__ = [
    "Agent", "PolicyState", "check_choices", "check_learner", "decoded_starts", "predicted_reward",
    "zero_latent",
]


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


def zero_latent(rssm: RSSM, n: int, device: torch.device) -> LatentState:
    """An all-zero RSSM state for ``n`` envs: the carry before the first observation (``act`` resets it)."""
    zeros = torch.zeros(n, rssm.cfg.stoch, rssm.cfg.classes, device=device)
    return LatentState(torch.zeros(n, rssm.deter_dim, device=device), zeros, zeros)


def predicted_reward(wm: Any, feat: torch.Tensor) -> torch.Tensor:
    """The reward head's prediction at imagined states s_1..s_H (``feat`` [H + 1, N, F]): r of t -> t + 1."""
    return wm.reward(feat[1:]).pred()


def _get(cfg: Any, path: str) -> Any:
    for part in path.split("."):
        cfg = getattr(cfg, part)
    return cfg


def check_choices(cfg: Any, choices: Mapping[str, tuple[str, ...]], prefix: str = "agent.") -> None:
    """UserError naming the first dotted field of ``cfg`` whose value is outside its allowed ``choices``."""
    for path, allowed in choices.items():
        value = _get(cfg, path)
        if value not in allowed:
            raise UserError(f"{prefix}{path}={value!r} is not allowed; choose one of: {', '.join(allowed)}")


def check_learner(ac: Any, name: str) -> None:
    """UserError for a learner whose horizon, slow-critic period, discount or lambda is out of range."""
    if ac.horizon < 1 or ac.slow_every < 1:
        raise UserError(f"agent.{name}.horizon and slow_every must be at least 1")
    if not 0.0 < ac.discount <= 1.0 or not 0.0 <= ac.lam <= 1.0:
        raise UserError(f"agent.{name}.discount must be in (0, 1] and lam in [0, 1]")
