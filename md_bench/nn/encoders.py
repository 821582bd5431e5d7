"""Observation encoders: a strided CNN for 64x64 images and an MLP for vectors (DreamerV3 App. B).

Both take observations already preprocessed by the world model (images ``x/255 - 0.5`` in HWC layout,
vectors as float) and return a flat embedding [..., E].
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from md_bench.nn.layers import MLP, conv_block
from md_bench.nn.transforms import symlog

__all__ = ["CNNEncoder", "EncoderConfig", "MLPEncoder", "conv_padding"]


@dataclass
class EncoderConfig:
    """Encoder sizes; the CNN is used for image observations, the MLP for vectors."""

    cnn_depth: int = 32  # channels of the first conv; doubled at each stage (32, 64, 128, 256)
    cnn_kernels: tuple[int, ...] = (4, 4, 4, 4)  # one stride-2 conv per entry (4 stages: 64x64 -> 4x4)
    cnn_padding: str = "same"  # "same" halves the resolution exactly (V3); "valid" is V2's unpadded conv
    mlp_units: int = 1024  # width of the vector encoder (V3-23 keeps 5 x 1024 for vectors at every size)
    mlp_layers: int = 5  # depth of the vector encoder
    symlog_inputs: bool = True  # symlog vector inputs (V3); False for V2
    norm: str = "layer"  # "layer" (V3) or "none" (V2)
    act: str = "silu"  # "silu" (V3) or "elu" (V2)


def conv_padding(kernel: int, padding: str) -> int:
    """Symmetric padding of a stride-2 conv: 'same' maps an even size n to n / 2 (needs an even kernel)."""
    if padding == "valid":
        return 0
    if padding != "same":
        raise ValueError(f"unknown padding {padding!r}; allowed: same, valid")
    if kernel % 2:
        raise ValueError(f"'same' padding with stride 2 needs an even kernel, got {kernel}")
    return (kernel - 2) // 2


class CNNEncoder(nn.Module):
    """Stride-2 convs, each followed by a per-pixel channel LayerNorm and the activation.

    Runs in channels_last memory: the HWC input permuted to NCHW already has that layout, so no copies.
    """

    def __init__(self, shape: tuple[int, int, int], cfg: EncoderConfig):
        super().__init__()
        height, width, channels = shape
        layers: list[nn.Module] = []
        in_ch = channels
        for i, kernel in enumerate(cfg.cnn_kernels):
            out_ch = cfg.cnn_depth * 2**i
            conv = nn.Conv2d(in_ch, out_ch, kernel, stride=2, padding=conv_padding(kernel, cfg.cnn_padding),
                             bias=cfg.norm == "none")
            layers += conv_block(conv, out_ch, cfg.norm, cfg.act)
            in_ch = out_ch
        self.net = nn.Sequential(*layers).to(memory_format=torch.channels_last)
        self.shape = shape
        with torch.no_grad():
            out = self.net(torch.zeros(1, channels, height, width).to(memory_format=torch.channels_last))
        self.out_shape = tuple(out.shape[1:])
        self.out_dim = int(out.numel())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """[..., H, W, C] -> [..., E]."""
        batch = x.shape[:-3]
        x = x.reshape(-1, *self.shape).permute(0, 3, 1, 2)
        x = self.net(x)
        return x.permute(0, 2, 3, 1).reshape(*batch, self.out_dim)


class MLPEncoder(nn.Module):
    """Dense blocks on (symlog-ed) vector observations."""

    def __init__(self, in_dim: int, cfg: EncoderConfig):
        super().__init__()
        self.symlog_inputs = cfg.symlog_inputs
        self.net = MLP(in_dim, cfg.mlp_units, cfg.mlp_layers, cfg.norm, cfg.act)
        self.out_dim = self.net.out_dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """[..., D] -> [..., E]."""
        return self.net(symlog(x) if self.symlog_inputs else x)
