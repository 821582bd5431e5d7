"""Bootstrap intervals of hitting steps and speedups with known answers; bounded memory and grids."""

import tracemalloc

import numpy as np
import pandas as pd
import pytest

from md_bench.analysis.align import MAX_GRID, Aligned, align_task, task_grid
from md_bench.analysis.plotting import seed_band
from md_bench.analysis.render import cell_text
from md_bench.analysis.sources import load_curves
from md_bench.analysis.speedup import speedup_table
from md_bench.analysis.stats import ThresholdSpec, bootstrap_hits, percentile_interval
from md_bench.analysis.tables import threshold_tables

GRID = np.array([0.0, 10e3, 20e3, 30e3, 40e3, 50e3])
FAST = [0, 100, 100, 100, 100, 100]  # reaches 90 at 10k
SLOW = [0, 0, 0, 100, 100, 100]  # reaches 90 at 30k
NEVER = [0, 0, 0, 0, 0, 0]


def run(*rows) -> Aligned:
    return Aligned(grid=GRID, values=np.array(rows, float), seeds=tuple(str(i) for i in range(len(rows))))


def test_percentile_interval_takes_order_statistics_and_sorts_never_last():
    # 100 samples 1..100, 90%: the lower bound is the floor(0.05 x 99) = 4th order statistic (value 5), the
    # upper the ceil(0.95 x 99) = 95th (value 96).
    ci = percentile_interval(np.arange(1.0, 101.0), 0.9)
    assert (ci.low, ci.high, ci.hits, ci.reps) == (5.0, 96.0, 100, 100)
    ci = percentile_interval(np.array([1.0, 2.0, np.inf, np.inf]), 0.5)
    assert (ci.low, ci.high, ci.hits) == (1.0, np.inf, 2)  # half the resamples never reach it
    ci = percentile_interval(np.array([np.nan, 3.0]), 0.9)  # undefined samples are dropped
    assert (ci.low, ci.high, ci.hits, ci.reps) == (3.0, 3.0, 1, 2)


def test_mean_curve_hitting_step_resamples_have_the_known_distribution():
    # Two seeds reach 90 at 10k and 30k. Resamples {fast, fast} (p = 1/4) hit at 10k; {slow, slow} (1/4) and
    # {fast, slow} (1/2, mean 50 until 30k) at 30k. So 10k with p = 1/4, 30k with 3/4; the 95% interval is
    # [10k, 30k].
    boots = bootstrap_hits(run(FAST, SLOW), [90.0], "mean-curve", 4000, np.random.default_rng(0))[0]
    assert set(boots) == {10e3, 30e3}
    assert abs(np.mean(boots == 10e3) - 0.25) < 0.03  # binomial sd 0.007
    ci = percentile_interval(boots, 0.95)
    assert (ci.low, ci.high, ci.hits) == (10e3, 30e3, 4000)


def test_per_seed_hitting_step_resamples_have_the_known_distribution():
    # Per seed: 10k and 30k; resampled means 10k (1/4), 20k (1/2), 30k (1/4).
    boots = bootstrap_hits(run(FAST, SLOW), [90.0], "per-seed", 4000, np.random.default_rng(1))[0]
    assert set(boots) == {10e3, 20e3, 30e3}
    assert abs(np.mean(boots == 20e3) - 0.5) < 0.04


def test_resamples_that_never_reach_count_as_never_and_give_k_of_n():
    # Seed 1 never reaches 90: only {fast, fast} (p = 1/4) does; {fast, never} averages 50.
    boots = bootstrap_hits(run(FAST, NEVER), [90.0], "mean-curve", 2000, np.random.default_rng(2))[0]
    hits = np.isfinite(boots).sum()
    assert abs(hits / 2000 - 0.25) < 0.04
    ci = percentile_interval(boots, 0.95)
    assert ci.low == 10e3 and ci.high == np.inf and ci.hits == hits


def tidy(rows: dict[tuple[str, int], list[float]]) -> pd.DataFrame:
    return pd.concat(
        [
            pd.DataFrame(
                {"algo": a, "task": "t", "seed": str(s), "step": GRID, "return": np.asarray(y, float)}
            )
            for (a, s), y in rows.items()
        ],
        ignore_index=True,
    )


def test_threshold_and_speedup_cells_carry_intervals_with_the_known_answer():
    # Reference: two identical seeds reaching 100 at 40k (M = 100, 90% hit at 40k in every resample).
    # Method m: FAST and SLOW above -> point estimate 30k (mean curve 50 until 30k), resamples 10k (1/4) or
    # 30k (3/4). Speedup 40k / 30k = 1.33x; resampled 4x (1/4) or 1.33x (3/4): interval [1.33x, 4.00x].
    ref = [0, 0, 0, 0, 100, 100]
    curves = tidy(
        {("dreamerv3", 0): ref, ("dreamerv3", 1): ref, ("m", 0): FAST, ("m", 1): SLOW, ("one", 0): FAST}
    )
    (t90,), _ = threshold_tables(curves, ThresholdSpec(reps=2000, seed=0), (90,))
    assert cell_text(t90.cell("t", "one"), t90) == "10.0k"  # one seed: resampling gives it back, no interval
    cell = t90.cell("t", "m")
    assert cell.value == 30.0 and (cell.ci.low, cell.ci.high) == (10.0, 30.0)
    assert cell_text(cell, t90) == "30.0k [10.0k, 30.0k]"
    assert cell_text(t90.cell("t", "dreamerv3"), t90) == "40.0k [40.0k, 40.0k]"
    sp = speedup_table(t90, "dreamerv3")
    s = sp.cell("t", "m")
    assert s.value == pytest.approx(4 / 3)
    assert (round(s.ci.low, 4), s.ci.high) == (round(4 / 3, 4), 4.0)
    assert cell_text(s, sp) == "1.33x [1.33x, 4.00x]"
    assert cell_text(dict(sp.summary)["Ratio of mean steps"]["m"], sp) == "1.33x (1/1) [1.33x, 4.00x]"
    # A method that never reaches it in 3/4 of the resamples: speedup bound 0 (x / never), k/n in the cell.
    curves = tidy({("dreamerv3", 0): ref, ("dreamerv3", 1): ref, ("m", 0): FAST, ("m", 1): NEVER})
    (t90,), _ = threshold_tables(curves, ThresholdSpec(reps=400, seed=0), (90,))
    text = cell_text(t90.cell("t", "m"), t90)
    assert text.startswith("N/A [10.0k, N/A; ") and text.endswith("/400]")


def dmc_like_scores(tasks: int = 3, seeds: int = 10) -> list[dict]:
    """Shaped like DreamerV3's DMC-vision file: clusters of 8 episodes 2 env steps apart every ~8k, to 1M."""
    rng = np.random.default_rng(0)
    starts = 8002 + 8016 * np.arange(124)
    xs = (starts[:, None] + 2 * np.arange(8)).ravel()  # 992 points per seed, 993,984 the last
    return [
        {
            "task": f"dmc_task_{t}",
            "method": "dreamerv3",
            "seed": s,
            "xs": xs.tolist(),
            "ys": (1000 * (1 - np.exp(-xs / 3e5)) + rng.normal(0, 50, xs.size)).tolist(),
        }
        for t in range(tasks)
        for s in range(seeds)
    ]


def test_bounded_memory_on_a_scores_file_shaped_like_dmc_vision(tmp_path, make_scores):
    path = make_scores(tmp_path / "dmc.json.gz", dmc_like_scores())
    # Unbinned, the median logged spacing is 2 env steps: an uncapped grid would have 496,992 points per task,
    # 10 seeds x that x 8 bytes = 40 MB per method and task, and a bootstrap of it gigabytes.
    raw = load_curves(str(path), bin_steps=0).curves
    task = raw[raw["task"] == "task_0"]
    assert len(task_grid(task)) == MAX_GRID
    tracemalloc.start()
    try:
        tables, _ = threshold_tables(raw, ThresholdSpec(reps=2000), (90,))
        seed_band(align_task(task)["dreamerv3"], "ci", 2000, 0)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 64 * 2**20, f"peak {peak / 2**20:.1f} MB"
    assert "widened to fit the 1000-point cap for Dreamer V3 on task_0, task_1, task_2" in tables[0].footer[1]
    # Binned (the default), every task has 100 points 10k apart and the footer says so.
    binned = load_curves(str(path)).curves
    assert sorted(set(binned["step"])) == [10e3 * k for k in range(1, 101)]
    (t90,), _ = threshold_tables(binned, ThresholdSpec(), (90,))
    assert "Dreamer V3 10k on every task (3); up to 1M env steps." in t90.footer[1]
