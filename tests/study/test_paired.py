"""Paired seed statistics against hand-computed values: log-ratios, bounds, bootstrap, Wilcoxon, RMST."""

import itertools
import math

import numpy as np
import pytest
from scipy import stats

from md_bench.study.hitting import bootstrap_ci
from md_bench.study.paired import (
    Bounded,
    Estimate,
    Time,
    compare,
    format_estimate,
    format_p,
    format_ratio,
    format_steps,
    holm_adjust,
    kaplan_meier,
    km_median,
    paired_cells,
    rmst,
    wilcoxon_p,
)

H = 15_000  # the horizon (budget) of the hand-made runs


def _arms(ref, arm):
    """Seed -> Time from lists; None is a time censored at H."""
    def times(values):
        return {k: Time(float(H), True) if v is None else Time(float(v)) for k, v in enumerate(values)}
    return times(ref), times(arm)


def test_log_ratios_and_their_median_by_hand():
    ref, arm = _arms([1000, 4000, 3000], [500, 1000, 3000])
    r = compare(ref, arm, horizon=H, n_boot=200)
    assert r.log_ratios == pytest.approx((math.log(2), math.log(4), 0.0))
    assert r.kinds == ("exact", "exact", "exact")
    assert r.median_ratio.value == Bounded(pytest.approx(2.0), "exact")
    assert (r.censored_ref, r.censored_arm, r.censored_both) == (0, 0, 0)
    assert r.seeds == (0, 1, 2) and r.unpaired == ()


def test_seeds_only_one_arm_has_are_left_out_and_named():
    ref = {0: Time(1000.0), 1: Time(2000.0), 7: Time(9000.0)}
    arm = {0: Time(500.0), 1: Time(1000.0), 3: Time(10.0)}
    r = compare(ref, arm, horizon=H, n_boot=100)
    assert r.seeds == (0, 1) and r.unpaired == (3, 7)
    assert r.median_ratio.value.value == pytest.approx(2.0)


def test_the_bootstrap_keeps_pairs_together():
    # every seed's arm is exactly twice as fast, but the seeds differ by 10x each: paired, the ratio is 2
    # in every resample; resampling the arms independently mixes seeds and spreads the interval widely
    ref = np.array([100.0, 1000.0, 10_000.0, 100_000.0, 1_000_000.0])
    arm = ref / 2
    r = compare({k: Time(v) for k, v in enumerate(ref)}, {k: Time(v) for k, v in enumerate(arm)},
                horizon=2e6, n_boot=2000)
    assert (r.median_ratio.low.value, r.median_ratio.high.value) == (pytest.approx(2.0), pytest.approx(2.0))
    independent = bootstrap_ci([ref, arm], lambda a, b: np.median(a, -1) / np.median(b, -1), 2000,
                               np.random.default_rng(0))
    assert independent[0] < 0.5 and independent[1] > 8


def test_the_bootstrap_reproduces_with_its_seed():
    rng = np.random.default_rng(5)
    ref, arm = _arms(rng.integers(1000, 9000, 15).tolist(), rng.integers(1000, 9000, 15).tolist())
    a, b, c = (compare(ref, arm, horizon=H, n_boot=100, seed=s).median_ratio for s in (0, 0, 1))
    assert a == b and a != c
    assert a.low.value <= a.value.value <= a.high.value


def test_a_censored_reference_gives_a_lower_bound_that_marks_the_median_it_decides():
    # log-ratios log(0.5), >= log(3) (reference censored at 15k, arm 5k), log(6): the bound is the median
    ref, arm = _arms([2000, None, 6000], [4000, 5000, 1000])
    r = compare(ref, arm, horizon=H, n_boot=200)
    assert r.kinds == ("exact", "ref_censored", "exact")
    assert r.log_ratios[1] == pytest.approx(math.log(3))
    assert r.median_ratio.value == Bounded(pytest.approx(3.0), "lower")
    assert format_ratio(r.median_ratio.value) == "≥ 3.00x"
    # the same bound as the largest value cannot move the median: exact
    ref, arm = _arms([2000, 2000, None], [4000, 1000, 1000])
    assert compare(ref, arm, horizon=H, n_boot=200).median_ratio.value == Bounded(pytest.approx(2.0))


def test_a_censored_arm_gives_an_upper_bound():
    # log-ratios log(1/4), <= log(6000 / 15000), log(6): the bound is the median
    ref, arm = _arms([1000, 6000, 6000], [4000, None, 1000])
    r = compare(ref, arm, horizon=H, n_boot=200)
    assert r.kinds[1] == "arm_censored" and r.censored_arm == 1
    assert r.median_ratio.value == Bounded(pytest.approx(0.4), "upper")
    assert format_ratio(r.median_ratio.value) == "≤ 0.40x"


def test_bounds_on_both_sides_of_the_middle_leave_the_median_undetermined():
    # log-ratios log(1/4), <= log(1/2), >= log(2), log(8): the median (0) moves either way
    ref = {0: Time(1000.0), 1: Time(1000.0), 2: Time(4000.0, True), 3: Time(8000.0)}
    arm = {0: Time(4000.0), 1: Time(2000.0, True), 2: Time(2000.0), 3: Time(1000.0)}
    r = compare(ref, arm, horizon=H, n_boot=200)
    assert r.median_ratio.value == Bounded(pytest.approx(1.0), "both")
    assert format_ratio(r.median_ratio.value) == "? 1.00x"


def test_a_ci_end_is_marked_when_a_censored_pair_decides_it():
    # four exact log-ratios 0.1..0.4 and one lower bound 0.5 (the largest): the median (0.3) is exact, the
    # lower CI end comes from the small values (exact), and the upper end is the bound itself: in about 6%
    # of resamples the censored pair is drawn 3 or more times of 5, more than the 2.5% above the upper end
    logs = [0.1, 0.2, 0.3, 0.4, 0.5]
    ref = {k: Time(1000.0 * math.exp(v), k == 4) for k, v in enumerate(logs)}
    arm = {k: Time(1000.0) for k in range(5)}
    e = compare(ref, arm, horizon=1e6, n_boot=10_000).median_ratio
    assert e.value == Bounded(pytest.approx(math.exp(0.3)), "exact")
    assert e.low.side == "exact" and e.high == Bounded(pytest.approx(math.exp(0.5)), "lower")
    assert format_estimate(e) == f"{math.exp(0.3):.2f}x [{e.low.value:.2f}x, ≥ {math.exp(0.5):.2f}x]"


def test_both_censored_is_a_tie_at_the_budget():
    ref, arm = _arms([None, 2000, 1000], [None, 1000, 4000])
    r = compare(ref, arm, horizon=H, n_boot=200)
    assert r.kinds[0] == "both_censored" and r.log_ratios[0] == 0.0
    assert (r.censored_ref, r.censored_arm, r.censored_both) == (1, 1, 1)
    assert r.median_ratio.value == Bounded(1.0, "exact")
    assert r.wilcoxon_pairs == 2  # the tie is dropped from the signed-rank test
    assert r.rmst_difference.value.side == "exact"  # both are the horizon in restricted time


def test_wilcoxon_matches_scipy_and_the_exact_distribution_by_hand():
    d = np.array([0.5, 1.2, -0.3, 0.8, 2.0, 1.5])  # no ties: exact
    p, method, n = wilcoxon_p(d)
    assert (method, n) == ("exact", 6)
    assert p == pytest.approx(stats.wilcoxon(d).pvalue)
    # the one negative difference has rank 1: P(T- <= 1) = 2/64 (no negative, or rank 1 alone), times 2
    assert p == pytest.approx(4 / 64)
    # all 5 positive: the smallest two-sided p there is, 2/32
    assert wilcoxon_p(np.arange(1.0, 6.0))[0] == pytest.approx(1 / 16)


def test_wilcoxon_with_ties_and_zeros_uses_every_sign_flip():
    d = np.array([0.0, math.log(2), math.log(2), -math.log(3), math.log(4), math.log(3), 0.0])
    p, method, n = wilcoxon_p(d)
    assert (method, n) == ("permutation", 5)  # the two zeros are dropped
    nz = d[d != 0]
    ranks = stats.rankdata(np.abs(nz))
    observed = ranks[nz > 0].sum()
    null = np.array([ranks[np.array(s, bool)].sum() for s in itertools.product([0, 1], repeat=nz.size)])
    expected = min(1.0, 2 * min(np.mean(null >= observed), np.mean(null <= observed)))
    assert p == pytest.approx(expected)
    assert wilcoxon_p(np.zeros(3))[1:] == ("none", 0) and math.isnan(wilcoxon_p(np.zeros(3))[0])


def test_kaplan_meier_and_rmst_by_hand():
    # times 2, 4 (censored), 6, 8: S = 3/4 after 2, 3/4 * 1/2 = 3/8 after 6, 0 after 8
    times, censored = np.array([2.0, 4.0, 6.0, 8.0]), np.array([False, True, False, False])
    events, surv = kaplan_meier(times, censored)
    assert events.tolist() == [2.0, 6.0, 8.0] and surv == pytest.approx([0.75, 0.375, 0.0])
    # RMST to 10: 2 * 1 + 4 * 0.75 + 2 * 0.375 + 2 * 0 = 5.75; to 5: 2 + 3 * 0.75 = 4.25
    assert rmst(times, censored, 10.0) == pytest.approx(5.75)
    assert rmst(times, censored, 5.0) == pytest.approx(4.25)
    assert km_median(times, censored) == Bounded(6.0)
    # censored at the horizon only: the RMST is the mean of min(t, h); a median never reached is a bound
    times, censored = np.array([3.0, 10.0, 10.0]), np.array([False, True, True])
    assert rmst(times, censored, 10.0) == pytest.approx(23 / 3)
    assert km_median(times, censored) == Bounded(10.0, "lower")


def test_paired_restricted_difference_equals_the_difference_of_rmsts_and_marks_early_censoring():
    ref, arm = _arms([4000, None, 2000, 8000], [2000, 5000, 3000, None])
    r = compare(ref, arm, horizon=H, n_boot=500)
    assert r.rmst_ref == pytest.approx((4000 + H + 2000 + 8000) / 4)
    assert r.rmst_arm == pytest.approx((2000 + 5000 + 3000 + H) / 4)
    assert r.rmst_difference.value == Bounded(pytest.approx(r.rmst_ref - r.rmst_arm), "exact")
    # censored before the horizon (a run cut short at 10k), the restricted time is only a bound
    ref[1] = Time(10_000.0, True)
    r = compare(ref, arm, horizon=H, n_boot=500)
    assert r.rmst_difference.value == Bounded(pytest.approx((2000 + 5000 - 1000 + 8000 - H) / 4), "lower")


def test_times_must_be_positive():
    with pytest.raises(ValueError, match="positive"):
        compare({0: Time(0.0)}, {0: Time(10.0)}, horizon=H)


def test_cells_mark_every_bound():
    e = Estimate(Bounded(2.1, "lower"), Bounded(1.3), Bounded(3.0, "lower"))
    assert format_estimate(e) == "≥ 2.10x [1.30x, ≥ 3.00x]"
    assert format_estimate(Estimate(Bounded(2.1), Bounded(math.nan), Bounded(math.nan))) == "2.10x"
    assert format_steps(Bounded(15_000.0, "lower")) == "≥ 15k"
    assert format_steps(Bounded(3092.0)) == "3,092"
    assert format_steps(Bounded(3000.0), thousands=False) == "3,000"
    assert (format_p(0.03125), format_p(1e-5), format_p(math.nan)) == ("0.031", "< 0.001", "n/a")
    ref, arm = _arms([2000, None, 6000], [4000, 5000, 1000])
    cells = paired_cells(compare(ref, arm, horizon=H, n_boot=200))
    assert cells["pairs"] == "3" and cells["censored"] == "ref 1, arm 0 (both 0)"
    assert cells["median_ratio"].startswith("≥ 3.00x [")
    assert cells["wilcoxon_p"].endswith("(exact, 3 pairs)")


def test_holm_adjusts_step_down_by_hand_and_counts_nan_as_one():
    # sorted 0.01, 0.03, 0.04, NaN (= 1) over m = 4: 4 x 0.01 = 0.04; 3 x 0.03 = 0.09; 2 x 0.04 = 0.08,
    # raised to 0.09 by the step-down maximum; 1 x 1 = 1. Returned in the input's order.
    np.testing.assert_allclose(holm_adjust(np.array([0.01, 0.04, 0.03, np.nan])), [0.04, 0.09, 0.09, 1.0])
    np.testing.assert_allclose(holm_adjust(np.array([0.3, 0.6])), [0.6, 0.6])
    assert holm_adjust(np.array([0.02])).tolist() == [0.02]  # one arm: no correction
