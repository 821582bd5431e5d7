"""Symlog and its inverse (DreamerV3, Hafner et al. 2023, Eq. 1): squash targets of unknown scale."""

from __future__ import annotations

import torch

__all__ = ["symexp", "symlog"]


def symlog(x: torch.Tensor) -> torch.Tensor:
    """sign(x) * log(1 + |x|): identity near zero, logarithmic for large magnitudes."""
    return torch.sign(x) * torch.log1p(torch.abs(x))


def symexp(x: torch.Tensor) -> torch.Tensor:
    """sign(x) * (exp(|x|) - 1), the inverse of :func:`symlog`."""
    return torch.sign(x) * torch.expm1(torch.abs(x))
