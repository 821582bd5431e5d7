"""First hitting times, censoring and bootstrap intervals against hand-computed values."""

import numpy as np
import pandas as pd
import pytest

from md_bench.study.hitting import (
    HITTING_COLUMNS,
    HittingTime,
    bootstrap_ci,
    first_hits,
    hitting_frame,
    ratio_table,
    summary_table,
)


def _episodes(rows):
    return pd.DataFrame(rows, columns=["step", "length", "ring2_step", "ring3_step"])


def test_first_hit_is_episode_start_plus_step_within_it():
    # episodes end at 500, 1000, 1300 (a resumed run's shorter episode), 1800
    eps = _episodes([(500, 500, -1, -1), (1000, 500, 120, -1), (1300, 300, 40, 250), (1800, 500, 10, 30)])
    # ring 2: episode 2 starts at env step 500 and hits at its step 120 -> 620
    # ring 3: episode 3 starts at 1000 and hits at its step 250 -> 1250 (before episode 4's 1300 + 30)
    assert first_hits(eps) == {2: 620, 3: 1250}


def test_never_reached_is_none_and_empty_log_is_none():
    assert first_hits(_episodes([(500, 500, -1, -1)])) == {2: None, 3: None}
    assert first_hits(_episodes([])) == {2: None, 3: None}


def test_censored_runs_count_as_the_budget():
    censored = HittingTime("dreamerv3", 0, 2, None, 25_000)
    hit = HittingTime("dreamerv3", 1, 2, 700, 25_000)
    assert censored.censored and censored.steps == 25_000
    assert not hit.censored and hit.steps == 700
    frame = hitting_frame([censored, hit])
    assert list(frame.columns) == list(HITTING_COLUMNS)
    assert frame["first_hit_step"].isna().tolist() == [True, False]
    assert frame["steps"].tolist() == [25_000, 700]


def test_bootstrap_of_a_constant_is_that_constant_and_reproducible():
    rng = np.random.default_rng(0)
    assert bootstrap_ci([np.full(5, 7.0)], lambda x: x.mean(axis=-1), 100, rng) == (7.0, 7.0)
    data = np.array([1.0, 2.0, 3.0, 10.0])
    a = bootstrap_ci([data], lambda x: np.median(x, axis=-1), 500, np.random.default_rng(3))
    b = bootstrap_ci([data], lambda x: np.median(x, axis=-1), 500, np.random.default_rng(3))
    assert a == b
    assert 1.0 <= a[0] <= np.median(data) <= a[1] <= 10.0


def test_summary_median_mean_and_censored_count():
    times = [HittingTime("md", s, 2, hit, 1000) for s, hit in enumerate([100, 300, None])]
    row = summary_table(hitting_frame(times), n_boot=200).iloc[0]
    assert (row["runs"], row["reached"], row["censored"]) == (3, 2, 1)
    assert row["median"] == 300.0
    assert row["mean"] == pytest.approx((100 + 300 + 1000) / 3)  # the censored run counts as the budget
    assert 100.0 <= row["median_ci_low"] <= row["median_ci_high"] <= 1000.0


def test_ratio_of_reference_over_other():
    times = [HittingTime("dreamerv3", 0, 2, 400, 1000), HittingTime("dreamerv3", 1, 2, 600, 1000),
             HittingTime("md", 0, 2, 100, 1000), HittingTime("md", 1, 2, 100, 1000)]
    table = ratio_table(hitting_frame(times), "dreamerv3", ["md"], n_boot=300)
    assert len(table) == 1  # ring 3 has no rows, so no ratio
    row = table.iloc[0]
    assert row["ratio_of_medians"] == pytest.approx(5.0)
    assert row["ratio_of_means"] == pytest.approx(5.0)
    # resampled DreamerV3 medians and means are 400, 500 or 600 over a constant 100
    assert 4.0 <= row["median_ratio_ci_low"] <= 5.0 <= row["median_ratio_ci_high"] <= 6.0
    assert (row["censored_numerator"], row["censored_denominator"]) == (0, 0)
