"""Marks, the average row, the performance table, speedups and rendering, with hand-computable answers."""

import math

import pytest

from md_bench.analysis.render import to_csv, to_latex, to_markdown
from md_bench.analysis.speedup import speedup_table
from md_bench.analysis.stats import ThresholdSpec
from md_bench.analysis.tables import (
    Cell,
    Table,
    performance_table,
    rank_markers,
    reference_maxima,
    return_at_hits_tables,
    return_at_tables,
    threshold_tables,
)
from md_bench.errors import UserError


def test_rank_markers_best_bold_second_underlined():
    assert rank_markers({"a": 3.0, "b": 1.0, "c": 2.0}, "higher", 1) == {
        "a": "bold",
        "b": "none",
        "c": "underline",
    }
    assert rank_markers({"a": 3.0, "b": 1.0, "c": 2.0}, "lower", 1) == {
        "a": "none",
        "b": "bold",
        "c": "underline",
    }


def test_rank_markers_ties_share_a_mark_and_nan_is_never_marked():
    # Competition ranking: two tied for best are both bold and nobody is second.
    assert rank_markers({"a": 5.0, "b": 5.0, "c": 4.0}, "higher", 1) == {
        "a": "bold",
        "b": "bold",
        "c": "none",
    }
    # Ties are judged on the printed value: 5.04 and 4.96 both print as 5.0.
    assert rank_markers({"a": 5.04, "b": 4.96, "c": 4.0}, "higher", 1)["b"] == "bold"
    marks = rank_markers({"a": math.nan, "b": 2.0, "c": 1.0}, "lower", 1)
    assert marks == {"b": "underline", "c": "bold"}


def test_performance_table_mean_std_average_row_and_marks(make_tidy):
    # Final window 0 -> the last return of each seed. a: seeds end at 10 and 20 -> 15 +- 5 (ddof 0).
    curves = make_tidy(
        {
            ("a", "t1", 0): ([0, 1], [0, 10]),
            ("a", "t1", 1): ([0, 1], [0, 20]),
            ("b", "t1", 0): ([0, 1], [0, 30]),
            ("a", "t2", 0): ([0, 1], [0, 50]),
            ("b", "t2", 0): ([0, 1], [0, 40]),
        }
    )
    t = performance_table(curves, final_window=0.0, ddof=0)
    a1 = t.cell("t1", "a")
    assert (a1.value, a1.std) == (15.0, 5.0)
    assert t.cell("t1", "b").marker == "bold" and a1.marker == "underline"
    label, avg = t.summary[0]
    assert label == "AVG. Score"
    assert avg["a"].value == 32.5 and avg["b"].value == 35.0  # (15 + 50) / 2 and (30 + 40) / 2
    assert avg["b"].marker == "bold"
    assert "Seeds per (method, task): a 2 on 1 of 2 tasks (t2 1); b 1 on 2 of 2 tasks." in t.footer
    t1 = performance_table(curves, final_window=0.0, ddof=1)
    assert t1.cell("t1", "a").std == pytest.approx(7.0710678)
    assert t1.cell("t1", "b").std is None and t1.cell("t1", "b").note == "1 seed"


def test_average_row_uses_only_tasks_every_method_has(make_tidy):
    curves = make_tidy(
        {("a", "t1", 0): ([0], [10]), ("b", "t1", 0): ([0], [20]), ("a", "t2", 0): ([0], [99])}
    )
    t = performance_table(curves, final_window=0.0)
    avg = dict(t.summary)["AVG. Score"]
    assert avg["a"].value == 10.0  # t2 left out: b has no run there
    assert any("left out because a method has no value: t2" in line for line in t.footer)


def _thr(cells: dict) -> Table:
    tasks = sorted({t for t, _ in cells})
    return Table(
        key="threshold_90",
        title="x",
        tasks=tasks,
        methods=["dreamerv3", "md"],
        cells=cells,
        unit="k",
        better="lower",
    )


def test_speedups_exclude_na_or_count_it_at_the_budget():
    # t1: 100k vs 50k -> 2x; t2: 300k vs 100k -> 3x; t3: 400k vs N/A.
    thr = _thr(
        {
            ("t1", "dreamerv3"): Cell(100.0),
            ("t1", "md"): Cell(50.0),
            ("t2", "dreamerv3"): Cell(300.0),
            ("t2", "md"): Cell(100.0),
            ("t3", "dreamerv3"): Cell(400.0),
            ("t3", "md"): Cell(status="na"),
        }
    )
    ex = speedup_table(thr, "dreamerv3", "exclude")
    rows = dict(ex.summary)
    assert ex.cell("t1", "md").value == 2.0 and ex.cell("t3", "md").status == "na"
    assert rows["Mean of ratios"]["md"].value == 2.5  # (2 + 3) / 2
    assert rows["Ratio of mean steps"]["md"].value == pytest.approx(
        200 / 75
    )  # mean(100, 300) / mean(50, 100)
    assert rows["Max ratio"]["md"].value == 3.0 and rows["Max ratio"]["md"].note == "T2"
    assert rows["Mean of ratios"]["md"].note == "2/3"
    assert any("N/A excluded" in line for line in ex.footer)
    bud = speedup_table(thr, "dreamerv3", "budget", {"t1": 1000.0, "t2": 1000.0, "t3": 800.0})
    # 400 / 800, an upper bound: md never reached it, so its true steps are at least the budget.
    assert bud.cell("t3", "md").value == 0.5 and bud.cell("t3", "md").note == "method at budget"
    assert bud.cell("t3", "md").bound == "<=" and "≤0.50x" in to_markdown(bud)
    assert dict(bud.summary)["Mean of ratios"]["md"].value == pytest.approx((2 + 3 + 0.5) / 3)
    assert any("N/A counted at the budget" in line for line in bud.footer)


def test_speedup_needs_a_budget_and_a_known_reference():
    thr = _thr({("t1", "dreamerv3"): Cell(1.0), ("t1", "md"): Cell(1.0)})
    with pytest.raises(UserError, match="budget"):
        speedup_table(thr, "dreamerv3", "budget", None)
    with pytest.raises(UserError, match="reference method 'v9'"):
        speedup_table(thr, "v9")


def test_render_marks_na_and_summary_in_each_format():
    t = _thr(
        {
            ("t1", "dreamerv3"): Cell(100.0, marker="underline"),
            ("t1", "md"): Cell(50.0, marker="bold"),
            ("t2", "dreamerv3"): Cell(10.0, std=2.0, marker="bold"),
            ("t2", "md"): Cell(status="na"),
        }
    )
    md = to_markdown(t)
    assert "| T1 | <u>100.0k</u> | **50.0k** |" in md
    assert "| T2 | **10.0k ± 2.0k** | N/A |" in md
    tex = to_latex(t)
    assert r"T1 & \underline{100.0k} & \textbf{50.0k} \\" in tex
    assert r"\textbf{10.0k $\pm$ 2.0k} & N/A \\" in tex
    assert r"\shortstack" not in tex and r"\textbf{Dreamer V3} & \textbf{Mind Dreamer}" in tex
    assert to_csv(t).splitlines() == [
        "task,method,mean,std,marker,note",
        "t1,dreamerv3,100.0,,underline,",
        "t1,md,50.0,,bold,",
        "t2,dreamerv3,10.0,2.0,bold,",
        "t2,md,N/A,,none,",
    ]


def test_return_at_interpolates_each_seed_and_bootstraps_the_seed_mean(make_tidy):
    # a: seeds 0 and 1 logged at 0, 10, 20; at 15 they read 15 (between 10 and 20) and 25 (between 20 and
    # 30) -> 20 +- 5; b has one seed, which stops at 10: at 15 it has no value; at 10 it reads 7.
    curves = make_tidy(
        {
            ("a", "t1", 0): ([0, 10, 20], [0, 10, 20]),
            ("a", "t1", 1): ([0, 10, 20], [0, 20, 30]),
            ("b", "t1", 0): ([0, 10], [0, 7]),
        }
    )
    spec = ThresholdSpec(reference="a", reps=500, seed=0)
    at15, at10 = return_at_tables(curves, (15.0, 10.0), spec)
    assert at15.key == "return_at_15" and at15.title == "Return at 15 env steps (mean +- std over seeds)"
    a15 = at15.cell("t1", "a")
    assert (a15.value, a15.std, a15.note) == (20.0, 5.0, "")
    # Resamples of the two seeds' values {15, 25}: means 15, 20 or 25, so the 95% interval is [15, 25].
    assert (a15.ci.low, a15.ci.high) == (15.0, 25.0)
    assert at15.cell("t1", "b").status == "missing"
    b10 = at10.cell("t1", "b")
    assert (b10.value, b10.std, b10.note, b10.ci) == (7.0, None, "1 seed", None)
    assert at10.cell("t1", "a").value == 15.0 and at10.cell("t1", "a").marker == "bold"


def test_max_of_sets_the_thresholds_while_speedups_divide_by_the_reference(make_tidy):
    # a is the reference (max 90), b the method whose maximum (100) sets the bar, c climbs 20 per 10k steps.
    steps = [0, 10_000, 20_000, 30_000, 40_000]
    curves = make_tidy(
        {
            ("a", "t1", 0): (steps, [0, 10, 20, 85, 90]),
            ("b", "t1", 0): (steps, [0, 50, 100, 100, 100]),
            ("c", "t1", 0): (steps, [0, 20, 40, 60, 80]),
        }
    )
    # The reference's own bar, 80% of 90 = 72: a at 30k, b at 20k, c at 40k.
    (own80,), own_max = threshold_tables(curves, ThresholdSpec(reference="a"), (80,))
    assert own_max == {"t1": 90.0}
    assert [own80.cell("t1", m).value for m in "abc"] == [30.0, 20.0, 40.0]
    # b's bar: 80% of 100 = 80 (a at 30 with 85, b at 20, c at 40 with 80); 90% = 90 (a at 40, c never).
    spec = ThresholdSpec(reference="a", max_of="b")
    (t90, t80), ref_max = threshold_tables(curves, spec, (90, 80))
    assert ref_max == {"t1": 100.0} and reference_maxima(curves, spec) == {"t1": 100.0}
    assert t80.title == "Env steps (k) to reach 80% of b's maximum return"
    assert [t90.cell("t1", m).value for m in "ab"] == [40.0, 20.0] and t90.cell("t1", "c").status == "na"
    s80 = speedup_table(t80, "a")
    assert s80.title.startswith("Speedup over a to reach 80%")
    assert (s80.cell("t1", "b").value, s80.cell("t1", "c").value) == (1.5, 0.75)  # 30/20 and 30/40
    assert s80.footer[0] == "Steps from the table 'Env steps (k) to reach 80% of b's maximum return'."
    with pytest.raises(UserError, match="--max-of method 'z' is not in the source"):
        threshold_tables(curves, ThresholdSpec(reference="a", max_of="z"), (80,))


def test_return_at_hits_reads_one_method_at_every_methods_hitting_step(make_tidy):
    steps = [0, 10_000, 20_000, 30_000]
    curves = make_tidy(
        {
            ("a", "t1", 0): (steps, [0, 50, 90, 100]),  # the reference: max 100, 90% = 90 reached at 20k
            ("b", "t1", 0): (steps, [0, 10, 40, 95]),  # reaches 90 at 30k
            ("c", "t1", 0): (steps, [0, 10, 20, 30]),  # never
            ("p", "t1", 0): (steps, [0, 100, 200, 300]),  # p's seed mean: 200 at 10k (its own hit), 300, 400
            ("p", "t1", 1): (steps, [0, 300, 400, 500]),
        }
    )
    spec = ThresholdSpec(reference="a", reps=500, seed=0)
    thresholds, _ = threshold_tables(curves, spec, (90,))
    (t,) = return_at_hits_tables(curves, thresholds, "p", spec)
    assert t.key == "at_hits_90"
    assert t.title == "p's return where each method reaches 90% (mean +- std over its seeds)"
    a, b, p = (t.cell("t1", m) for m in "abp")
    # p's two seeds at 20k read 200 and 400: mean 300 +- 100, and the resampled means lie in [200, 400].
    assert (a.value, a.std, a.note, a.ci.low, a.ci.high) == (300.0, 100.0, "at 20k", 200.0, 400.0)
    assert (b.value, b.std, b.note) == (400.0, 100.0, "at 30k")
    assert (p.value, p.note) == (200.0, "at 10k")
    assert t.cell("t1", "c").status == "na" and t.better is None
    with pytest.raises(UserError, match="--at-hits method 'z' has no learning curves"):
        return_at_hits_tables(curves, thresholds, "z", spec)
