import torch

from md_bench.nn.normalizers import PercentileNormalizer


def test_percentiles_ema_and_scale_floor():
    x = torch.arange(101.0)  # P5 = 5, P95 = 95 exactly
    norm = PercentileNormalizer(decay=0.99)
    offset, scale = norm(x)
    torch.testing.assert_close(offset, torch.tensor(0.05))  # EMA from zero: 0.01 * 5
    torch.testing.assert_close(norm.high, torch.tensor(0.95))
    torch.testing.assert_close(scale, torch.tensor(1.0))  # S = 0.9 < 1: max(1, S)
    norm(x)
    torch.testing.assert_close(norm.low, torch.tensor(0.99 * 0.05 + 0.01 * 5))
    torch.testing.assert_close(norm.high, torch.tensor(0.99 * 0.95 + 0.01 * 95))


def test_scale_is_the_percentile_range_once_above_one():
    norm = PercentileNormalizer(decay=0.0)
    offset, scale = norm(torch.arange(101.0) * 2)
    torch.testing.assert_close(offset, torch.tensor(10.0))
    torch.testing.assert_close(scale, torch.tensor(180.0))
    _, scale = norm.stats()
    torch.testing.assert_close(scale, torch.tensor(180.0))


def test_interpolates_between_samples_and_lives_in_the_state_dict():
    norm = PercentileNormalizer(decay=0.0)
    norm(torch.tensor([0.0, 10.0]))  # linear interpolation: P5 = 0.5, P95 = 9.5
    torch.testing.assert_close(norm.low, torch.tensor(0.5))
    torch.testing.assert_close(norm.high, torch.tensor(9.5))
    other = PercentileNormalizer()
    other.load_state_dict(norm.state_dict())
    assert float(other.low) == 0.5 and float(other.high) == 9.5
    assert set(norm.state_dict()) == {"low", "high"}
