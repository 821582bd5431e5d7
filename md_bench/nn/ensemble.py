"""Plan2Explore's one-step predictor ensemble and its disagreement (Sekar et al. 2020, Sec. 3).

K members, each a :class:`~md_bench.nn.heads.Head` with an MSE output, learn to predict a target of the
next latent state (by default the posterior's stochastic sample z_{t+1}, as in danijar/dreamerv2's
``expl.py``) from the current feature and the action taken there, [h_t, z_t, a_t]. Where the members
disagree the model has not seen such transitions: the spread of their means is the intrinsic reward.
Index convention: the disagreement at (s_t, a_t) measures the novelty of s_{t+1}, i.e. it is the reward of
the transition t -> t + 1, as every reward stream of :class:`~md_bench.nn.actor_critic.ActorCritic`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

from md_bench.nn.heads import Head, HeadConfig
from md_bench.nn.layers import activation
from md_bench.nn.optim import OptimConfig

__all__ = ["DISAGREEMENTS", "ENSEMBLE_TARGETS", "Ensemble", "EnsembleConfig", "disagreement", "member_heads"]

DISAGREEMENTS = ("std", "var")
ENSEMBLE_TARGETS = ("stoch", "deter", "feat", "embed")

_V2_LR = 3e-4


@dataclass
class EnsembleConfig:
    """The ensemble of one-step models (danijar/dreamerv2 Plan2Explore defaults)."""

    members: int = 10  # K (V2: 10; V3-23: 8; the original TF1 code: 5)
    units: int = 400  # width of each member's hidden layers (V2 ``expl_head``)
    layers: int = 4  # hidden layers per member
    norm: str = "none"  # "none" (V2) or "layer"
    act: str = "elu"  # "elu" (V2) or "silu"
    target: str = "stoch"  # what s_{t+1} is predicted as: "stoch" one-hot z (V2), "deter", "feat", "embed"
    action_cond: bool = True  # members see the action a_t (V2 ``disag_action_cond``)
    disagreement: str = "std"  # spread of the member means over K: "std" (V2 code) or "var" (P2E paper)
    log: bool = False  # take the log of the disagreement (V2 ``disag_log``)
    # V2's optimiser: Adam lr 3e-4, eps 1e-5, clip 100, weight decay 1e-6 per step (torch's AdamW multiplies
    # its decay by lr, so 1e-6 / lr gives V2's (1 - 1e-6) factor per step).
    optim: OptimConfig = field(default_factory=lambda: OptimConfig(lr=_V2_LR, eps=1e-5, clip=100.0,
                                                                   weight_decay=1e-6 / _V2_LR))


def disagreement(means: torch.Tensor, stat: str = "std") -> torch.Tensor:
    """Spread of the member means [K, ..., D] over K, averaged over D: [...].

    ``var`` is the population variance (1 / K), ``std`` its square root (V2's ``preds.std(0).mean(-1)``).
    """
    var = means.float().var(0, correction=0)
    if stat == "var":
        return var.mean(-1)
    if stat == "std":
        return var.sqrt().mean(-1)
    raise ValueError(f"unknown disagreement {stat!r}; allowed: {', '.join(DISAGREEMENTS)}")


def member_heads(in_dim: int, out_dim: int, cfg: EnsembleConfig) -> list[Head]:
    """The K separate MSE heads an ensemble stacks (drawn in order from the global RNG)."""
    head = HeadConfig(units=cfg.units, layers=cfg.layers, dist="mse", outscale=1.0, norm=cfg.norm,
                      act=cfg.act)
    return [Head(in_dim, head, out_dim) for _ in range(cfg.members)]


class _StackedMLP(nn.Module):
    """K copies of an MLP head run as one batched matmul per layer: weights [K, in, out].

    Built from K :class:`~md_bench.nn.heads.Head` s so each member starts with exactly the weights a
    separate head would get (same init, same RNG draws); the forward then computes what K separate heads
    compute, in one ``baddbmm`` per layer instead of K small matmuls (Plan2Explore's update was spending
    half its time in ten sequential MLPs).
    """

    def __init__(self, heads: list[Head]):
        super().__init__()
        first = heads[0]
        self.norm, self.act = first.cfg.norm, activation(first.cfg.act)
        self.eps = float(getattr(first.net[0][1], "eps", 1e-3)) if len(first.net) else 1e-3
        linears = [[m.net[i][0] for m in heads] for i in range(len(first.net))] + [[m.out for m in heads]]
        self.weights = nn.ParameterList(_stack([lin.weight.t() for lin in layer]) for layer in linears)
        self.biases = nn.ParameterList(
            _stack([lin.bias for lin in layer]) for layer in linears if layer[0].bias is not None)
        self.has_bias = [layer[0].bias is not None for layer in linears]
        layer_norm = self.norm == "layer"
        hidden_norms = [[m.net[i][1] for m in heads] for i in range(len(first.net))] if layer_norm else []
        self.norm_weights = nn.ParameterList(_stack([n.weight for n in layer]) for layer in hidden_norms)
        self.norm_biases = nn.ParameterList(_stack([n.bias for n in layer]) for layer in hidden_norms)

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        """Inputs [..., in] (shared by all members) -> member outputs [K, ..., out]."""
        lead = inputs.shape[:-1]
        k = self.weights[0].shape[0]
        x = inputs.reshape(1, -1, inputs.shape[-1]).expand(k, -1, -1)  # [K, N, in]
        biases = iter(self.biases)
        last = len(self.weights) - 1
        for i, weight in enumerate(self.weights):
            x = torch.baddbmm(next(biases).unsqueeze(1), x, weight) if self.has_bias[i] else x @ weight
            if i < last:
                if self.norm == "layer":
                    x = F.layer_norm(x.float(), x.shape[-1:], eps=self.eps).to(x.dtype)
                    x = x * self.norm_weights[i].unsqueeze(1) + self.norm_biases[i].unsqueeze(1)
                x = self.act(x)
        return x.reshape(k, *lead, x.shape[-1])


def _stack(tensors: list[torch.Tensor]) -> nn.Parameter:
    return nn.Parameter(torch.stack([t.detach() for t in tensors], 0).contiguous())


class Ensemble(nn.Module):
    """K MLP heads [..., in_dim] -> [..., out_dim] trained by MSE; their disagreement as a reward.

    The members are stacked (:class:`_StackedMLP`): the same numbers as K separate heads, one batched
    matmul per layer.
    """

    def __init__(self, in_dim: int, out_dim: int, cfg: EnsembleConfig):
        super().__init__()
        if cfg.members < 2:
            raise ValueError(f"an ensemble needs at least 2 members, got {cfg.members}")
        self.cfg = cfg
        self.net = _StackedMLP(member_heads(in_dim, out_dim, cfg))

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        """Member means [K, ..., out_dim] for inputs [..., in_dim]."""
        return self.net(inputs).float()

    def loss(self, inputs: torch.Tensor, target: torch.Tensor,
             mask: torch.Tensor | None = None) -> torch.Tensor:
        """Sum over members of the mean squared error summed over dims (V2: -sum_k mean log p_k).

        ``mask`` [...] (bool) keeps only the pairs whose target really follows the input (not an episode
        reset); inputs and targets are treated as constants.
        """
        inputs, target = inputs.detach(), target.detach().float()
        errors = ((self(inputs) - target) ** 2).sum(-1)  # [K, ...]
        if mask is None:
            return errors.mean(tuple(range(1, errors.ndim))).sum()
        weight = mask.float()
        return ((errors * weight).sum(tuple(range(1, errors.ndim))) / weight.sum().clamp(min=1.0)).sum()

    def reward(self, inputs: torch.Tensor) -> torch.Tensor:
        """The intrinsic reward [...]: disagreement of the members at ``inputs`` (log of it with ``log``).

        Gradients flow into ``inputs`` (dynamics backpropagation of the exploration actor), never into the
        members unless their own optimiser steps on this value.
        """
        disag = disagreement(self(inputs), self.cfg.disagreement)
        return torch.log(disag) if self.cfg.log else disag
