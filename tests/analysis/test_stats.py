"""Threshold steps, hitting steps, alignment and final returns on curves with hand-computable answers."""

import numpy as np
import pytest

from md_bench.analysis.align import align_task, smooth_rows, task_grid
from md_bench.analysis.stats import ThresholdSpec, final_returns, first_hit
from md_bench.analysis.tables import threshold_tables
from md_bench.errors import UserError

STEPS = list(range(0, 100_001, 10_000))  # 0, 10k, ..., 100k


def linear(slope):
    """return = slope * step / 1000, capped at 100."""
    return [min(100.0, slope * s / 1000) for s in STEPS]


def test_first_hit_is_the_first_grid_point_at_or_above_the_level():
    grid = np.array([0.0, 10.0, 20.0, 30.0])
    assert first_hit(grid, np.array([0.0, 5.0, 9.0, 12.0]), 9.0) == 20.0
    assert np.isnan(first_hit(grid, np.array([0.0, 5.0, 8.0, 8.5]), 9.0))
    assert first_hit(grid, np.array([np.nan, 10.0, 0.0, 0.0]), 9.0) == 10.0


def test_threshold_steps_of_the_seed_mean_curve(make_tidy):
    # Reference climbs 1 point per 1k steps to 100 at 100k: M = 100, 90% = 90 -> reached at 90k.
    # "fast" climbs 2 per 1k: 90 at 45k, first grid point >= 90 is 50k; 80% (80) exactly at 40k.
    # "slow" climbs 0.5 per 1k: 50 at 100k, never reaches 75 -> N/A.
    curves = make_tidy(
        {
            ("dreamerv3", "walker_walk", 0): (STEPS, linear(1.0)),
            ("md_h15", "walker_walk", 0): (STEPS, linear(2.0)),
            ("slow", "walker_walk", 0): (STEPS, linear(0.5)),
        }
    )
    tables, ref_max = threshold_tables(curves, ThresholdSpec(), (90, 80))
    assert ref_max == {"walker_walk": 100.0}
    t90, t80 = tables
    assert t90.cell("walker_walk", "dreamerv3").value == 90.0
    assert t90.cell("walker_walk", "md_h15").value == 50.0
    assert t80.cell("walker_walk", "md_h15").value == 40.0
    assert t90.cell("walker_walk", "slow").status == "na"
    assert t90.cell("walker_walk", "md_h15").marker == "bold"
    assert t90.cell("walker_walk", "dreamerv3").marker == "underline"
    assert t90.cell("walker_walk", "slow").marker == "none"


def test_reference_max_mean_curve_versus_per_seed_maxima(make_tidy):
    # Seed 0 peaks at 100 at step 10k, seed 1 peaks at 100 at 20k: the mean curve peaks at 60
    # ([100, 20] and [20, 100] average to 60), the per-seed maxima average to 100.
    steps = [0, 10_000, 20_000]
    curves = make_tidy(
        {
            ("dreamerv3", "t", 0): (steps, [0, 100, 20]),
            ("dreamerv3", "t", 1): (steps, [0, 20, 100]),
        }
    )
    _, mean_max = threshold_tables(curves, ThresholdSpec(ref_max="mean-curve"), (50,))
    _, seed_max = threshold_tables(curves, ThresholdSpec(ref_max="per-seed"), (50,))
    assert mean_max["t"] == 60.0
    assert seed_max["t"] == 100.0


def test_per_seed_hitting_steps_give_mean_std_and_reached_count(make_tidy):
    # Reference max 100 -> 90% = 90. Seeds of "m" reach 90 at 20k, 40k and never: mean 30k, std 10k, 2/3.
    steps = [0, 10_000, 20_000, 30_000, 40_000]
    curves = make_tidy(
        {
            ("dreamerv3", "t", 0): (steps, [0, 25, 50, 75, 100]),
            ("m", "t", 0): (steps, [0, 50, 90, 90, 90]),
            ("m", "t", 1): (steps, [0, 10, 20, 30, 95]),
            ("m", "t", 2): (steps, [0, 10, 20, 30, 40]),
        }
    )
    (t90,), _ = threshold_tables(curves, ThresholdSpec(hit="per-seed"), (90,))
    cell = t90.cell("t", "m")
    assert (cell.value, cell.std, cell.note) == (30.0, 10.0, "2/3")
    (mean_curve,), _ = threshold_tables(curves, ThresholdSpec(hit="mean-curve"), (90,))
    assert mean_curve.cell("t", "m").status == "na"  # mean at 40k is (90 + 95 + 40) / 3 = 75


def test_misaligned_seeds_are_interpolated_onto_the_grid(make_tidy):
    # Seed 0 logs at 0, 10k, 20k; seed 1 at 5k, 15k, 25k, both on the line return = step / 1000.
    curves = make_tidy(
        {
            ("a", "t", 0): ([0, 10_000, 20_000], [0.0, 10.0, 20.0]),
            ("a", "t", 1): ([5_000, 15_000, 25_000], [5.0, 15.0, 25.0]),
        }
    )
    grid = task_grid(curves)
    np.testing.assert_array_equal(grid, [0, 10_000, 20_000])  # spacing 10k from the first logged step
    aligned = align_task(curves, grid_step=5_000)["a"]
    np.testing.assert_array_equal(aligned.grid, np.arange(0, 25_001, 5_000))
    # Seed 1 has no value before 5k or seed 0 after 20k: no extrapolation, so the mean is only where both are.
    np.testing.assert_allclose(aligned.mean_curve(), [np.nan, 5, 10, 15, 20, np.nan])


def test_smoothing_is_a_trailing_mean():
    np.testing.assert_allclose(smooth_rows(np.array([[0.0, 3.0, 6.0, 9.0]]), 2), [[0.0, 1.5, 4.5, 7.5]])
    np.testing.assert_allclose(smooth_rows(np.array([0.0, 3.0]), 1), [0.0, 3.0])


def test_smoothing_changes_what_counts_as_reaching(make_tidy):
    # A single spike to 100 at 20k: unsmoothed, "m" reaches 90% of the reference's 100 there; with a
    # trailing mean over 2 points the spike becomes 50 and the threshold moves with the smoothed reference.
    steps = [0, 10_000, 20_000, 30_000]
    curves = make_tidy(
        {
            ("dreamerv3", "t", 0): (steps, [0, 100, 100, 100]),
            ("m", "t", 0): (steps, [0, 0, 100, 0]),
        }
    )
    (raw,), _ = threshold_tables(curves, ThresholdSpec(), (90,))
    (smooth,), ref = threshold_tables(curves, ThresholdSpec(smooth=2), (90,))
    assert raw.cell("t", "m").value == 20.0
    assert ref["t"] == 100.0
    assert smooth.cell("t", "m").status == "na"


def test_final_return_window(make_tidy):
    curves = make_tidy({("a", "t", 0): ([0, 25, 50, 75, 100], [0, 1, 2, 3, 4])})
    assert final_returns(curves, 0.0).tolist() == [4.0]  # the last point
    assert final_returns(curves, 0.3).tolist() == [3.5]  # steps >= 70: 75 and 100
    with pytest.raises(UserError, match="final-window"):
        final_returns(curves, 1.5)


def test_reference_missing_is_one_clear_error(make_tidy):
    curves = make_tidy({("a", "t", 0): ([0, 1], [0, 1])})
    with pytest.raises(UserError, match="reference method 'dreamerv3' is not in the source"):
        threshold_tables(curves, ThresholdSpec(), (90,))


def test_spec_rejects_unknown_modes():
    with pytest.raises(UserError, match="hit must be one of"):
        ThresholdSpec(hit="median")


def test_task_without_reference_runs_is_reported_not_guessed(make_tidy):
    curves = make_tidy(
        {
            ("dreamerv3", "a", 0): (STEPS, linear(1.0)),
            ("md_h15", "a", 0): (STEPS, linear(2.0)),
            ("md_h15", "b", 0): (STEPS, linear(2.0)),
        }
    )
    (t90,), ref_max = threshold_tables(curves, ThresholdSpec(), (90,))
    assert list(ref_max) == ["a"]
    assert t90.cell("b", "md_h15").status == "missing"
    assert "No Dreamer V3 runs (no threshold) on: b." in t90.footer
