"""Recurrent state-space model with discrete latents (DreamerV3 Sec. 2 and App. B; DreamerV2 Sec. 2).

The state is h_t (deterministic, a LayerNorm GRU) and z_t (``stoch`` categoricals of ``classes`` classes).
Sequence model h_t = f(h_{t-1}, z_{t-1}, a_{t-1}); prior p(z_t | h_t); posterior q(z_t | h_t, e_t).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import nn

from md_bench.nn.distributions import OneHotCategorical
from md_bench.nn.layers import Dense, LayerNorm, activation, init_, output_linear

__all__ = ["RSSM", "KLConfig", "LatentState", "RSSMConfig", "kl_loss"]


class LatentState(NamedTuple):
    """One RSSM state (any leading shape): h, one-hot z and the log-probabilities z was drawn from."""

    deter: torch.Tensor  # [..., D]
    stoch: torch.Tensor  # [..., S, K] one-hot (straight-through) samples
    logits: torch.Tensor  # [..., S, K] normalised log-probabilities after unimix

    def feat(self) -> torch.Tensor:
        """[h, flatten(z)]: the input of every head, the actor and the critic; [..., D + S*K]."""
        return torch.cat([self.deter, self.stoch.flatten(-2).to(self.deter.dtype)], -1)

    def map(self, fn: Callable[[torch.Tensor], torch.Tensor]) -> LatentState:
        """Apply ``fn`` to every field (indexing, reshaping, detaching, moving)."""
        return LatentState(*(fn(x) for x in self))

    def detach(self) -> LatentState:
        """Stop-gradient copy."""
        return self.map(torch.Tensor.detach)

    @staticmethod
    def stack(states: Sequence[LatentState], dim: int = 0) -> LatentState:
        """Stack states along a new axis ``dim``."""
        return LatentState(*(torch.stack(xs, dim) for xs in zip(*states, strict=True)))

    def dist(self) -> OneHotCategorical:
        """The categorical z was drawn from (events: the S latents)."""
        return OneHotCategorical(self.logits, event_ndims=1)


@dataclass
class RSSMConfig:
    """RSSM sizes and V3-23 choices."""

    deter: int = 512  # size of the GRU state h
    hidden: int = 512  # width of the input, prior and posterior layers
    stoch: int = 32  # number of categorical latents
    classes: int = 32  # classes per latent
    unimix: float = 0.01  # uniform mixture on the latent categoricals (V3: 1%; V2: 0)
    initial: str = "learned"  # "learned": h0 = tanh(parameter), z0 = prior mode (V3); "zeros" (V2)
    action_clip: float = 1.0  # actions scaled by clip / max(clip, |a|) before the RSSM; 0 disables
    gru_update_bias: float = -1.0  # added to the GRU update gate's pre-activation
    norm: str = "layer"  # input/prior/posterior layers: "layer" (V3) or "none" (V2); the GRU keeps its LN
    act: str = "silu"  # activation of those layers ("silu" V3, "elu" V2)


@dataclass
class KLConfig:
    """KL terms of the world-model loss (V3 Eq. 5: dyn 0.5, rep 0.1, free bits 1; V2: 0.8/0.2 on the mean)."""

    dyn_scale: float = 0.5  # weight of KL(sg(post) || prior), trains the prior
    rep_scale: float = 0.1  # weight of KL(post || sg(prior)), trains the posterior
    free: float = 1.0  # free nats: each KL is clipped below at this value
    free_mode: str = "element"  # "element": clip each (b, t), then average (V3); "mean": clip the mean (V2)


def kl_loss(dyn: torch.Tensor, rep: torch.Tensor,
            cfg: KLConfig) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(scaled total, clipped dyn, clipped rep), scalars, from the per-element KLs ``dyn``, ``rep`` [B, T]."""
    if cfg.free_mode == "element":
        dyn_loss = torch.clamp(dyn, min=cfg.free).mean()
        rep_loss = torch.clamp(rep, min=cfg.free).mean()
    elif cfg.free_mode == "mean":
        dyn_loss = torch.clamp(dyn.mean(), min=cfg.free)
        rep_loss = torch.clamp(rep.mean(), min=cfg.free)
    else:
        raise ValueError(f"unknown free_mode {cfg.free_mode!r}; allowed: element, mean")
    return cfg.dyn_scale * dyn_loss + cfg.rep_scale * rep_loss, dyn_loss, rep_loss


Policy = Callable[[LatentState], torch.Tensor]


class RSSM(nn.Module):
    """The V3 RSSM. Actions are floats [..., A] (one-hot for discrete spaces)."""

    def __init__(self, cfg: RSSMConfig, action_dim: int, embed_dim: int):
        super().__init__()
        self.cfg = cfg
        s, k, d, hdim = cfg.stoch, cfg.classes, cfg.deter, cfg.hidden
        self.img_in = Dense(s * k + action_dim, hdim, cfg.norm, cfg.act)
        # GRU: one linear on [h, x] -> 3 * deter, LayerNorm, then reset/candidate/update (V3 App. B).
        self.gru = init_(nn.Linear(d + hdim, 3 * d, bias=False))
        self.gru_norm = LayerNorm(3 * d, fp32_output=True)  # the gates and h stay fp32 under bf16
        self.img_out = Dense(d, hdim, cfg.norm, cfg.act)
        self.img_logits = output_linear(hdim, s * k)
        # Posterior layer: one Linear on [h, embed] (initialised with that fan), stored as two Linears so
        # the embed part runs once per sequence instead of once per step.
        obs_out = init_(nn.Linear(d + embed_dim, hdim, bias=cfg.norm == "none"))
        self.obs_deter = nn.Linear(d, hdim, bias=False)
        self.obs_embed = nn.Linear(embed_dim, hdim, bias=cfg.norm == "none")
        with torch.no_grad():
            self.obs_deter.weight.copy_(obs_out.weight[:, :d])
            self.obs_embed.weight.copy_(obs_out.weight[:, d:])
            if obs_out.bias is not None:
                self.obs_embed.bias.copy_(obs_out.bias)
        self.obs_norm = LayerNorm(hdim) if cfg.norm == "layer" else nn.Identity()
        self.obs_act = activation(cfg.act)
        self.obs_logits = output_linear(hdim, s * k)
        if cfg.initial == "learned":
            self.initial_deter = nn.Parameter(torch.zeros(d))
        elif cfg.initial != "zeros":
            raise ValueError(f"unknown initial {cfg.initial!r}; allowed: learned, zeros")
        self.deter_dim, self.action_dim, self.embed_dim = d, action_dim, embed_dim
        self.feat_dim = d + s * k

    # --- single steps -----------------------------------------------------------------------------------

    def _dist(self, x: torch.Tensor) -> OneHotCategorical:
        logits = x.reshape(*x.shape[:-1], self.cfg.stoch, self.cfg.classes)
        return OneHotCategorical(logits, unimix=self.cfg.unimix, event_ndims=1)

    def initial(self, n: int) -> LatentState:
        """The state before the first observation of an episode, for ``n`` sequences."""
        device = self.img_logits.weight.device
        if self.cfg.initial == "zeros":
            zeros = torch.zeros(n, self.cfg.stoch, self.cfg.classes, device=device)
            return LatentState(torch.zeros(n, self.deter_dim, device=device), zeros, zeros)
        deter = torch.tanh(self.initial_deter).expand(n, self.deter_dim)
        dist = self._dist(self.img_logits(self.img_out(deter)))
        return LatentState(deter, dist.mode, dist.logits)

    def _scale_action(self, action: torch.Tensor) -> torch.Tensor:
        clip = self.cfg.action_clip
        if clip <= 0.0:
            return action
        return action * (clip / torch.clamp(action.abs(), min=clip)).detach()

    def _gru(self, x: torch.Tensor, deter: torch.Tensor) -> torch.Tensor:
        parts = self.gru_norm(self.gru(torch.cat([deter, x], -1)))
        reset, cand, update = parts.chunk(3, -1)
        reset = torch.sigmoid(reset)
        cand = torch.tanh(reset * cand)
        update = torch.sigmoid(update + self.cfg.gru_update_bias)
        return update * cand + (1.0 - update) * deter.float()

    def _deter_step(self, prev: LatentState, action: torch.Tensor) -> torch.Tensor:
        """h_t = GRU(h_{t-1}, [z_{t-1}, a_{t-1}])."""
        x = torch.cat([prev.stoch.flatten(-2), self._scale_action(action).to(prev.stoch.dtype)], -1)
        return self._gru(self.img_in(x), prev.deter)

    def _prior(self, deter: torch.Tensor) -> LatentState:
        """z_t ~ p(z_t | h_t) for h_t of any leading shape."""
        dist = self._dist(self.img_logits(self.img_out(deter)))
        return LatentState(deter, dist.sample(), dist.logits)

    def img_step(self, prev: LatentState, action: torch.Tensor) -> LatentState:
        """Prior step: h_t = GRU(h_{t-1}, [z_{t-1}, a_{t-1}]), z_t ~ p(z_t | h_t)."""
        return self._prior(self._deter_step(prev, action))

    def _reset(self, prev: LatentState, action: torch.Tensor, is_first: torch.Tensor,
               initial: LatentState) -> tuple[LatentState, torch.Tensor]:
        """Where ``is_first``: the initial state and a zero action (V3-23 RSSM.obs_step)."""
        first = is_first.reshape(-1, 1)
        prev = LatentState(torch.where(first, initial.deter, prev.deter),
                           torch.where(first[..., None], initial.stoch, prev.stoch),
                           torch.where(first[..., None], initial.logits, prev.logits))
        return prev, torch.where(first, torch.zeros_like(action), action)

    def _posterior(self, deter: torch.Tensor, embed_proj: torch.Tensor) -> LatentState:
        """z_t ~ q(z_t | h_t, e_t), with the embed half of the layer already applied."""
        x = self.obs_deter(deter) + embed_proj
        dist = self._dist(self.obs_logits(self.obs_act(self.obs_norm(x))))
        return LatentState(deter, dist.sample(), dist.logits)

    def posterior(self, deter: torch.Tensor, embed: torch.Tensor) -> LatentState:
        """q(z | h, e) for a given deterministic state and embedding (e.g. re-encoding a decoded state)."""
        return self._posterior(deter, self.obs_embed(embed))

    def obs_step(self, prev: LatentState, prev_action: torch.Tensor, embed: torch.Tensor,
                 is_first: torch.Tensor) -> tuple[LatentState, LatentState]:
        """(posterior, prior) at one step for a batch [N]; resets to the initial state where ``is_first``."""
        prev, prev_action = self._reset(prev, prev_action, is_first, self.initial(embed.shape[0]))
        deter = self._deter_step(prev, prev_action)
        return self._posterior(deter, self.obs_embed(embed)), self._prior(deter)

    # --- sequences --------------------------------------------------------------------------------------

    def observe(self, embed: torch.Tensor, prev_action: torch.Tensor, is_first: torch.Tensor,
                state: LatentState | None = None) -> tuple[LatentState, LatentState]:
        """Posterior and prior states [B, T] from embeddings [B, T, E] and the previous actions [B, T, A].

        ``prev_action[:, t]`` is a_{t-1} (zeroed where ``is_first``); ``state`` is the state before t = 0
        (ignored where ``is_first[:, 0]``; the initial state when None).
        """
        batch, length = embed.shape[:2]
        initial = self.initial(batch)
        state = initial if state is None else state
        embed_proj = self.obs_embed(embed)
        posts = []
        for t in range(length):
            state, action = self._reset(state, prev_action[:, t], is_first[:, t], initial)
            state = self._posterior(self._deter_step(state, action), embed_proj[:, t])
            posts.append(state)
        post = LatentState.stack(posts, 1)
        # The prior's z_t never feeds the recurrence, so its layers run once over all [B, T] steps.
        return post, self._prior(post.deter)

    def imagine(self, start: LatentState, policy: Policy, horizon: int) -> tuple[LatentState, torch.Tensor]:
        """Roll the prior forward ``horizon`` steps from ``start`` [N] with a_t = policy(s_t).

        Returns states [H + 1, N] (s_0 = start) and actions [H + 1, N, A] (a_H is taken at the last state).
        """
        state, action = start, policy(start)
        states, actions = [state], [action]
        for _ in range(horizon):
            state = self.img_step(state, action)
            action = policy(state)
            states.append(state)
            actions.append(action)
        return LatentState.stack(states, 0), torch.stack(actions, 0)

    def kl(self, post: LatentState, prior: LatentState) -> tuple[torch.Tensor, torch.Tensor]:
        """(dyn, rep) = (KL(sg(post) || prior), KL(post || sg(prior))), each summed over the latents."""
        dyn = post.detach().dist().kl(prior.dist())
        rep = post.dist().kl(prior.detach().dist())
        return dyn, rep
