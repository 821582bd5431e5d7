"""The design power of the declared verdict: its Wilcoxon p, its time model's fit, its simulation."""

import math

import numpy as np
import pandas as pd
import pytest

from md_bench.study.design_power import (
    DESIGN_POWER_COLUMNS,
    PAIR_COUNTS,
    _declared_faster,
    censored_lognormal_fit,
    design_power,
    design_power_markdown,
    ladder_design_power,
    observed_pair_sd,
    signflip_p,
)
from md_bench.study.ladder import verdict
from md_bench.study.paired import Time, compare, wilcoxon_p


def test_signflip_p_by_hand():
    # five positive pairs: only the all-positive (and all-negative) pattern is as extreme: 2 * 1/32
    assert signflip_p(np.array([1.0, 2.0, 3.0, 4.0, 5.0])) == pytest.approx(0.0625)
    # tied magnitudes get midranks 1.5, 1.5, 3: sums over 8 patterns 0, 1.5, 1.5, 3, 3, 4.5, 4.5, 6
    assert signflip_p(np.array([1.0, 1.0, 2.0])) == pytest.approx(0.25)
    # zeros are dropped; a lone pair can never be extreme; nothing left is NaN
    assert signflip_p(np.array([0.0, 3.0])) == pytest.approx(1.0)
    assert math.isnan(signflip_p(np.zeros(3)))


def test_signflip_p_matches_the_study_test_with_ties_and_zeros():
    rng = np.random.default_rng(3)
    for i in range(120):
        n = int(rng.integers(1, 12))
        d = rng.choice([-2.0, -1.0, 0.0, 0.5, 1.0, 2.0, 3.0], n) if i % 2 else rng.normal(size=n)
        expected = wilcoxon_p(d)[0]
        got = signflip_p(d)
        assert (math.isnan(got) and math.isnan(expected)) or got == pytest.approx(expected, abs=1e-12), d


def test_fit_without_censoring_is_the_normal_mle():
    times = [Time(v) for v in (1000.0, 2000.0, 4000.0, 8000.0)]
    mus, sd = censored_lognormal_fit({"a": times})
    x = np.log([1000.0, 2000.0, 4000.0, 8000.0])
    assert mus["a"] == pytest.approx(x.mean(), abs=1e-4)
    assert sd == pytest.approx(x.std(ddof=0), abs=1e-4)


def test_fit_shares_one_sd_and_reads_censoring_as_later():
    a = [Time(v) for v in (1000.0, 4000.0)]
    b = [Time(v) for v in (2000.0, 8000.0)]
    mus, sd = censored_lognormal_fit({"a": a, "b": b})
    # no censoring: each mean is its group's, the sd pools the squared deviations over all four
    assert mus["a"] == pytest.approx(np.log([1000.0, 4000.0]).mean(), abs=1e-4)
    assert mus["b"] == pytest.approx(np.log([2000.0, 8000.0]).mean(), abs=1e-4)
    assert sd == pytest.approx(math.log(2.0), abs=1e-4)  # every log deviates by log(4)/2 from its mean
    # censoring b's second time at 8000 says "8000 or later": b's mean moves up; a group never seen is NaN
    mus_c, _ = censored_lognormal_fit({"a": a, "b": [b[0], Time(8000.0, True)], "c": [Time(9000.0, True)]})
    assert mus_c["b"] > mus["b"] and math.isnan(mus_c["c"])
    assert all(math.isnan(v) for v in censored_lognormal_fit({"c": [Time(9000.0, True)]})[0].values())
    # two groups, each observed at one value: the sd would shrink to 0 without bound, so nothing is fitted
    mus_one, sd_one = censored_lognormal_fit({"a": [Time(1000.0)] * 3, "b": [Time(2000.0)] * 3})
    assert math.isnan(sd_one) and all(math.isnan(v) for v in mus_one.values())


def test_design_power_edges():
    # no speedup: "faster" is as rare as a one-sided false positive (alpha / 2, within simulation error)
    null = design_power(math.log(10_000), 0.3, 1.0, 0.5, 10, 1e9, sims=2000)
    assert null < 0.05
    # 5 pairs: the smallest two-sided p is 1/16, so nothing is ever declared
    assert design_power(math.log(10_000), 0.3, 4.2, 0.1, 5, 1e9, sims=200) == 0.0
    # a large clean speedup at 10 pairs, no censoring: always declared
    assert design_power(math.log(10_000), 0.3, 4.2, 0.1, 10, 1e9, sims=200) == 1.0
    # both arms far past the budget: every pair is a tie at the budget, nothing is declared
    assert design_power(math.log(1e6), 0.1, 2.0, 0.1, 10, 30_000, sims=200) == 0.0
    # censoring costs power: the same design with a budget below the reference's median sees less
    free = design_power(math.log(30_000), 0.3, 2.0, 0.5, 10, 1e9, sims=1000)
    cut = design_power(math.log(30_000), 0.3, 2.0, 0.5, 10, 20_000, sims=1000)
    assert cut < free
    with pytest.raises(ValueError):
        design_power(0.0, 0.0, 2.0, 0.5, 10, 1e9)


def test_declared_faster_is_the_ladder_verdict():
    rng = np.random.default_rng(7)
    budget, checked = 30_000.0, 0
    for _ in range(150):
        n = int(rng.integers(6, 11))
        ref = np.minimum(rng.integers(5, 40, n) * 1000.0, budget)
        arm = np.minimum(rng.integers(2, 24, n) * 1000.0, budget)
        ref_c, arm_c = rng.random(n) < 0.3, rng.random(n) < 0.2
        ref, arm = np.where(ref_c, budget, ref), np.where(arm_c, budget, arm)
        result = compare({i: Time(ref[i], bool(ref_c[i])) for i in range(n)},
                         {i: Time(arm[i], bool(arm_c[i])) for i in range(n)}, budget, n_boot=0)
        log = np.array(result.log_ratios)
        only_arm = np.array([k == "arm_censored" for k in result.kinds])
        expected = verdict(result, result.wilcoxon_p) == "arm faster"
        assert _declared_faster(log, only_arm, 0.05) == expected, (ref, ref_c, arm, arm_c)
        checked += expected
    assert checked > 5  # the agreement covers cases declared faster, not only the rejections


def test_declared_faster_needs_a_median_the_censored_pairs_cannot_move():
    # five small negative bounds (arm censored) and five large gains: the median, (-0.01 + 2) / 2, is
    # positive, but moving the bounds to -inf takes it there; at any p threshold it is not "faster"
    log = np.array([-0.01] * 5 + [2.0, 3.0, 4.0, 5.0, 6.0])
    assert not _declared_faster(log, np.array([True] * 5 + [False] * 5), 1.0)
    assert _declared_faster(log, np.zeros(10, dtype=bool), 1.0)  # the same values observed: faster
    assert not _declared_faster(log, np.zeros(10, dtype=bool), 0.01)  # but not at p 0.01


def test_observed_pair_sd_pools_centred_log_ratios_by_hand():
    t = Time
    by_arm = {
        "a": {0: t(1000.0), 1: t(2000.0), 2: t(4000.0), 3: t(9000.0, True)},
        "b": {0: t(1000.0), 1: t(1000.0), 2: t(1000.0), 3: t(3000.0)},
        "c": {0: t(5000.0, True), 1: t(1000.0), 2: t(250.0), 3: t(6000.0)},
    }
    # a/b, exact on seeds 0-2: log-ratios 0, log 2, 2 log 2, deviations -log 2, 0, log 2
    # a/c, exact on seeds 1 and 2 only: log 2, 4 log 2 -> deviations -1.5 log 2, 1.5 log 2
    # b/c, exact on seeds 1-3: 0, 2 log 2, -log 2 -> mean log 2 / 3
    bc = np.log([1.0, 4.0, 0.5])
    squares = 2 * math.log(2) ** 2 + 4.5 * math.log(2) ** 2 + float(np.sum((bc - bc.mean()) ** 2))
    sd, pairs = observed_pair_sd(by_arm)
    assert pairs == 8 and sd == pytest.approx(math.sqrt(squares / (8 - 3)))
    # one exact pair per two arms: no spread to see
    assert math.isnan(observed_pair_sd({"a": {0: t(1.0)}, "b": {0: t(2.0)}})[0])


def _per_run(rows):
    columns = ["algo", "seed", "reach2", "reach2_censored", "reach3", "reach3_censored"]
    return pd.DataFrame(rows, columns=columns)


def test_ladder_design_power_states_its_design():
    rows = [("dreamerv3", s, 20_000 + 1000 * s, False, 30_000, s > 0) for s in range(3)]
    rows += [(arm, s, 10_000 + 1000 * s, False, 15_000 + 1000 * s, False) for arm in ("x", "y")
             for s in range(3)]
    table = ladder_design_power(_per_run(rows), "dreamerv3", 30_000, sims=50)
    assert list(table.columns) == list(DESIGN_POWER_COLUMNS)
    assert sorted(set(table["pairs"])) == sorted({3, *PAIR_COUNTS})
    assert set(table["metric"]) == {"reach2", "reach3"} and (table["holm_arms"] == 2).all()
    assert (table.loc[table["pairs"] == 3, "power"] == 0).all()  # 3 pairs never reach p < 0.025
    ring3 = table[table["metric"] == "reach3"].iloc[0]
    assert (ring3["ref_runs"], ring3["ref_observed"]) == (3, 1) and ring3["ref_fit_median"] > 30_000
    # ring 2, every run observed: x/y are the same times (no spread), reference/x and reference/y each
    # log(20/10), log(21/11), log(22/12); 9 pairs in 3 sets
    ring2 = table[table["metric"] == "reach2"].iloc[0]
    ref_x = np.log([20 / 10, 21 / 11, 22 / 12])
    expected = math.sqrt(2 * float(np.sum((ref_x - ref_x.mean()) ** 2)) / (9 - 3))
    assert ring2["observed_pairs"] == 9 and ring2["observed_pair_sd"] == pytest.approx(expected)
    text = "\n".join(design_power_markdown(table, "dreamerv3", 30_000))
    assert "Holm over 2 arms" in text
    assert "| power at 3 pairs | power at 10 pairs | power at 20 pairs |" in text
    # no reference, or no arm paired with it: an empty table with the columns, and no markdown
    for frame in (_per_run(rows[3:]), _per_run(rows[:3])):
        empty = ladder_design_power(frame, "dreamerv3", 30_000, sims=50)
        assert empty.empty and list(empty.columns) == list(DESIGN_POWER_COLUMNS)
        assert design_power_markdown(empty, "dreamerv3", 30_000) == []


def test_ladder_design_power_states_each_declared_holm_family_at_its_size():
    """Two arms of the first family (3 declared), then one of the later (4 declared) too: m = 3 and 4."""
    rows = [("dreamerv3", s, 20_000 + 1000 * s, False, 30_000, True) for s in range(3)]
    rows += [(arm, s, 10_000 + 1000 * s, False, 15_000, False) for arm in ("dreamerv3_oracle", "md")
             for s in range(3)]
    first = ladder_design_power(_per_run(rows), "dreamerv3", 30_000, sims=20)
    assert (first["holm_arms"] == 3).all()  # md_literal, not run, still counts
    rows += [("dreamerv3_coverage", s, 12_000, False, 16_000, False) for s in range(3)]
    both = ladder_design_power(_per_run(rows), "dreamerv3", 30_000, sims=20)
    assert sorted(set(both["holm_arms"])) == [3, 4] and len(both) == 2 * len(first)
    # the same simulated studies at a stricter threshold never declare more: m = 4's power is at most
    # m = 3's, cell by cell (rows in the same order per m; ring 3's reference never reaches: NaN), and
    # at 10 or 20 pairs it is lower somewhere
    three = both[both["holm_arms"] == 3].reset_index(drop=True)
    four = both[both["holm_arms"] == 4].reset_index(drop=True)
    assert (three["pairs"] == first["pairs"]).all() and (three["metric"] == four["metric"]).all()
    ring2 = (three["metric"] == "reach2").to_numpy()
    assert three["power"][~ring2].isna().all() and four["power"][~ring2].isna().all()
    assert (four["power"][ring2] <= three["power"][ring2]).all()
    assert (four["power"][ring2] < three["power"][ring2]).any()
    text = "\n".join(design_power_markdown(both, "dreamerv3", 30_000))
    assert "0.05 / m (Holm over the m arms of the arm's declared family" in text
    assert ("| power at 3 pairs, m = 3 | power at 10 pairs, m = 3 | power at 20 pairs, m = 3 | "
            "power at 3 pairs, m = 4 | power at 10 pairs, m = 4 | power at 20 pairs, m = 4 |") in text
