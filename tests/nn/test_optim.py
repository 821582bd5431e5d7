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
