"""Contrastive surrogates for Mind Dreamer's generator objective (paper Sec. 3.5 and Algorithm 1)."""

from __future__ import annotations

import torch

__all__ = ["hinge", "weighted_info_nce"]


def weighted_info_nce(pos: torch.Tensor, neg: torch.Tensor, weight: torch.Tensor,
                      temperature: float) -> torch.Tensor:
    """-log(e^{p/T} / (e^{p/T} + sum_m w_m e^{n_m/T})) per anchor: scores as energies, weighted negatives.

    ``pos`` [N] is the score of each anchor's own generated state, ``neg`` [N, M] the scores of its negatives
    and ``weight`` [M] (or [N, M]) how much each negative counts (its pool's weight). Returns [N].
    """
    logits = torch.cat([pos[:, None], neg + temperature * torch.log(weight).expand_as(neg)], 1) / temperature
    return torch.logsumexp(logits, 1) - pos / temperature


def hinge(pos: torch.Tensor, neg: torch.Tensor, margin: float) -> torch.Tensor:
    """max(0, m - (p - max_m n_m)) per anchor: Algorithm 1's margin against the best negative. Returns [N]."""
    return torch.relu(margin - (pos - neg.max(1).values))
