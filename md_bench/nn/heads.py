"""MLP heads that return a :class:`~md_bench.nn.distributions.Distribution` (reward, continue, critic)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from md_bench.nn.distributions import (
    MSE,
    Bernoulli,
    Distribution,
    Gaussian,
    SymlogMSE,
    TwoHot,
    symexp_bins,
    symlog_bins,
)
from md_bench.nn.layers import MLP, output_linear

__all__ = ["HEAD_DISTS", "Head", "HeadConfig"]

HEAD_DISTS = ("symlog_twohot", "symexp_twohot", "mse", "symlog_mse", "gaussian", "binary")


@dataclass
class HeadConfig:
    """An MLP head and its output distribution."""

    units: int = 512  # width of the hidden layers
    layers: int = 2  # number of hidden layers
    dist: str = "symlog_twohot"  # one of HEAD_DISTS; symlog_twohot is V3-23, symexp_twohot V3-24
    outscale: float = 0.0  # init scale of the output layer (0: reward and critic start at exactly 0)
    bins: int = 255  # number of two-hot bins on [-20, 20]
    norm: str = "layer"  # "layer" (V3) or "none" (V2)
    act: str = "silu"  # "silu" (V3) or "elu" (V2)


class Head(nn.Module):
    """Features [..., F] -> distribution over a scalar (``out_dim`` 0) or a vector [..., out_dim]."""

    def __init__(self, in_dim: int, cfg: HeadConfig, out_dim: int = 0):
        super().__init__()
        if cfg.dist not in HEAD_DISTS:
            raise ValueError(f"unknown head dist {cfg.dist!r}; allowed: {', '.join(HEAD_DISTS)}")
        self.cfg, self.out_dim = cfg, out_dim
        twohot = cfg.dist.endswith("twohot")
        if twohot and out_dim:
            raise ValueError("two-hot heads predict scalars (out_dim 0)")
        self.net = MLP(in_dim, cfg.units, cfg.layers, cfg.norm, cfg.act)
        self.out = output_linear(self.net.out_dim, cfg.bins if twohot else max(out_dim, 1), cfg.outscale)
        if twohot:
            make = symlog_bins if cfg.dist == "symlog_twohot" else symexp_bins
            self.register_buffer("bins", make(cfg.bins), persistent=False)

    def raw(self, feat: torch.Tensor) -> torch.Tensor:
        """The output layer's values (logits or means), for callers that slice before building the dist."""
        return self.out(self.net(feat))

    def dist(self, raw: torch.Tensor) -> Distribution:
        """Wrap :meth:`raw` outputs in the configured distribution."""
        kind = self.cfg.dist
        if kind == "symlog_twohot":
            return TwoHot(raw, self.bins)
        if kind == "symexp_twohot":
            return TwoHot(raw, self.bins, squash=_identity, unsquash=_identity)
        if not self.out_dim:
            raw = raw.squeeze(-1)
        ndims = 1 if self.out_dim else 0
        if kind == "binary":
            return Bernoulli(raw)
        if kind == "mse":
            return MSE(raw, ndims)
        if kind == "symlog_mse":
            return SymlogMSE(raw, ndims)
        return Gaussian(raw, 1.0, ndims)

    def forward(self, feat: torch.Tensor) -> Distribution:
        """The head's distribution for features [..., F]."""
        return self.dist(self.raw(feat))


def _identity(x: torch.Tensor) -> torch.Tensor:
    return x
