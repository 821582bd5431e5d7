"""Mixed precision as a config switch: bf16 autocast for matmuls and convs, fp32 everywhere else.

LayerNorm (:mod:`md_bench.nn.layers`), distributions and losses (:mod:`md_bench.nn.distributions`) and the
return percentiles cast to fp32 themselves, so only the forward passes need this context.

``agent.precision`` is ``auto`` (the default), ``fp32`` or ``bf16``. ``auto`` follows where DreamerV3's
reference computes in bf16 (``jax.compute_dtype: bfloat16`` on its default GPU platform): bf16 on a CUDA
device that supports it, fp32 on CPU, where bf16 autocast is emulated and the exactness tests pin fp32
(docs/backbone.md, "Precision"). Agents resolve it once when they are built.
"""

from __future__ import annotations

import contextlib

import torch

__all__ = ["COMPUTE_PRECISIONS", "PRECISIONS", "autocast", "resolve_precision", "to_compute_dtype"]

#: What a forward pass computes in.
COMPUTE_PRECISIONS = ("fp32", "bf16")
#: What ``agent.precision`` may say: a compute precision, or ``auto`` (chosen by device).
PRECISIONS = (*COMPUTE_PRECISIONS, "auto")


def resolve_precision(precision: str, device: torch.device | str) -> str:
    """``precision`` with ``auto`` replaced: bf16 on a CUDA device with bf16 support, else fp32.

    ``device`` may be a run's ``run.device`` string (``auto`` = CUDA when visible). Explicit values pass
    through unchanged, so resolving twice is harmless.
    """
    if precision != "auto":
        return precision
    if str(device) == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    cuda = torch.device(device).type == "cuda" and torch.cuda.is_available()
    return "bf16" if cuda and torch.cuda.is_bf16_supported() else "fp32"


def autocast(device: torch.device, precision: str) -> contextlib.AbstractContextManager:
    """bf16 autocast on ``device`` for ``precision == "bf16"``; a no-op context for fp32.

    ``auto`` is refused: an agent resolves it once (:func:`resolve_precision`) so every pass agrees.
    """
    if precision not in COMPUTE_PRECISIONS:
        raise ValueError(f"unknown precision {precision!r}; allowed: {', '.join(COMPUTE_PRECISIONS)} "
                         "('auto' is resolved by resolve_precision first)")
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
