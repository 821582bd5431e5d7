"""One optimiser per module with global-norm clipping (V3-23), or LaProp with adaptive clipping (V3-24).

:class:`Optimizer` owns a parameter list: ``step(loss)`` back-propagates into those parameters only
(``backward(inputs=...)``), so a loss that flows through other modules (the actor's loss through the world
model and the critic) never leaves gradients on them.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

__all__ = ["LaProp", "OptimConfig", "Optimizer", "adaptive_clip"]


@dataclass
class OptimConfig:
    """One module's optimiser."""

    kind: str = "adam"  # "adam" (V3-23) or "laprop" (V3-24: LaProp with adaptive gradient clipping)
    lr: float = 1e-4  # learning rate
    eps: float = 1e-8  # epsilon of the second-moment normalisation
    clip: float = 1000.0  # global-norm gradient clip (adam); 0 disables
    agc: float = 0.3  # adaptive clipping ratio |g| / max(|w|, 1e-3) per tensor (laprop only)
    weight_decay: float = 0.0  # decoupled weight decay (V2 uses 1e-6)
    beta1: float = 0.9  # first-moment decay
    beta2: float = 0.999  # second-moment decay


def adaptive_clip(grad: torch.Tensor, param: torch.Tensor, ratio: float, pmin: float = 1e-3) -> torch.Tensor:
    """Scale ``grad`` so that |grad| <= ratio * max(|param|, pmin) (norms over the whole tensor)."""
    limit = ratio * torch.clamp(torch.linalg.vector_norm(param), min=pmin)
    norm = torch.clamp(torch.linalg.vector_norm(grad), min=1e-12)
    return grad * torch.clamp(limit / norm, max=1.0)


class LaProp(torch.optim.Optimizer):
    """LaProp (Ziyin et al. 2020): normalise the gradient by its RMS first, then apply momentum.

    With ``agc`` > 0 each tensor's gradient is first scaled so |g| <= agc * max(|w|, 1e-3) (Brock et al.
    2021), as in the V3-24 optimiser chain (agc -> rms scaling -> momentum). ``foreach`` (default) updates
    every tensor of a group with one multi-tensor op per line of the rule; ``foreach=False`` is the plain
    per-tensor loop, kept as the reference the fast path is tested against.
    """

    def __init__(self, params: Iterable[nn.Parameter], lr: float = 4e-5,
                 betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-20, agc: float = 0.3,
                 weight_decay: float = 0.0, foreach: bool = True):
        super().__init__(params, dict(lr=lr, betas=betas, eps=eps, agc=agc, weight_decay=weight_decay))
        self.foreach = foreach

    def _state(self, p: torch.Tensor) -> dict[str, torch.Tensor]:
        state = self.state[p]
        if not state:
            state["step"] = torch.zeros((), device=p.device)
            state["nu"] = torch.zeros_like(p)
            state["mu"] = torch.zeros_like(p)
        return state

    @torch.no_grad()
    def step(self, closure: Any = None) -> None:  # noqa: D102
        for group in self.param_groups:
            params = [p for p in group["params"] if p.grad is not None]
            if params:
                (self._group_foreach if self.foreach else self._group_loop)(group, params)

    def _group_loop(self, group: dict[str, Any], params: list[torch.Tensor]) -> None:
        beta1, beta2 = group["betas"]
        for p in params:
            grad = p.grad
            if group["agc"] > 0:
                grad = adaptive_clip(grad, p, group["agc"])
            state = self._state(p)
            state["step"] += 1
            nu, mu, step = state["nu"], state["mu"], state["step"]
            nu.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
            normed = grad / (torch.sqrt(nu / (1 - beta2**step)) + group["eps"])
            mu.mul_(beta1).add_(normed, alpha=1 - beta1)
            if group["weight_decay"]:
                p.mul_(1 - group["lr"] * group["weight_decay"])
            p.add_(mu / (1 - beta1**step), alpha=-group["lr"])

    def _group_foreach(self, group: dict[str, Any], params: list[torch.Tensor]) -> None:
        beta1, beta2 = group["betas"]
        grads = [p.grad for p in params]
        if group["agc"] > 0:
            grads = _foreach_adaptive_clip(grads, params, group["agc"])
        states = [self._state(p) for p in params]
        steps, nus, mus = ([s[k] for s in states] for k in ("step", "nu", "mu"))
        torch._foreach_add_(steps, 1)
        torch._foreach_mul_(nus, beta2)
        torch._foreach_addcmul_(nus, grads, grads, value=1 - beta2)
        denom = torch._foreach_div(nus, [1 - beta2**s for s in steps])
        torch._foreach_sqrt_(denom)
        torch._foreach_add_(denom, group["eps"])
        torch._foreach_mul_(mus, beta1)
        torch._foreach_add_(mus, torch._foreach_div(grads, denom), alpha=1 - beta1)
        if group["weight_decay"]:
            torch._foreach_mul_(params, 1 - group["lr"] * group["weight_decay"])
        unbiased = torch._foreach_div(mus, [1 - beta1**s for s in steps])
        torch._foreach_add_(params, unbiased, alpha=-group["lr"])


def _foreach_adaptive_clip(grads: list[torch.Tensor], params: list[torch.Tensor], ratio: float,
                           pmin: float = 1e-3) -> list[torch.Tensor]:
    """:func:`adaptive_clip` of every (grad, param) pair, with one norm op per list."""
    limit = ratio * torch.stack(torch._foreach_norm(params)).clamp(min=pmin)
    norm = torch.stack(torch._foreach_norm(grads)).clamp(min=1e-12)
    return torch._foreach_mul(grads, list(torch.clamp(limit / norm, max=1.0).unbind()))


def _fast_kernel(params: list[nn.Parameter]) -> dict[str, bool | None]:
    """``fused=True`` where torch has a fused AdamW for every parameter (CPU, CUDA), else ``foreach=True``.

    One kernel per parameter group instead of torch's CPU default, a Python loop of small ops per tensor:
    the same update within float rounding (tests/nn/test_optim.py).
    """
    floats = all(p.dtype in (torch.float32, torch.float64, torch.float16, torch.bfloat16) for p in params)
    devices = {p.device.type for p in params}
    if floats and devices and devices <= {"cpu", "cuda"}:
        return {"fused": True, "foreach": None}
    return {"fused": None, "foreach": True}


class Optimizer:
    """The optimiser of one parameter set: backward into it, clip, step; returns the pre-clip grad norm."""

    def __init__(self, params: Iterable[nn.Parameter], cfg: OptimConfig):
        self.params = [p for p in params if p.requires_grad]
        self.cfg = cfg
        self.kernel = _fast_kernel(self.params)  # AdamW's fused/foreach choice, kept across loads
        if cfg.kind == "adam":
            self.opt: torch.optim.Optimizer = torch.optim.AdamW(self.params, lr=cfg.lr, eps=cfg.eps,
                                                                betas=(cfg.beta1, cfg.beta2),
                                                                weight_decay=cfg.weight_decay, **self.kernel)
        elif cfg.kind == "laprop":
            self.opt = LaProp(self.params, lr=cfg.lr, betas=(cfg.beta1, cfg.beta2), eps=cfg.eps, agc=cfg.agc,
                              weight_decay=cfg.weight_decay)
        else:
            raise ValueError(f"unknown optimiser {cfg.kind!r}; allowed: adam, laprop")

    def step(self, loss: torch.Tensor, retain_graph: bool = False) -> torch.Tensor:
        """Minimise ``loss`` w.r.t. these parameters only; returns the global grad norm before clipping."""
        self.opt.zero_grad(set_to_none=True)
        loss.backward(inputs=self.params, retain_graph=retain_graph)
        clip = self.cfg.clip if self.cfg.kind == "adam" and self.cfg.clip > 0 else float("inf")
        norm = nn.utils.clip_grad_norm_(self.params, clip)
        self.opt.step()
        return norm.detach()

    def state_dict(self) -> dict[str, Any]:
        """The wrapped torch optimiser's state."""
        return self.opt.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`; the kernel stays this process's choice, not the saved one's.

        (torch restores ``fused``/``foreach`` from the saved groups: a resumed run would otherwise take
        another kernel than the run that wrote the checkpoint, or than a fresh one.)
        """
        self.opt.load_state_dict(state)
        if isinstance(self.opt, torch.optim.AdamW):
            for group in self.opt.param_groups:
                group.update(self.kernel)
