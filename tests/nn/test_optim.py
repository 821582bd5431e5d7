import copy

import torch
from torch import nn

from md_bench.nn.optim import LaProp, OptimConfig, Optimizer, adaptive_clip


def test_step_clips_the_global_norm_and_returns_it_unclipped():
    w = nn.Parameter(torch.zeros(3))
    opt = Optimizer([w], OptimConfig(lr=0.1, clip=1.0))
    norm = opt.step((w * torch.tensor([3.0, 4.0, 0.0])).sum())
    torch.testing.assert_close(norm, torch.tensor(5.0))
    torch.testing.assert_close(w.grad, torch.tensor([0.6, 0.8, 0.0]))
    # Adam's first step moves each coordinate with a gradient by lr.
    torch.testing.assert_close(w.detach(), torch.tensor([-0.1, -0.1, 0.0]), atol=1e-6, rtol=0)


def test_step_only_touches_its_own_parameters():
    mine, other = nn.Parameter(torch.ones(2)), nn.Parameter(torch.ones(2))
    opt = Optimizer([mine], OptimConfig(lr=0.1))
    opt.step((mine * other).sum())
    assert other.grad is None and torch.equal(other.detach(), torch.ones(2))
    assert not torch.equal(mine.detach(), torch.ones(2))


def test_laprop_first_step_moves_by_lr_against_the_gradient_sign():
    p = nn.Parameter(torch.tensor([1.0, -2.0]))
    p.grad = torch.tensor([0.5, -3.0])
    LaProp([p], lr=0.01, agc=0.0).step()
    torch.testing.assert_close(p.detach(), torch.tensor([0.99, -1.99]))


def test_adaptive_clip_limits_the_gradient_relative_to_the_weight():
    p = torch.tensor([3.0, 4.0])  # |p| = 5: |g| may be at most 0.3 * 5 = 1.5
    torch.testing.assert_close(adaptive_clip(torch.tensor([30.0, 40.0]), p, 0.3), torch.tensor([0.9, 1.2]))
    torch.testing.assert_close(adaptive_clip(torch.tensor([0.3, 0.4]), p, 0.3), torch.tensor([0.3, 0.4]))
    tiny = torch.zeros(2)  # |p| floored at 1e-3
    clipped = adaptive_clip(torch.tensor([3.0, 4.0]), tiny, 0.3)
    torch.testing.assert_close(clipped, torch.tensor([1.8e-4, 2.4e-4]))


def _two_tensors(seed: int) -> list[nn.Parameter]:
    g = torch.Generator().manual_seed(seed)
    return [nn.Parameter(torch.randn(5, 3, generator=g)), nn.Parameter(torch.randn(7, generator=g) * 1e-4)]


def _run(opt: torch.optim.Optimizer, params: list[nn.Parameter], steps: int = 5) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(1)
    for _ in range(steps):
        for p in params:
            p.grad = torch.randn(p.shape, generator=g) * 3.0
        opt.step()
    return [p.detach().clone() for p in params]


def test_laprop_foreach_equals_the_per_tensor_loop():
    """The multi-tensor path (agc, weight decay, bias corrections) matches the plain loop over 5 steps."""
    fast, plain = _two_tensors(0), _two_tensors(0)
    kw = dict(lr=0.01, agc=0.3, weight_decay=0.1, eps=1e-8)
    got = _run(LaProp(fast, foreach=True, **kw), fast)
    want = _run(LaProp(plain, foreach=False, **kw), plain)
    assert not torch.equal(got[0], _two_tensors(0)[0].detach())  # it moved
    for a, b in zip(got, want, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-7)


def test_the_optimizer_uses_fused_adamw_on_cpu_and_it_equals_plain_adamw():
    params = _two_tensors(2)
    opt = Optimizer(params, OptimConfig(lr=0.01, weight_decay=0.1, eps=1e-8))
    assert opt.opt.defaults["fused"] is True
    plain = _two_tensors(2)
    got = _run(opt.opt, params)
    want = _run(torch.optim.AdamW(plain, lr=0.01, weight_decay=0.1, eps=1e-8, foreach=False), plain)
    for a, b in zip(got, want, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-7)


def test_a_plain_adamw_state_loads_into_the_fused_one():
    """Checkpoints written before the fused kernel resume into it (same state keys)."""
    plain = _two_tensors(3)
    old = torch.optim.AdamW(plain, lr=0.01, foreach=False)
    _run(old, plain, steps=2)
    params = [nn.Parameter(p.detach().clone()) for p in plain]
    opt = Optimizer(params, OptimConfig(lr=0.01))
    opt.load_state_dict(copy.deepcopy(old.state_dict()))  # torch shares same-device state tensors
    assert opt.opt.param_groups[0]["fused"] is True  # the saved group's fused=None is not restored
    got, want = _run(opt.opt, params, steps=3), _run(old, plain, steps=3)
    for a, b in zip(got, want, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-7)
