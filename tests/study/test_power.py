"""Power of the paired test: monotone in seeds, equal to a simulation, and the Wilcoxon's small-n floor."""

import math

import numpy as np
import pytest
from scipy import stats

from md_bench.study.paired import Time, compare
from md_bench.study.power import (
    exact_log_ratios,
    informative_log_ratios,
    log_ratio_sd,
    paired_t_power,
    power_rows,
    seeds_for_power,
    wilcoxon_power,
)


def test_power_grows_with_seeds_and_with_the_speedup():
    n = np.arange(2, 41)
    power = paired_t_power(2.0, 1.1, n)
    assert np.all(np.diff(power) > 0)
    assert paired_t_power(4.2, 1.1, 10) > paired_t_power(2.0, 1.1, 10)
    # no speedup: the power is the test's size; a slowdown is found as often as the same speedup
    assert paired_t_power(1.0, 1.1, 10) == pytest.approx(0.05)
    assert paired_t_power(0.5, 1.1, 10) == pytest.approx(paired_t_power(2.0, 1.1, 10))
    # a huge effect against a tiny spread (many ties) is power 1, not NaN from scipy's far tail
    assert paired_t_power(2.0, 0.043, 5) == pytest.approx(1.0)


@pytest.mark.parametrize(("ratio", "n"), [(2.0, 10), (4.2, 5)])
def test_t_power_matches_a_simulation(ratio, n):
    sims = 20_000
    x = np.random.default_rng(1).normal(math.log(ratio), 1.1, (sims, n))
    simulated = np.mean(stats.ttest_1samp(x, 0.0, axis=1).pvalue < 0.05)
    # binomial standard error at most 0.0036: allow about four
    assert paired_t_power(ratio, 1.1, n) == pytest.approx(simulated, abs=0.015)


def test_seeds_for_power_is_the_first_count_that_reaches_the_target():
    for ratio in (2.0, 4.2):
        n = seeds_for_power(ratio, 1.1)
        assert paired_t_power(ratio, 1.1, n) >= 0.8 > paired_t_power(ratio, 1.1, n - 1)
    assert seeds_for_power(1.01, 1.1, max_seeds=100) is None


def test_the_exact_wilcoxon_cannot_reject_with_five_pairs_and_nears_the_t_test_later():
    # with 5 pairs the smallest two-sided p is 2/32 > 0.05, whatever the speedup
    assert wilcoxon_power(4.2, 1.1, 5) == 0.0
    assert wilcoxon_power(2.0, 1.1, 15, seed=3) == wilcoxon_power(2.0, 1.1, 15, seed=3)
    # efficiency 3/pi under normality: a little below the t-test, not far
    t, w = paired_t_power(2.0, 1.1, 15), wilcoxon_power(2.0, 1.1, 15, n_sim=8000)
    assert t - 0.06 < w < t + 0.02


def test_power_rows_from_the_data_sd():
    logs = [0.2, 1.5, -0.4, 0.9, 2.2, 0.0]
    r = compare({k: Time(1000.0 * math.exp(v)) for k, v in enumerate(logs)},
                {k: Time(1000.0) for k in range(6)}, horizon=1e5, n_boot=10)
    sd = log_ratio_sd(r)
    assert sd == pytest.approx(np.std(logs, ddof=1))
    rows = power_rows(sd, len(r.seeds))
    assert [row["ratio"] for row in rows] == [2.0, 4.2]
    assert rows[0]["power_t"] == pytest.approx(paired_t_power(2.0, sd, 6))
    assert rows[1]["seeds_for_target"] == seeds_for_power(4.2, sd)
    with pytest.raises(ValueError, match="at least 2 seeds"):
        paired_t_power(2.0, sd, 1)


def test_pairs_censored_on_both_sides_do_not_shrink_the_spread():
    logs = [0.2, 1.5, -0.4]
    ref = {k: Time(1000.0 * math.exp(v)) for k, v in enumerate(logs)}
    arm = {k: Time(1000.0) for k in range(3)}
    ref[3], arm[3] = Time(5000.0, censored=True), Time(5000.0, censored=True)  # neither reached: log 0
    r = compare(ref, arm, horizon=5000.0, n_boot=10)
    assert r.kinds[3] == "both_censored" and len(r.seeds) == 4
    np.testing.assert_allclose(informative_log_ratios(r), logs)
    assert log_ratio_sd(r) == pytest.approx(np.std(logs, ddof=1))  # not the sd of [0.2, 1.5, -0.4, 0]
    one = compare({0: Time(2000.0), 1: Time(5000.0, censored=True)},
                  {0: Time(1000.0), 1: Time(5000.0, censored=True)}, horizon=5000.0, n_boot=10)
    assert math.isnan(log_ratio_sd(one))  # one informative pair: no spread, so no power


def test_one_sided_bounds_count_for_the_seeds_but_not_for_the_spread():
    # three exact pairs, then two pairs censored on one side at the budget: log(29/30) (arm censored,
    # an upper bound) and log(30/30) = 0 (reference censored, a lower bound)
    logs = [0.2, 1.5, -0.4]
    ref = {k: Time(1000.0 * math.exp(v)) for k, v in enumerate(logs)}
    arm = {k: Time(1000.0) for k in range(3)}
    ref[3], arm[3] = Time(29_000.0), Time(30_000.0, censored=True)
    ref[4], arm[4] = Time(30_000.0, censored=True), Time(30_000.0)
    r = compare(ref, arm, horizon=30_000.0, n_boot=10)
    assert r.kinds[3:] == ("arm_censored", "ref_censored")
    np.testing.assert_allclose(exact_log_ratios(r), logs)
    assert informative_log_ratios(r).size == 5  # the power is stated for five pairs
    assert log_ratio_sd(r) == pytest.approx(np.std(logs, ddof=1))
    # with the bounds alone the spread is n/a, where taking them as values gave sd 0.024 and power 1.00
    bounds = compare({0: ref[3], 1: ref[4]}, {0: arm[3], 1: arm[4]}, horizon=30_000.0, n_boot=10)
    assert informative_log_ratios(bounds).size == 2 and exact_log_ratios(bounds).size == 0
    assert math.isnan(log_ratio_sd(bounds))
