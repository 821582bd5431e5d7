import math

import torch

from md_bench.nn.distributions import (
    MSE,
    Bernoulli,
    Gaussian,
    OneHotCategorical,
    SymlogMSE,
    TwoHot,
    symexp_bins,
    symlog_bins,
    twohot_encode,
)
from md_bench.nn.transforms import symexp, symlog


def test_twohot_encode_hand_values():
    bins = torch.tensor([0.0, 1.0, 2.0])
    x = torch.tensor([0.5, 1.0, 1.75, 2.0, -3.0, 9.0])
    expected = torch.tensor([[0.5, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.25, 0.75],
                             [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    torch.testing.assert_close(twohot_encode(x, bins), expected)


def test_twohot_encode_round_trip_on_symlog_bins():
    bins = symlog_bins(255)
    x = torch.empty(2000).uniform_(-20, 20)
    weights = twohot_encode(x, bins)
    torch.testing.assert_close(weights.sum(-1), torch.ones(2000))
    assert int((weights > 0).sum(-1).max()) <= 2
    torch.testing.assert_close(weights @ bins, x, atol=1e-5, rtol=0)


def _logits_of(weights):
    return torch.log(weights)  # zero weights give -inf logits: exactly those probabilities


def test_twohot_pred_is_the_expectation_the_loss_targets():
    # Probabilities equal to the loss's own two-hot target predict the target exactly.
    y = torch.tensor([-1000.0, -3.5, 0.0, 0.7, 250.0])
    v3_23 = TwoHot(_logits_of(twohot_encode(symlog(y), symlog_bins(255))), symlog_bins(255))
    torch.testing.assert_close(v3_23.pred(), y, rtol=1e-4, atol=1e-5)
    v3_24 = TwoHot(_logits_of(twohot_encode(y, symexp_bins(255))), symexp_bins(255),
                   squash=lambda t: t, unsquash=lambda t: t)
    torch.testing.assert_close(v3_24.pred(), y, rtol=1e-4, atol=1e-4)


def test_twohot_loss_and_gradient_hand_values():
    bins = torch.tensor([-1.0, 0.0, 1.0])
    logits = torch.zeros(1, 3, requires_grad=True)
    dist = TwoHot(logits, bins, squash=lambda t: t, unsquash=lambda t: t)
    loss = dist.loss(torch.tensor([0.25]))
    torch.testing.assert_close(loss, torch.tensor([math.log(3)]))  # uniform probs: cross-entropy log K
    loss.sum().backward()
    torch.testing.assert_close(logits.grad, torch.tensor([[1 / 3, 1 / 3 - 0.75, 1 / 3 - 0.25]]))


def test_twohot_gathered_loss_equals_the_dense_cross_entropy_exactly():
    """The loss reads two log-probabilities; value and gradient are those of -(twohot * log_softmax).sum."""
    g = torch.Generator().manual_seed(0)
    bins = symlog_bins(255)
    logits = (torch.randn(64, 255, generator=g) * 3).requires_grad_()
    dense_logits = logits.detach().clone().requires_grad_()
    target = torch.cat([torch.randn(60, generator=g) * 50, symexp(bins[[0, 127, 200]]), torch.tensor([1e12])])
    loss = TwoHot(logits, bins).loss(target)
    dense = -(twohot_encode(symlog(target), bins) * torch.log_softmax(dense_logits, -1)).sum(-1)
    assert torch.equal(loss, dense)
    loss.sum().backward()
    dense.sum().backward()
    assert torch.equal(logits.grad, dense_logits.grad)


def test_twohot_zero_logits_predict_exactly_zero():
    for bins in (symlog_bins(255), symexp_bins(255)):
        assert float(TwoHot(torch.zeros(7, 255), bins).pred().abs().max()) == 0.0


def test_twohot_pred_value_and_gradient_equal_the_sliced_pairwise_sum_exactly():
    """The bin average splits probs * bins once; the result and its gradient are the sliced form's."""
    g = torch.Generator().manual_seed(1)
    bins = symlog_bins(255)
    logits = (torch.randn(3, 40, 255, generator=g) * 2).requires_grad_()
    sliced_logits = logits.detach().clone().requires_grad_()
    pred = TwoHot(logits, bins).pred()
    weighted = torch.softmax(sliced_logits, -1) * bins
    sliced = symexp(weighted[..., 127] + (weighted[..., :127].flip(-1) + weighted[..., 128:]).sum(-1))
    assert torch.equal(pred, sliced)
    upstream = torch.randn(3, 40, generator=g)
    (pred * upstream).sum().backward()
    (sliced * upstream).sum().backward()
    assert torch.equal(logits.grad, sliced_logits.grad)


def test_mse_and_symlog_mse():
    mse = MSE(torch.tensor([[1.0, 2.0]]), event_ndims=1)
    torch.testing.assert_close(mse.loss(torch.zeros(1, 2)), torch.tensor([5.0]))
    sym = SymlogMSE(torch.tensor([0.0, 1.0]))
    torch.testing.assert_close(sym.loss(torch.tensor([math.e - 1, math.e - 1])), torch.tensor([1.0, 0.0]))
    torch.testing.assert_close(sym.pred(), symexp(torch.tensor([0.0, 1.0])))


def test_gaussian_log_prob_entropy_and_reparameterised_sample():
    mean = torch.tensor([0.5, -1.0], requires_grad=True)
    dist = Gaussian(mean, torch.tensor([1.0, 2.0]), event_ndims=1)
    expected = -math.log(2.0) - math.log(2 * math.pi)  # both at their means: sum of -log(std) - log(2 pi)/2
    torch.testing.assert_close(dist.log_prob(mean.detach()), torch.tensor(expected))
    torch.testing.assert_close(dist.entropy(), torch.tensor(1.0 + math.log(2 * math.pi) + math.log(2.0)))
    dist.sample().sum().backward()
    torch.testing.assert_close(mean.grad, torch.ones(2))
    torch.manual_seed(0)
    draws = Gaussian(torch.full((100_000,), 3.0), 0.5).sample()
    assert abs(float(draws.mean()) - 3.0) < 0.01 and abs(float(draws.std()) - 0.5) < 0.01


def test_bernoulli():
    dist = Bernoulli(torch.tensor([0.0, -1.0, 2.0]))
    torch.testing.assert_close(dist.loss(torch.ones(3))[0], torch.tensor(math.log(2)))
    torch.testing.assert_close(dist.pred(), torch.tensor([0.0, 0.0, 1.0]))
    torch.testing.assert_close(dist.entropy()[0], torch.tensor(math.log(2)))


def test_unimix_probabilities():
    dist = OneHotCategorical(torch.tensor([0.0, math.log(3.0)]), unimix=0.1)  # softmax (0.25, 0.75)
    torch.testing.assert_close(dist.probs, torch.tensor([0.9 * 0.25 + 0.05, 0.9 * 0.75 + 0.05]))
    peaked = OneHotCategorical(torch.tensor([100.0, 0.0, 0.0, 0.0]), unimix=0.01)
    torch.testing.assert_close(peaked.probs[1:], torch.full((3,), 0.0025))
    torch.testing.assert_close(peaked.log_probs.exp().sum(), torch.tensor(1.0))


def test_categorical_samples_follow_the_probabilities():
    torch.manual_seed(0)
    dist = OneHotCategorical(torch.log(torch.tensor([0.2, 0.5, 0.3])).expand(20_000, 3))
    freq = dist.sample().mean(0)
    torch.testing.assert_close(freq, torch.tensor([0.2, 0.5, 0.3]), atol=0.015, rtol=0)


def test_straight_through_sample_is_one_hot_with_the_probs_gradient():
    torch.manual_seed(0)
    logits = torch.randn(5, 4, requires_grad=True)
    w = torch.randn(5, 4)
    sample = OneHotCategorical(logits, unimix=0.01).sample()
    assert set(sample.detach().unique().tolist()) == {0.0, 1.0}
    torch.testing.assert_close(sample.detach().sum(-1), torch.ones(5))
    (grad_st,) = torch.autograd.grad((sample * w).sum(), logits)
    (grad_probs,) = torch.autograd.grad((OneHotCategorical(logits, unimix=0.01).probs * w).sum(), logits)
    torch.testing.assert_close(grad_st, grad_probs)


def test_categorical_kl_entropy_and_log_prob_over_latent_groups():
    p = OneHotCategorical(torch.log(torch.tensor([[0.5, 0.5], [0.25, 0.75]])), event_ndims=1)
    q = OneHotCategorical(torch.log(torch.tensor([[0.25, 0.75], [0.25, 0.75]])), event_ndims=1)
    kl = 0.5 * math.log(0.5 / 0.25) + 0.5 * math.log(0.5 / 0.75)  # second group: identical, KL 0
    torch.testing.assert_close(p.kl(q), torch.tensor(kl))
    ent = math.log(2) - (0.25 * math.log(0.25) + 0.75 * math.log(0.75))
    torch.testing.assert_close(p.entropy(), torch.tensor(ent))
    torch.testing.assert_close(q.log_prob(torch.tensor([[0.0, 1.0], [1.0, 0.0]])),
                               torch.tensor(math.log(0.75) + math.log(0.25)))


def test_bins_are_the_v3_grids_and_exactly_symmetric():
    bins = symlog_bins(255)
    torch.testing.assert_close(bins, torch.linspace(-20, 20, 255))
    assert torch.equal(bins, -bins.flip(0))
    torch.testing.assert_close(symexp_bins(255), symexp(torch.linspace(-20, 20, 255)))


def test_categorical_never_samples_a_zero_probability_class():
    torch.manual_seed(0)
    probs = torch.tensor([0.0, 0.5, 0.0, 0.5]).expand(5000, 4)
    counts = OneHotCategorical(torch.log(probs)).sample().sum(0)
    assert counts[0] == 0 and counts[2] == 0 and abs(float(counts[1]) - 2500) < 200
