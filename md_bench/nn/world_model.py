"""World model: encoder + RSSM + decoder + reward and continue heads (DreamerV3 Sec. 2, Eq. 4-5).

Takes replay batches in the project's convention (docs/architecture.md, "Replay batches"): the RSSM step
that observes o_t is fed a_{t-1} (zero where ``is_first``), the reward head at state t predicts
``reward[t]`` and the continue head predicts ``1 - is_terminal[t]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from md_bench.nn.decoders import CNNDecoder, DecoderConfig, MLPDecoder
from md_bench.nn.distributions import MSE, Distribution, Gaussian, SymlogMSE
from md_bench.nn.encoders import CNNEncoder, EncoderConfig, MLPEncoder
from md_bench.nn.heads import Head, HeadConfig
from md_bench.nn.optim import OptimConfig
from md_bench.nn.precision import to_compute_dtype
from md_bench.nn.rssm import RSSM, KLConfig, LatentState, Policy, RSSMConfig, kl_loss

__all__ = ["WorldModel", "WorldModelConfig", "WorldModelOutput"]


@dataclass
class WorldModelConfig:
    """Everything the world model learns with (V3-23 defaults at the ``small`` size)."""

    rssm: RSSMConfig = field(default_factory=RSSMConfig)  # sequence model and latents
    encoder: EncoderConfig = field(default_factory=EncoderConfig)  # observation encoder
    decoder: DecoderConfig = field(default_factory=DecoderConfig)  # observation decoder
    reward: HeadConfig = field(default_factory=HeadConfig)  # reward head (two-hot, zero-initialised output)
    cont: HeadConfig = field(default_factory=lambda: HeadConfig(dist="binary", outscale=1.0))  # continue head
    use_cont: bool = True  # learn the continue head; False treats every state as non-terminal (V2 on DMC)
    kl: KLConfig = field(default_factory=KLConfig)  # dyn/rep KL weights and free bits
    rec_scale: float = 1.0  # weight of the observation reconstruction loss
    reward_scale: float = 1.0  # weight of the reward loss
    cont_scale: float = 1.0  # weight of the continue loss
    optim: OptimConfig = field(default_factory=lambda: OptimConfig(lr=1e-4, eps=1e-8, clip=1000.0))  # optim


class WorldModelOutput(NamedTuple):
    """What one world-model loss evaluation gives the learners that follow."""

    loss: torch.Tensor  # scalar to minimise
    post: LatentState  # [B, T] posterior states (with gradient; detach for imagination starts)
    prior: LatentState  # [B, T] prior states
    kl: torch.Tensor  # [B, T] KL(post || prior) per step, detached (Mind Dreamer's epistemic signal)
    metrics: dict[str, torch.Tensor]  # 0-dim detached tensors


class WorldModel(nn.Module):
    """The V3 world model for one observation (image [H, W, C] uint8 or vector [D]) and one action space."""

    def __init__(self, cfg: WorldModelConfig, obs_shape: tuple[int, ...], action_dim: int, discrete: bool):
        super().__init__()
        self.cfg = cfg
        self.obs_shape = tuple(obs_shape)
        self.is_image = len(self.obs_shape) == 3
        if not self.is_image and len(self.obs_shape) != 1:
            raise ValueError(f"observations must be images [H, W, C] or vectors [D], not {self.obs_shape}")
        self.action_dim, self.discrete = action_dim, discrete
        if self.is_image:
            self.encoder: nn.Module = CNNEncoder(self.obs_shape, cfg.encoder)
        else:
            self.encoder = MLPEncoder(self.obs_shape[0], cfg.encoder)
        self.rssm = RSSM(cfg.rssm, action_dim, self.encoder.out_dim)
        feat_dim = self.rssm.feat_dim
        if self.is_image:
            self.decoder: nn.Module = CNNDecoder(feat_dim, self.obs_shape, cfg.decoder)
        else:
            self.decoder = MLPDecoder(feat_dim, self.obs_shape[0], cfg.decoder)
        self.reward = Head(feat_dim, cfg.reward)
        self.cont = Head(feat_dim, cfg.cont) if cfg.use_cont else None
        self.feat_dim = feat_dim
        self.rec_key = "image" if self.is_image else "vector"

    # --- data in ----------------------------------------------------------------------------------------

    def preprocess(self, obs: torch.Tensor) -> torch.Tensor:
        """Observation as the networks see it: images x / 255 - 0.5 (from uint8), vectors as float."""
        if not self.is_image:
            return obs.float()
        x = obs.to(torch.float32, copy=True)  # one new tensor, scaled in place (same values as x / 255 - 0.5)
        return x.div_(255.0).sub_(0.5)

    def action_input(self, action: torch.Tensor) -> torch.Tensor:
        """Env-format actions (int64 indices or floats) as RSSM inputs [..., A] (one-hot for discrete)."""
        if self.discrete:
            return F.one_hot(action.long(), self.action_dim).float()
        return action.float()

    def encode(self, obs: torch.Tensor) -> torch.Tensor:
        """Embeddings [..., E] of raw observations [..., *obs_shape]."""
        return self.encoder(self.preprocess(obs))

    def observe(self, batch: dict[str, torch.Tensor],
                inputs: torch.Tensor | None = None) -> tuple[LatentState, LatentState, torch.Tensor]:
        """(posterior, prior, embed) over a replay batch [B, T]; ``inputs``: its obs already preprocessed."""
        embed = self.encode(batch["obs"]) if inputs is None else self.encoder(inputs)
        action = self.action_input(batch["action"])
        prev_action = torch.cat([torch.zeros_like(action[:, :1]), action[:, :-1]], 1)
        post, prior = self.rssm.observe(embed, prev_action, batch["is_first"])
        return post, prior, embed

    # --- predictions ------------------------------------------------------------------------------------

    def decode(self, state: LatentState) -> Distribution:
        """Distribution over the preprocessed observation (``pred()``: images in [-0.5, 0.5])."""
        return self._decode_feat(state.feat())

    def _decode_feat(self, feat: torch.Tensor) -> Distribution:
        mean = self.decoder(feat)
        ndims = len(self.obs_shape)
        kind = self.cfg.decoder.image_dist if self.is_image else self.cfg.decoder.vector_dist
        if kind == "mse":
            return MSE(mean, ndims)
        if kind == "symlog_mse":
            return SymlogMSE(mean, ndims)
        if kind == "gaussian":
            return Gaussian(mean, 1.0, ndims)
        raise ValueError(f"unknown decoder dist {kind!r}; allowed: mse, symlog_mse, gaussian")

    def continuation(self, feat: torch.Tensor, mode: bool = True) -> torch.Tensor:
        """Predicted continue flag per state: the head's mode (V3-23) or its probability; 1 without a head."""
        if self.cont is None:
            return torch.ones(feat.shape[:-1], device=feat.device)
        dist = self.cont(feat)
        return dist.mode if mode else dist.mean

    def imagine(self, start: LatentState, policy: Policy, horizon: int) -> tuple[LatentState, torch.Tensor]:
        """States [H + 1, N] and actions [H + 1, N, A] from ``start`` [N]; see :meth:`RSSM.imagine`."""
        return self.rssm.imagine(start, policy, horizon)

    # --- learning ---------------------------------------------------------------------------------------

    def loss(self, batch: dict[str, torch.Tensor]) -> WorldModelOutput:
        """V3 Eq. 5 on a replay batch: reconstruction + reward + continue + 0.5 dyn + 0.1 rep, free bits 1."""
        obs = batch["obs"]
        assert obs.shape[2:] == self.obs_shape, f"obs {tuple(obs.shape)} vs space {self.obs_shape}"
        target = self.preprocess(obs)  # the encoder's input and the reconstruction target: made once
        post, prior, _ = self.observe(batch, target)
        feat = to_compute_dtype(post.feat())
        rec = self._decode_feat(feat).loss(target)
        rew = self.reward(feat).loss(batch["reward"])
        dyn, rep = self.rssm.kl(post, prior)
        kl_total, dyn_loss, rep_loss = kl_loss(dyn, rep, self.cfg.kl)
        loss = self.cfg.rec_scale * rec.mean() + self.cfg.reward_scale * rew.mean() + kl_total
        metrics = {f"loss/{self.rec_key}": rec.mean(), "loss/reward": rew.mean(), "kl/dyn": dyn_loss,
                   "kl/rep": rep_loss, "kl/value": dyn.mean()}
        if self.cont is not None:
            cont = self.cont(feat).loss(1.0 - batch["is_terminal"].float())
            loss = loss + self.cfg.cont_scale * cont.mean()
            metrics["loss/cont"] = cont.mean()
        metrics["loss/world_model"] = loss
        with torch.no_grad():
            metrics["world_model/post_entropy"] = post.dist().entropy().mean()
            metrics["world_model/prior_entropy"] = prior.dist().entropy().mean()
        metrics = {k: v.detach() for k, v in metrics.items()}
        return WorldModelOutput(loss, post, prior, dyn.detach(), metrics)
