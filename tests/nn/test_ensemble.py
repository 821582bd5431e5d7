"""The one-step ensemble: disagreement against hand-computed variances, its loss, its gradients."""

import math

import pytest
import torch

from md_bench.nn.ensemble import Ensemble, EnsembleConfig, disagreement, member_heads
from md_bench.nn.optim import Optimizer

# K = 3 members, 2 inputs, D = 2 dims: dim 0 means 1, 2, 3 (variance 2/3), dim 1 means 0, 0, 3 (variance 2).
MEANS = torch.tensor([[[1.0, 0.0], [5.0, 5.0]],
                      [[2.0, 0.0], [5.0, 5.0]],
                      [[3.0, 3.0], [5.0, 5.0]]])  # [K, N, D]


def test_disagreement_is_the_population_variance_of_the_member_means():
    var0 = ((1 - 2) ** 2 + 0 + (3 - 2) ** 2) / 3  # 2/3
    var1 = ((0 - 1) ** 2 + (0 - 1) ** 2 + (3 - 1) ** 2) / 3  # 2
    torch.testing.assert_close(disagreement(MEANS, "var"), torch.tensor([(var0 + var1) / 2, 0.0]))
    torch.testing.assert_close(disagreement(MEANS, "std"),
                               torch.tensor([(math.sqrt(var0) + math.sqrt(var1)) / 2, 0.0]))
    with pytest.raises(ValueError, match="allowed: std, var"):
        disagreement(MEANS, "range")


def _ensemble(**kw):
    torch.manual_seed(0)
    return Ensemble(5, 3, EnsembleConfig(members=4, units=8, layers=1, **kw))


def test_reward_is_the_disagreement_of_the_members_and_its_log():
    inputs = torch.randn(6, 5)
    ens = _ensemble(disagreement="var")
    torch.manual_seed(0)
    heads = member_heads(5, 3, EnsembleConfig(members=4, units=8, layers=1))
    means = torch.stack([m.raw(inputs) for m in heads])
    assert ens(inputs).shape == (4, 6, 3)
    torch.testing.assert_close(ens.reward(inputs), means.var(0, correction=0).mean(-1))
    logged = _ensemble(disagreement="var", log=True)
    torch.testing.assert_close(logged.reward(inputs), torch.log(ens.reward(inputs)))


def test_loss_sums_members_of_masked_mean_squared_errors():
    ens = _ensemble()
    inputs, target = torch.randn(2, 3, 5), torch.randn(2, 3, 3)
    mask = torch.tensor([[True, True, False], [True, False, True]])
    errors = ((ens(inputs) - target) ** 2).sum(-1).detach()  # [K, 2, 3]
    expected = sum(float(errors[k][mask].mean()) for k in range(4))
    assert math.isclose(float(ens.loss(inputs, target, mask).detach()), expected, rel_tol=1e-6)
    moved = target.clone()
    moved[~mask] += 100.0  # a pair across an episode reset must not matter
    assert math.isclose(float(ens.loss(inputs, moved, mask).detach()), expected, rel_tol=1e-6)
    unmasked = sum(float(errors[k].mean()) for k in range(4))
    assert math.isclose(float(ens.loss(inputs, target).detach()), unmasked, rel_tol=1e-6)


def test_loss_trains_only_the_members_and_reward_passes_gradient_to_inputs():
    ens = _ensemble()
    inputs = torch.randn(7, 5, requires_grad=True)
    ens.loss(inputs, torch.randn(7, 3)).backward()
    assert inputs.grad is None  # inputs and targets are constants of the ensemble loss
    assert all(p.grad is not None for p in ens.parameters())
    ens.zero_grad()
    (grad,) = torch.autograd.grad(ens.reward(inputs).sum(), [inputs])
    assert float(grad.abs().sum()) > 0  # the exploration actor's dynamics gradient goes through the reward
    opt = Optimizer(ens.parameters(), EnsembleConfig().optim)
    before = [p.clone() for p in ens.parameters()]
    data, target = torch.randn(64, 5), torch.randn(64, 3)
    first = float(ens.loss(data, target).detach())
    for _ in range(20):
        opt.step(ens.loss(data, target))
    assert float(ens.loss(data, target).detach()) < first
    assert any(not torch.equal(p, q) for p, q in zip(ens.parameters(), before, strict=True))


def test_members_start_different_and_need_two():
    ens = _ensemble()
    out = ens.net.weights[-1]  # [K, units, out_dim]
    assert not torch.equal(out[0], out[1])  # otherwise the disagreement would start at zero
    with pytest.raises(ValueError, match="at least 2 members"):
        Ensemble(5, 3, EnsembleConfig(members=1))


@pytest.mark.parametrize("norm, act, layers", [("none", "elu", 4), ("layer", "silu", 2), ("none", "elu", 0)])
def test_stacked_members_compute_what_separate_heads_compute(norm, act, layers):
    cfg = EnsembleConfig(members=3, units=16, layers=layers, norm=norm, act=act)
    torch.manual_seed(1)
    heads = member_heads(6, 4, cfg)
    torch.manual_seed(1)
    ens = Ensemble(6, 4, cfg)
    with torch.no_grad():  # give the layer norms non-trivial affine parameters
        for p in ens.net.norm_weights:
            p.add_(torch.randn_like(p) * 0.1)
        for p in ens.net.norm_biases:
            p.add_(torch.randn_like(p) * 0.1)
        for k, head in enumerate(heads):
            for i in range(layers if norm == "layer" else 0):
                head.net[i][1].weight.copy_(ens.net.norm_weights[i][k])
                head.net[i][1].bias.copy_(ens.net.norm_biases[i][k])
    inputs = torch.randn(2, 5, 6)
    separate = torch.stack([h.raw(inputs) for h in heads])  # [K, 2, 5, 4]
    torch.testing.assert_close(ens(inputs), separate, rtol=1e-5, atol=1e-6)
    # the same gradients: the stacked weight of member k gets what head k's weight gets
    target = torch.randn(2, 5, 4)
    ens.loss(inputs, target).backward()
    sum(((h.raw(inputs) - target) ** 2).sum(-1).mean() for h in heads).backward()
    for k, head in enumerate(heads):
        torch.testing.assert_close(ens.net.weights[-1].grad[k], head.out.weight.grad.t(),
                                   rtol=1e-4, atol=1e-6)
        if layers:
            torch.testing.assert_close(ens.net.weights[0].grad[k], head.net[0][0].weight.grad.t(),
                                       rtol=1e-4, atol=1e-6)


def test_stacked_members_under_bf16_autocast_stay_close_to_fp32():
    ens = _ensemble(norm="layer", act="silu")
    inputs = torch.randn(32, 5)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        low = ens(inputs)
    assert low.dtype == torch.float32  # the ensemble hands out fp32 means
    torch.testing.assert_close(low, ens(inputs), rtol=0.05, atol=0.05)
