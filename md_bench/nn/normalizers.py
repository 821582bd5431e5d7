"""Return normalisation by a percentile range (DreamerV3 Sec. 2, "actor learning", Eq. 9)."""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["PercentileNormalizer"]


class PercentileNormalizer(nn.Module):
    """S = EMA(P_high) - EMA(P_low) of the returns; the actor divides advantages by max(limit, S).

    The EMAs start at zero (as in V3-23) and live in buffers so they are checkpointed with the module.
    Percentiles use linear interpolation and are computed in fp32.
    """

    def __init__(self, decay: float = 0.99, low: float = 5.0, high: float = 95.0, limit: float = 1.0):
        super().__init__()
        self.decay, self.limit = decay, limit
        self.register_buffer("quantiles", torch.tensor([low / 100.0, high / 100.0]), persistent=False)
        self.register_buffer("low", torch.zeros(()))
        self.register_buffer("high", torch.zeros(()))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Move the EMAs towards the percentiles of ``x`` (all elements pooled)."""
        q = torch.quantile(x.detach().float().flatten(), self.quantiles)
        self.low.lerp_(q[0], 1.0 - self.decay)
        self.high.lerp_(q[1], 1.0 - self.decay)

    def stats(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(offset, scale) = (EMA low, max(limit, EMA high - EMA low)); normalised: (x - offset) / scale."""
        return self.low.clone(), torch.clamp(self.high - self.low, min=self.limit)

    def forward(self, x: torch.Tensor, update: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
        """Update with ``x`` (unless ``update`` is False) and return :meth:`stats`."""
        if update:
            self.update(x)
        return self.stats()
