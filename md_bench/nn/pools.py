"""Negative pools of Mind Dreamer's contrastive objective: generated states kept across batches.

Both pools keep features [size, F] in buffers, so they travel inside the agent's ``state_dict`` and a
resumed run continues with the same negatives. Sampling uses the global torch RNG (checkpointed by the loop).
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn

__all__ = ["ElitePool", "FifoPool"]


class FifoPool(nn.Module):
    """The last ``size`` generated states (cross-batch negatives); the oldest are overwritten first."""

    def __init__(self, size: int, dim: int):
        super().__init__()
        self.size = size
        self.register_buffer("feats", torch.zeros(size, dim))
        self.register_buffer("count", torch.zeros((), dtype=torch.long))  # states ever added

    def __len__(self) -> int:
        """Number of states held (at most ``size``)."""
        return int(min(int(self.count), self.size))

    @torch.no_grad()
    def add(self, feats: torch.Tensor) -> None:
        """Append states [N, F], overwriting the oldest once full (only the last ``size`` of a big N)."""
        feats = feats.detach().float()[-self.size:]
        index = (int(self.count) + torch.arange(feats.shape[0], device=feats.device)) % self.size
        self.feats[index] = feats
        self.count += feats.shape[0]

    def sample(self, n: int) -> torch.Tensor:
        """``n`` states drawn uniformly with replacement [n, F]; empty [0, F] when the pool is empty."""
        held = len(self)
        if held == 0 or n == 0:
            return self.feats[:0]
        return self.feats[torch.randint(0, held, (n,), device=self.feats.device)]


class ElitePool(nn.Module):
    """The ``size`` best-scoring generated states so far; a newcomer replaces the worst if it scores higher.

    By default scores are kept as they were when a state entered (they are not re-evaluated as the relay
    functions move; the pool is a slowly refreshed set of hard negatives, not a ranking of the present).
    With ``keep_anchors`` the pool also keeps each state's anchor, so :meth:`rescore` can re-evaluate
    Psi(anchor, state) under the present relay functions (Mind Dreamer's ``md.elite_rescore``).
    """

    def __init__(self, size: int, dim: int, keep_anchors: bool = False):
        super().__init__()
        self.size = size
        self.register_buffer("feats", torch.zeros(size, dim))
        self.register_buffer("scores", torch.full((size,), -float("inf")))
        if keep_anchors:  # only then: the default pool's state_dict keeps its old keys
            self.register_buffer("anchors", torch.zeros(size, dim))
        else:
            self.anchors = None

    def __len__(self) -> int:
        """Number of states held."""
        return int(torch.isfinite(self.scores).sum())

    @torch.no_grad()
    def add(self, feats: torch.Tensor, scores: torch.Tensor, anchors: torch.Tensor | None = None) -> None:
        """Offer states [N, F] with scores [N] (and their anchors [N, F]); keep the ``size`` best of both."""
        all_feats = torch.cat([self.feats, feats.detach().float()])
        all_scores = torch.cat([self.scores, scores.detach().float()])
        best = torch.topk(all_scores, self.size).indices
        self.feats.copy_(all_feats[best])
        self.scores.copy_(all_scores[best])
        if self.anchors is not None:
            if anchors is None:
                raise ValueError("this elite pool keeps anchors: add(feats, scores, anchors)")
            self.anchors.copy_(torch.cat([self.anchors, anchors.detach().float()])[best])

    @torch.no_grad()
    def rescore(self, score: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]) -> None:
        """Replace the held states' scores by ``score(anchors [H, F], states [H, F]) -> [H]`` of today."""
        if self.anchors is None:
            raise ValueError("rescore needs an elite pool built with keep_anchors=True")
        held = torch.isfinite(self.scores)
        if held.any():
            self.scores[held] = score(self.anchors[held], self.feats[held]).float()

    def sample(self, n: int) -> torch.Tensor:
        """``n`` held states drawn uniformly with replacement [n, F]; [0, F] when empty."""
        held = torch.nonzero(torch.isfinite(self.scores)).squeeze(1)
        if held.numel() == 0 or n == 0:
            return self.feats[:0]
        return self.feats[held[torch.randint(0, held.numel(), (n,), device=held.device)]]
