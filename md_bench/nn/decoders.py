"""Observation decoders from the latent feature: transposed CNN for images, MLP for vectors (V3 App. B).

They return the mean in the preprocessed space (images ``x/255 - 0.5``, vectors symlog space when the
world model uses symlog-MSE); the world model wraps it in the configured output distribution.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from md_bench.nn.encoders import conv_padding
from md_bench.nn.layers import MLP, conv_block, init_, output_linear

__all__ = ["CNNDecoder", "DecoderConfig", "MLPDecoder"]


@dataclass
class DecoderConfig:
    """Decoder sizes and output distributions."""

    cnn_depth: int = 32  # channels of the last hidden transposed conv; doubled towards the input (256 at 4x4)
    cnn_kernels: tuple[int, ...] = (4, 4, 4, 4)  # one stride-2 transposed conv per entry
    cnn_padding: str = "same"  # "same" doubles the resolution exactly (V3); "valid" starts from 1x1 (V2)
    cnn_start_channels: int = 0  # channels of the linear input grid; 0: 2^(n-1) cnn_depth (V3); V2: 32 depth
    mlp_units: int = 1024  # width of the vector decoder
    mlp_layers: int = 5  # depth of the vector decoder
    image_dist: str = "mse"  # "mse": squared error summed over pixels (V3); "gaussian": Normal(mu, 1) (V2)
    vector_dist: str = "symlog_mse"  # "symlog_mse" (V3), "mse" or "gaussian" (V2)
    norm: str = "layer"  # "layer" (V3) or "none" (V2)
    act: str = "silu"  # "silu" (V3) or "elu" (V2)
    outscale: float = 1.0  # init scale of the output layer


class CNNDecoder(nn.Module):
    """Linear to a minres x minres x (2^(n-1) depth) grid, then n stride-2 transposed convs to the image.

    ``cnn_start_channels`` widens that grid: DreamerV2 projects to 1 x 1 x (32 depth) before its first
    transposed conv (1536 channels at depth 48).
    """

    def __init__(self, feat_dim: int, shape: tuple[int, int, int], cfg: DecoderConfig):
        super().__init__()
        height, width, channels = shape
        stages = len(cfg.cnn_kernels)
        self.minres = height // 2**stages if cfg.cnn_padding == "same" else 1
        self.start_ch = cfg.cnn_start_channels or cfg.cnn_depth * 2 ** (stages - 1)
        self.inp = init_(nn.Linear(feat_dim, self.minres * self.minres * self.start_ch))
        layers: list[nn.Module] = []
        in_ch = self.start_ch
        for i, kernel in enumerate(cfg.cnn_kernels):
            last = i == stages - 1
            out_ch = channels if last else cfg.cnn_depth * 2 ** (stages - 2 - i)
            pad = conv_padding(kernel, cfg.cnn_padding)
            conv = nn.ConvTranspose2d(in_ch, out_ch, kernel, stride=2, padding=pad,
                                      bias=last or cfg.norm == "none")
            if last:
                layers.append(init_(conv, dist="uniform", scale=cfg.outscale))
            else:
                layers += conv_block(conv, out_ch, cfg.norm, cfg.act)
            in_ch = out_ch
        self.net = nn.Sequential(*layers).to(memory_format=torch.channels_last)
        self.shape = shape
        with torch.no_grad():
            out = self.net(torch.zeros(1, self.start_ch, self.minres, self.minres))
        if tuple(out.shape[1:]) != (channels, height, width):
            raise ValueError(f"decoder kernels {cfg.cnn_kernels} with {cfg.cnn_padding!r} padding give "
                             f"{tuple(out.shape[1:])}, not the image shape {(channels, height, width)}")

    def forward(self, feat: torch.Tensor) -> torch.Tensor:
        """[..., F] -> [..., H, W, C]."""
        batch = feat.shape[:-1]
        x = self.inp(feat.reshape(-1, feat.shape[-1]))
        if self.minres == 1 and self.net[0].padding == (0, 0):
            x = self.net[1:](self._first_from_1x1(x))
        else:
            x = x.reshape(-1, self.minres, self.minres, self.start_ch).permute(0, 3, 1, 2)  # channels_last
            x = self.net(x)
        return x.permute(0, 2, 3, 1).reshape(*batch, *self.shape)

    def _first_from_1x1(self, x: torch.Tensor) -> torch.Tensor:
        """The first transposed conv on a 1 x 1 grid (V2) as the one matmul it is: [N, C] -> [N, C', k, k].

        Same maths as ``self.net[0]`` (each output pixel is one kernel tap times the single input pixel);
        torch's ConvTranspose2d kernel runs this shape about 5x slower on CPU.
        """
        conv = self.net[0]
        out = x @ conv.weight.flatten(1).to(x.dtype)  # weight [C, C', k, k]
        out = out.reshape(x.shape[0], *conv.weight.shape[1:])
        if conv.bias is not None:
            out = out + conv.bias.to(out.dtype)[:, None, None]
        return out.contiguous(memory_format=torch.channels_last)


class MLPDecoder(nn.Module):
    """Dense blocks then a linear output of the vector's size."""

    def __init__(self, feat_dim: int, out_dim: int, cfg: DecoderConfig):
        super().__init__()
        self.net = MLP(feat_dim, cfg.mlp_units, cfg.mlp_layers, cfg.norm, cfg.act)
        self.out = output_linear(self.net.out_dim, out_dim, cfg.outscale)

    def forward(self, feat: torch.Tensor) -> torch.Tensor:
        """[..., F] -> [..., D]."""
        return self.out(self.net(feat))
