"""Mixed precision as a config switch: bf16 autocast for matmuls and convs, fp32 everywhere else.

LayerNorm (:mod:`md_bench.nn.layers`), distributions and losses (:mod:`md_bench.nn.distributions`) and the
return percentiles cast to fp32 themselves, so only the forward passes need this context.
"""

from __future__ import annotations

import contextlib

import torch

__all__ = ["PRECISIONS", "autocast", "to_compute_dtype"]

PRECISIONS = ("fp32", "bf16")


def autocast(device: torch.device, precision: str) -> contextlib.AbstractContextManager:
    """bf16 autocast on ``device`` for ``precision == "bf16"``; a no-op context for fp32."""
    if precision not in PRECISIONS:
        raise ValueError(f"unknown precision {precision!r}; allowed: {', '.join(PRECISIONS)}")
    if precision == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(device_type=device.type, dtype=torch.bfloat16)


def to_compute_dtype(x: torch.Tensor) -> torch.Tensor:
    """``x`` in the autocast dtype when autocast is on for its device, else unchanged.

    Autocast casts a layer's fp32 input at every layer that reads it; a feature read by several heads is
    cast once here instead (and its gradient summed once in the backward pass).
    """
    kind = x.device.type
    if hasattr(torch, "get_autocast_dtype") and torch.is_autocast_enabled(kind):
        return x.to(torch.get_autocast_dtype(kind))
    return x
