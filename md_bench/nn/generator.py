"""Mind Dreamer's state generator G(s, eps) (paper Sec. 3.2 and the hyperparameter table: 2 + 2 MLP layers).

From a replayed posterior state s and noise eps ~ N(0, I) it produces a full RSSM latent state s': the
deterministic part through tanh (the GRU state lives in [-1, 1]) and the categorical part as straight-through
samples of unimix categoricals, so scores of s' differentiate back into the generator.

``mode`` says what the networks output. ``absolute``: s' itself (h' = tanh(out), logits' = out). ``residual``:
a jump from s (h' = tanh(atanh(h) + out), logits' = log q(z | s) + out, q being s's distribution before its
unimix, so that G's own unimix gives back exactly p(z | s)). The output layers start at zero
(``outscale``), so an untrained residual G returns s's deterministic state and s's latent distribution, and
s' stays near the states the decoder and the value heads were trained on. Measured on Three-Ring (state
obs, 4k env steps): absolute G decoded to ball positions a median 3-6 m off a 1 m field; see
docs/mind_dreamer.md. ``identity``: no jump at all, s' = (h, z ~ p(z | s)) with the stochastic latent
resampled (the networks are not used): the baseline that tells what a learned G adds over re-drawing z.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from md_bench.nn.distributions import OneHotCategorical
from md_bench.nn.layers import MLP, output_linear
from md_bench.nn.optim import OptimConfig
from md_bench.nn.rssm import LatentState

__all__ = ["GENERATOR_MODES", "Generator", "GeneratorConfig"]

GENERATOR_MODES = ("residual", "absolute", "identity")


@dataclass
class GeneratorConfig:
    """Sizes of G; the paper fixes only the layer counts (2 encoder, 2 dynamics)."""

    units: int = 512  # width of every hidden layer (our choice: the RSSM's hidden width)
    enc_layers: int = 2  # encoder MLP layers on [feat(s), eps]
    dyn_layers: int = 2  # dynamics MLP layers producing the new state
    noise: int = 32  # size of eps (our choice)
    mode: str = "residual"  # "residual": s' = s + a learned jump; "absolute": s' from scratch; "identity":
    # s' = s with z resampled from p(z | s) (no learned jump; see above)
    unimix: float = 0.01  # uniform mixture of the generated categoricals, as the RSSM's
    outscale: float = 0.0  # init scale of the output layers (0: an untrained residual G returns s)
    norm: str = "layer"  # "layer" or "none"
    act: str = "silu"  # activation
    optim: OptimConfig = field(default_factory=lambda: OptimConfig(lr=1e-4, eps=1e-8, clip=100.0))  # optim


class Generator(nn.Module):
    """G(s, eps) -> s' for RSSM states with ``deter`` units and ``stoch`` x ``classes`` latents."""

    def __init__(self, deter: int, stoch: int, classes: int, cfg: GeneratorConfig):
        super().__init__()
        self.cfg, self.stoch, self.classes = cfg, stoch, classes
        feat_dim = deter + stoch * classes
        self.enc = MLP(feat_dim + cfg.noise, cfg.units, cfg.enc_layers, cfg.norm, cfg.act)
        self.dyn = MLP(self.enc.out_dim, cfg.units, cfg.dyn_layers, cfg.norm, cfg.act)
        self.deter_out = output_linear(self.dyn.out_dim, deter, cfg.outscale)
        self.logits_out = output_linear(self.dyn.out_dim, stoch * classes, cfg.outscale)

    def forward(self, start: LatentState, noise: torch.Tensor | None = None) -> LatentState:
        """Generated states [N] from anchors ``start`` [N] (``noise`` [N, noise]; drawn when None)."""
        if self.cfg.mode == "identity":  # h kept, z redrawn from s's own (unimixed) distribution
            return LatentState(start.deter, start.dist().sample().to(start.stoch.dtype), start.logits)
        feat = start.feat()
        if noise is None:
            noise = torch.randn(*feat.shape[:-1], self.cfg.noise, device=feat.device, dtype=feat.dtype)
        x = self.dyn(self.enc(torch.cat([feat, noise.to(feat.dtype)], -1)))
        deter = self.deter_out(x).float()
        logits = self.logits_out(x).float().reshape(*x.shape[:-1], self.stoch, self.classes)
        if self.cfg.mode == "residual":
            deter = deter + torch.atanh(start.deter.float().clamp(-0.999, 0.999))
            logits = logits + self._before_unimix(start.logits.float())
        elif self.cfg.mode != "absolute":
            allowed = ", ".join(GENERATOR_MODES)
            raise ValueError(f"unknown generator mode {self.cfg.mode!r}; allowed: {allowed}")
        deter = torch.tanh(deter)
        dist = OneHotCategorical(logits, unimix=self.cfg.unimix, event_ndims=1)
        return LatentState(deter, dist.sample(), dist.logits)

    def _before_unimix(self, log_probs: torch.Tensor) -> torch.Tensor:
        """The log of q where p = (1 - u) q + u / K: the residual base, so G's unimix of q gives back p."""
        u = self.cfg.unimix
        if u <= 0:
            return log_probs
        q = (log_probs.exp() - u / log_probs.shape[-1]) / (1.0 - u)
        return torch.log(q.clamp(min=1e-8))
