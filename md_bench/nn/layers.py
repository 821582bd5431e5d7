"""Dense and conv building blocks with DreamerV3's initialisation, norm and activation choices.

V3 (Hafner et al. 2023, App. B): LayerNorm (eps 1e-3) + SiLU after every hidden layer, no bias on a layer
followed by a norm, hidden weights truncated-normal (fan average), output layers variance-scaling uniform
with an ``outscale`` (0 for the reward and critic outputs). V2 uses ELU without norm: both are arguments.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

__all__ = [
    "conv_block",
    "ChannelLayerNorm",
    "Dense",
    "LayerNorm",
    "MLP",
    "activation",
    "init_",
    "output_linear",
]

_TRUNC_NORMAL_STD = 0.87962566103423978  # std of a unit normal truncated to [-2, 2]
ACTIVATIONS = {"silu": nn.SiLU, "elu": nn.ELU, "relu": nn.ReLU, "tanh": nn.Tanh, "none": nn.Identity}
NORMS = ("layer", "none")


def activation(name: str) -> nn.Module:
    """The activation module called ``name`` (one of ACTIVATIONS)."""
    if name not in ACTIVATIONS:
        raise ValueError(f"unknown activation {name!r}; allowed: {', '.join(ACTIVATIONS)}")
    return ACTIVATIONS[name]()


def _fans(module: nn.Module) -> tuple[int, int]:
    w = module.weight
    if isinstance(module, nn.Linear):
        return w.shape[1], w.shape[0]
    receptive = w.shape[2] * w.shape[3]
    if isinstance(module, nn.ConvTranspose2d):  # weight [in, out, kh, kw]
        return w.shape[0] * receptive, w.shape[1] * receptive
    return w.shape[1] * receptive, w.shape[0] * receptive  # Conv2d weight [out, in, kh, kw]


@torch.no_grad()
def init_(module: nn.Module, dist: str = "trunc_normal", fan: str = "avg", scale: float = 1.0) -> nn.Module:
    """Variance-scaling init of a Linear/Conv2d/ConvTranspose2d in place; biases start at zero.

    ``trunc_normal``: std sqrt(scale / fan) corrected for the [-2 sigma, 2 sigma] truncation;
    ``uniform``: limit sqrt(3 scale / fan). ``scale=0`` zeroes the weight (V3's outscale 0).
    """
    if module.bias is not None:
        module.bias.zero_()
    if scale == 0.0:
        module.weight.zero_()
        return module
    fan_in, fan_out = _fans(module)
    denom = {"avg": (fan_in + fan_out) / 2, "in": fan_in, "out": fan_out}[fan]
    if dist == "trunc_normal":
        std = math.sqrt(scale / denom) / _TRUNC_NORMAL_STD
        nn.init.trunc_normal_(module.weight, 0.0, std, -2 * std, 2 * std)
    elif dist == "uniform":
        limit = math.sqrt(3 * scale / denom)
        nn.init.uniform_(module.weight, -limit, limit)
    else:
        raise ValueError(f"unknown init {dist!r}; allowed: trunc_normal, uniform")
    return module


class LayerNorm(nn.LayerNorm):
    """LayerNorm over the last axis with fp32 statistics and fp32 parameters, also under bf16 autocast.

    A bf16 input is normalised by the mixed-precision kernel (fp32 mean, variance and affine; the output
    rounded to bf16, as the next matmul would round it anyway). ``fp32_output`` returns fp32 instead, for
    values that feed fp32 arithmetic (the GRU gates). CUDA autocast runs layer norms in fp32 regardless.
    """

    def __init__(self, dim: int, eps: float = 1e-3, fp32_output: bool = False):
        super().__init__(dim, eps=eps)
        self.fp32_output = fp32_output

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalise the last axis."""
        if self.fp32_output:
            x = x.float()
        return F.layer_norm(x, self.normalized_shape, self.weight, self.bias, self.eps)


class ChannelLayerNorm(LayerNorm):
    """LayerNorm over the channels of an NCHW tensor at each pixel (V3's norm after each conv).

    With channels_last memory the permutes are free: the layer norm runs on contiguous NHWC memory.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalise the channels of [N, C, H, W] at each pixel."""
        return super().forward(x.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)


def _norm(name: str, dim: int, eps: float) -> nn.Module:
    if name not in NORMS:
        raise ValueError(f"unknown norm {name!r}; allowed: {', '.join(NORMS)}")
    return LayerNorm(dim, eps) if name == "layer" else nn.Identity()


class Dense(nn.Sequential):
    """Linear (no bias when a norm follows) -> norm -> activation."""

    def __init__(self, in_dim: int, out_dim: int, norm: str = "layer", act: str = "silu", eps: float = 1e-3):
        linear = init_(nn.Linear(in_dim, out_dim, bias=norm == "none"))
        super().__init__(linear, _norm(norm, out_dim, eps), activation(act))


class MLP(nn.Sequential):
    """``layers`` Dense blocks of ``units``; the output width is ``units`` (``in_dim`` if ``layers`` is 0)."""

    def __init__(self, in_dim: int, units: int, layers: int, norm: str = "layer", act: str = "silu",
                 eps: float = 1e-3):
        dims = [in_dim] + [units] * layers
        super().__init__(*[Dense(a, b, norm, act, eps) for a, b in zip(dims[:-1], dims[1:], strict=True)])
        self.out_dim = dims[-1]


def conv_block(conv: nn.Module, channels: int, norm: str, act: str) -> list[nn.Module]:
    """A hidden conv (or transposed conv) layer: initialised conv, channel LayerNorm (or none), activation.

    Shared by the CNN encoder and decoder so both stacks build their hidden layers the same way.
    """
    return [init_(conv), ChannelLayerNorm(channels) if norm == "layer" else nn.Identity(), activation(act)]


def output_linear(in_dim: int, out_dim: int, outscale: float = 1.0) -> nn.Linear:
    """A head's final Linear: variance-scaling uniform init scaled by ``outscale`` (0 gives zeros)."""
    return init_(nn.Linear(in_dim, out_dim), dist="uniform", scale=outscale)
