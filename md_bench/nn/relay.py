"""Relay potentials of Mind Dreamer (paper Sec. 3.4, Eq. 3-4): pair networks and k-horizon hindsight targets.

A relay function scores a jump from an anchor state s to a target state s'. Its network takes [feat(s),
feat(s')]; the first layer is stored as two Linears (one per half) so that N anchors against M targets cost
N + M first-layer products instead of N x M (the rest of the network runs on the N x M sums).
"""

from __future__ import annotations

import dataclasses

import torch
from torch import nn

from md_bench.nn.distributions import Distribution
from md_bench.nn.heads import Head, HeadConfig
from md_bench.nn.layers import _norm, activation, init_

__all__ = ["PairHead", "gap_share", "hindsight_pairs", "relay_targets"]


class PairHead(nn.Module):
    """V(s, s'): a :class:`Head` over [feat(s), feat(s')] whose first layer is split by input half."""

    def __init__(self, feat_dim: int, cfg: HeadConfig):
        super().__init__()
        if cfg.layers < 1:
            raise ValueError("a relay function needs at least one hidden layer")
        self.anchor = init_(nn.Linear(feat_dim, cfg.units, bias=False))
        self.target = init_(nn.Linear(feat_dim, cfg.units, bias=cfg.norm == "none"))
        with torch.no_grad():  # initialise as one Linear of fan-in 2 F, like a Head on the concatenation
            both = init_(nn.Linear(2 * feat_dim, cfg.units, bias=False))
            self.anchor.weight.copy_(both.weight[:, :feat_dim])
            self.target.weight.copy_(both.weight[:, feat_dim:])
        self.first = nn.Sequential(_norm(cfg.norm, cfg.units, 1e-3), activation(cfg.act))
        self.tail = Head(cfg.units, dataclasses.replace(cfg, layers=cfg.layers - 1))

    def raw(self, anchor: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Output values for anchors [..., F] and targets [..., F] (any broadcastable leading shapes)."""
        return self.tail.raw(self.first(self.anchor(anchor) + self.target(target)))

    def forward(self, anchor: torch.Tensor, target: torch.Tensor) -> Distribution:
        """The distribution of V(s, s') for broadcastable anchors and targets."""
        return self.tail.dist(self.raw(anchor, target))


def hindsight_pairs(batch: int, length: int, k: int, n: int,
                    generator: torch.Generator | None = None,
                    device: torch.device | str = "cpu") -> tuple[torch.Tensor, ...]:
    """``n`` random pairs (b, t, j) with 1 <= j <= min(k, length - 1) and t + j < length.

    The pair is s = s_{b,t}, s' = s_{b,t+j}.

    j is uniform over the allowed gaps, then t uniform over the starts that leave room for it.
    """
    kmax = min(k, length - 1)
    if kmax < 1:
        raise ValueError(f"hindsight pairs need batch_length >= 2, got {length}")
    b = torch.randint(0, batch, (n,), generator=generator, device=device)
    j = torch.randint(1, kmax + 1, (n,), generator=generator, device=device)
    u = torch.rand(n, generator=generator, device=device)
    t = torch.minimum((u * (length - j)).long(), length - 1 - j)
    return b, t, j


def relay_targets(signal: torch.Tensor, boot: torch.Tensor, is_first: torch.Tensor, is_terminal: torch.Tensor,
                  b: torch.Tensor, t: torch.Tensor, j: torch.Tensor,
                  discount: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Non-recursive k-step targets and validity of hindsight pairs (paper Eq. 3 and 4).

    For s = s_t and s' = s_{t+j}:
    ``sum_{i<j} discount^i signal[t+i+1] + discount^j (1 - term[t+j]) boot[t+j]``.
    In the replay convention row t+1 carries the reward of the transition t -> t+1 (and the RSSM KL of
    observing o_{t+1}), so ``signal[t+i+1]`` is r_{t+i} of the paper's RVF and I_{t+i+1} of its RUF. Pass
    ``discount`` = gamma for the RVF (signal: rewards, boot: V) and gamma^2 for the RUF (signal: the
    epistemic shock, boot: U). A pair is invalid when an episode starts in rows t+1..t+j.
    All of [B, T]; b, t, j are [P]; returns (target [P], valid [P] bool).
    """
    length = signal.shape[1]
    i = torch.arange(int(j.max()), device=signal.device)  # offsets 0..max(j)-1
    rows = (t[:, None] + 1 + i[None]).clamp(max=length - 1)  # [P, I]
    inside = i[None] < j[:, None]
    powers = discount ** i.to(signal.dtype)
    steps = signal[b[:, None], rows] * powers * inside
    first = is_first[b[:, None], rows] & inside
    end = t + j
    cont = 1.0 - is_terminal[b, end].to(signal.dtype)
    target = steps.sum(1) + discount ** j.to(signal.dtype) * cont * boot[b, end]
    return target, ~first.any(1)


def gap_share(target: torch.Tensor, j: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Share of the targets' variance that the gap j alone explains (correlation ratio eta^2), 0-dim.

    Var_j(E[target | j]) / Var(target) over the valid pairs: 1 when every target is a function of j (a
    relay function regressing "how far" rather than "where to"), 0 when the gap tells nothing. 0 when the
    targets do not vary. A guard of Mind Dreamer's relay step (``guard/ruf_gap_share``).
    """
    y, g = target.detach().float()[valid], j[valid]
    if y.numel() < 2:
        return torch.zeros((), device=target.device)
    size = int(g.max()) + 1
    count = torch.zeros(size, device=y.device).index_add_(0, g, torch.ones_like(y))
    means = torch.zeros(size, device=y.device).index_add_(0, g, y) / count.clamp(min=1)
    total = ((y - y.mean()) ** 2).mean()
    between = (count * (means - y.mean()) ** 2).sum() / y.numel()
    return torch.where(total > 0, between / total.clamp(min=1e-12), torch.zeros_like(total))
