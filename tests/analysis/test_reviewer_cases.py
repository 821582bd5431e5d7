"""The cases a reviewer found with published curves the project had never seen (issue 28), each by number.

Step-0 hits (a reference that hits at 0 as well), grids that must not move with what else is loaded,
footers that say what each source's points are and which code made the runs, thresholds that favour no
method, bounds printed as bounds, and one method -> colour map across commands.
"""

import argparse
import json

import numpy as np
import pandas as pd
import pytest

from md_bench.analysis.commands import register
from md_bench.analysis.palette import DREAMERV3, MD, method_colours
from md_bench.analysis.render import to_latex, to_markdown
from md_bench.analysis.sources import load_sources
from md_bench.analysis.speedup import speedup_table
from md_bench.analysis.stats import BEST, ThresholdSpec
from md_bench.analysis.tables import Cell, Table, threshold_tables


def run_cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="md-bench")
    register(parser.add_subparsers(required=True))
    args = parser.parse_args(argv)
    return args.func(args)


def _csv(path, rows: dict[tuple[str, str, int], tuple[list[float], list[float]]]):
    frames = [
        pd.DataFrame({"algo": a, "task": t, "seed": s, "step": x, "return": y})
        for (a, t, s), (x, y) in rows.items()
    ]
    pd.concat(frames).to_csv(path, index=False)
    return path


STEPS = [0.0, 20e3, 40e3, 60e3, 80e3, 100e3]


def _step0_source(tmp_path):
    """dreamerv3 climbs to 100 at 100k; curl is at 95 from step 0 (hits 90% of 100 at its first point)."""
    rows = {}
    for seed, off in ((0, -1.0), (1, 1.0)):
        rows[("dreamerv3", "walker_walk", seed)] = (STEPS, [s / 1000 + off for s in STEPS])
        rows[("curl", "walker_walk", seed)] = (STEPS, [95.0 + off] * len(STEPS))
        rows[("sac", "walker_walk", seed)] = (STEPS, [s / 2000 + off for s in STEPS])
    return _csv(tmp_path / "c.csv", rows)


@pytest.mark.parametrize("choice", [["--reference", "curl"], ["--max-of", "curl"], []])
def test_a_hit_at_step_0_is_a_hit_never_a_crash_nor_0x(tmp_path, capsys, choice):
    """Issue: --reference curl / --max-of curl raised ZeroDivisionError; a reference at 0 printed 0.00x."""
    src = _step0_source(tmp_path)
    out = tmp_path / "t"
    assert (
        run_cli(["tables", str(src), "--thresholds", "90", "--reps", "50", "--out", str(out), *choice]) == 0
    )
    printed = capsys.readouterr().out
    speedup = (out / "speedup_90.md").read_text()
    threshold = (out / "threshold_90.md").read_text()
    assert "0.0k" in threshold  # curl's hit at step 0 is printed as a hit
    assert "0.00x" not in speedup  # never "0.00x": that means "never reaches" in the docs
    assert "- (hit at 0)" in speedup
    assert "a hit at step 0 is a hit" in threshold
    assert "Traceback" not in printed


def test_a_reference_that_hits_at_step_0_leaves_the_averages():
    thr = Table(
        "threshold_90",
        "t",
        ["t1", "t2"],
        ["ref", "m"],
        {
            ("t1", "ref"): Cell(0.0),
            ("t1", "m"): Cell(20.0),
            ("t2", "ref"): Cell(60.0),
            ("t2", "m"): Cell(30.0),
        },
    )
    table = speedup_table(thr, "ref")
    assert table.cell("t1", "m").status == "undefined" and table.cell("t1", "m").note == "hit at 0"
    rows = dict(table.summary)
    assert rows["Mean of ratios"]["m"].value == 2.0 and rows["Mean of ratios"]["m"].note == "1/2"
    assert "| T1 | - (hit at 0) |" in to_markdown(table)


def _binned_dreamer(tmp_path):
    """A per-episode scores file (irregular steps): binned into 10k windows, its own 10k grid."""
    rng = np.random.default_rng(0)
    records = []
    for seed in range(3):
        xs = np.sort(rng.choice(np.arange(1, 200_000), 120, replace=False)).astype(float)
        ys = np.minimum(1000.0, xs / 150 + rng.normal(0, 20, xs.size))
        records.append(
            {
                "task": "dmc_walker_walk",
                "method": "dreamerv3",
                "seed": seed,
                "xs": xs.tolist(),
                "ys": ys.tolist(),
            }
        )
    path = tmp_path / "dv3.json"
    path.write_text(json.dumps(records))
    return path


def test_a_third_source_leaves_the_reference_numbers_unchanged(tmp_path):
    """Issue: the pooled grid moved DreamerV3's 90% step when 20k-spaced baselines came in (10k -> 20k)."""
    dv3 = _binned_dreamer(tmp_path)
    steps51 = [20e3 * k for k in range(11)]  # 0 .. 200k every 20k
    steps50 = steps51[:-1]
    # Five seeds each: their 20k gaps outnumber the reference's 10k ones: a pooled median grid would be 20k.
    b = _csv(
        tmp_path / "b.csv",
        {("drqv2", "walker_walk", s): (steps51, [x / 300 for x in steps51]) for s in range(5)},
    )
    c = _csv(
        tmp_path / "c.csv",
        {("curl", "walker_walk", s): (steps50, [x / 400 for x in steps50]) for s in range(5)},
    )
    spec = ThresholdSpec(reps=200, seed=3)

    def reference_cells(specs):
        curves = load_sources([str(p) for p in specs]).curves
        tables, ref_max = threshold_tables(curves, spec, (90, 75))
        return [
            (t.cell("walker_walk", "dreamerv3").value, t.cell("walker_walk", "dreamerv3").ci) for t in tables
        ], (
            ref_max,
            tables,
        )

    alone, (max_alone, _) = reference_cells([dv3])
    with_both, (max_both, tables) = reference_cells([dv3, b, c])
    assert alone == with_both and max_alone == max_both
    grid = tables[0].footer[1]
    assert "Dreamer V3 10k; CURL 20k; DrQ-v2 20k;" in grid


def test_footers_describe_each_source_by_what_its_file_shows(tmp_path, make_run, make_scores):
    per_episode = _binned_dreamer(tmp_path)
    fixed = make_scores(
        tmp_path / "fixed.json",
        [{"task": "dmc_walker_walk", "method": "drqv2", "seed": 0, "xs": STEPS, "ys": [1.0] * len(STEPS)}],
    )
    csv = _csv(tmp_path / "t.csv", {("x", "walker_walk", 0): ([10e3, 20e3, 30e3], [1, 2, 3])})
    tree = tmp_path / "runs"
    run = make_run(tree, "md_h15", "walker_walk", 0, [5e3, 10e3, 15e3], [1, 2, 3])
    meta = json.loads((run / "run.json").read_text())
    meta["code"] = {"commit": "0123456789abcdef", "dirty": True, "version": "0.1.0"}
    meta["resumes"] = [
        {
            "time": "2026-01-01T00:00:00Z",
            "env_step": 10000,
            "code": {"commit": "fedcba9876543210", "dirty": False, "version": "0.1.0"},
        }
    ]
    (run / "run.json").write_text(json.dumps(meta))
    make_run(tree, "md_h15", "walker_walk", 1, [5e3, 10e3, 15e3], [1, 2, 3])  # an older run.json: no code
    src = load_sources([str(per_episode), str(fixed), str(csv), str(tree)], curve="eval")
    text = "\n".join(n for n in src.notes if n.startswith("Curves: "))
    assert (
        "dv3.json: DreamerV3 scores file (training episodes, as that format holds), irregular points" in text
    )
    assert "one per episode; binned into 10k-env-step windows" in text
    assert (
        "fixed.json: DreamerV3 scores file (training episodes, as that format holds), fixed-interval points, "
        "one every 20k env steps from 0 as given (not binned" in text
    )
    assert "t.csv: the returns as given, fixed-interval points, one every 10k env steps from 10k" in text
    assert (
        "eval.csv (evaluation episodes, mode policy) of each run (--curve eval), fixed-interval points, one "
        "every 5k env steps from 5k" in text
    )
    # Code versions: the run that records one, the one that does not, and the resume with its own code.
    assert "code: commit 0123456789 (dirty) (1 run), unrecorded on 1 run" in text
    assert "resumed: dmc/md_h15/walker_walk/seed_0 at env step 10,000 (commit fedcba9876)" in text
    assert src.binned == {"dreamerv3": 10_000.0}  # only the per-episode source is binned (drawn at centres)


def test_code_versions_reach_every_table_footer(tmp_path, make_run, capsys):
    tree = tmp_path / "runs"
    for algo in ("dreamerv3", "md_h15"):
        run = make_run(tree, algo, "walker_walk", 0, [0, 10e3, 20e3], [0, 50, 100])
        meta = json.loads((run / "run.json").read_text())
        meta["code"] = {"commit": None, "dirty": None, "version": "0.3.1"}
        (run / "run.json").write_text(json.dumps(meta))
    out = tmp_path / "t"
    assert run_cli(["tables", str(tree), "--thresholds", "90", "--reps", "0", "--out", str(out)]) == 0
    capsys.readouterr()
    for name in ("performance.md", "threshold_90.md", "speedup_90.md"):
        assert "code: version 0.3.1 (2 runs); no resume recorded" in (out / name).read_text(), name


def test_censored_ratios_are_printed_as_bounds():
    thr = Table(
        "threshold_90",
        "t",
        ["t1", "t2", "t3"],
        ["ref", "m"],
        {
            ("t1", "ref"): Cell(40.0),
            ("t1", "m"): Cell(status="na"),
            ("t2", "ref"): Cell(status="na"),
            ("t2", "m"): Cell(25.0),
            ("t3", "ref"): Cell(status="na"),
            ("t3", "m"): Cell(status="na"),
        },
    )
    table = speedup_table(thr, "ref", "budget", {"t1": 50.0, "t2": 50.0, "t3": 50.0})
    md, tex = to_markdown(table), to_latex(table)
    assert "| T1 | ≤0.80x (method at budget) |" in md  # 40 / at least 50
    assert "| T2 | ≥2.00x (reference at budget) |" in md  # at least 50 / 25
    assert "| T3 | - (both at budget) |" in md
    assert r"$\leq$0.80x" in tex and r"$\geq$2.00x" in tex
    mean = dict(table.summary)["Mean of ratios"]["m"]
    assert mean.bound == "" and "bounds both ways" in mean.note  # one <= and one >=: neither a bound


@pytest.mark.parametrize(
    ("max_of", "score", "title", "named"),
    [
        (
            BEST,
            None,
            "the best method's maximum return",
            "the best method's maximum return per task (--max-of best",
        ),
        (None, 100.0, "a fixed score of 100", "a fixed score of 100 on every task (--max-of 100; symmetric)"),
        (None, None, "Dreamer V3's maximum return", "not symmetric: it favours Dreamer V3"),
    ],
)
def test_threshold_base_is_named_in_title_and_footer(make_tidy, max_of, score, title, named):
    steps = [0, 10, 20, 30, 40]
    curves = make_tidy(
        {
            ("dreamerv3", "walker_walk", 0): (steps, [0, 20, 40, 60, 80]),
            ("md_h15", "walker_walk", 0): (steps, [0, 50, 100, 100, 100]),
        }
    )
    (t90,), ref_max = threshold_tables(curves, ThresholdSpec(max_of=max_of, score=score), (90,))
    assert title in t90.title and named in t90.footer[0]
    # dreamerv3's maximum is its last point: against its own maximum it reaches 90% by construction.
    at_last = any(
        "Maximum at the last logged point" in line and "Dreamer V3 on Walker Walk" in line
        for line in t90.footer
    )
    assert at_last == (max_of is None and score is None)
    expected = {BEST: 100.0, None: score or 80.0}[max_of]
    assert ref_max == {"walker_walk": expected}


def test_colours_are_stable_across_two_commands(tmp_path, monkeypatch, capsys):
    """The same method has the same colour in two plots calls with different companions; reserved colours."""
    import md_bench.analysis.plotting as plotting

    seen: list[dict[str, str]] = []

    def keep(fig, out_dir, stem):
        if stem == "curves":
            ax = fig.axes[0]
            seen.append(
                {
                    line.get_label(): line.get_color()
                    for line in ax.get_lines()
                    if not line.get_label().startswith("_")
                }
            )
        plotting.plt.close(fig)
        return []

    monkeypatch.setattr(plotting, "save_figure", keep)
    a = _csv(
        tmp_path / "a.csv",
        {
            (m, "walker_walk", s): (STEPS, [x / k + s for x in STEPS])
            for m, k in (("dreamerv3", 100), ("drqv2", 200), ("md_h15", 90))
            for s in (0, 1)
        },
    )
    b = _csv(
        tmp_path / "b.csv",
        {
            (m, "walker_walk", s): (STEPS, [x / k + s for x in STEPS])
            for m, k in (("curl", 300), ("drqv2", 200))
            for s in (0, 1)
        },
    )
    for src in (a, b):
        assert (
            run_cli(["plots", str(src), "--reps", "10", "--max-of", "best", "--out", str(tmp_path / "p")])
            == 0
        )
    capsys.readouterr()
    first, second = seen
    assert first["DrQ-v2 (2 seeds)"] == second["DrQ-v2 (2 seeds)"]
    assert first["Dreamer V3 (2 seeds)"] == DREAMERV3 and first["Mind Dreamer 15 Horizon (2 seeds)"] == MD
    assert not any(".csv" in label for labels in seen for label in labels)  # display names, not file names
    many = method_colours([f"method_{i}" for i in range(9)])
    assert len(set(many.values())) == 9 and not {DREAMERV3, MD} & set(many.values())


def test_one_return_has_one_interval_in_every_table(make_tidy):
    """Issue: the same published return got two different intervals in return_at_30k and at_hits_90."""
    from md_bench.analysis.tables import return_at_hits_tables, return_at_tables

    steps = [10e3, 20e3, 30e3, 40e3]
    rows = {("pub", "walker_walk", s): (steps, [10 * s + x / 1e3 for x in steps]) for s in range(5)}
    rows.update({("md_h15", "walker_walk", s): (steps, [x / 1e3 * 3 for x in steps]) for s in range(3)})
    curves = make_tidy(rows)
    spec = ThresholdSpec(reference="md_h15", reps=300)
    thresholds, _ = threshold_tables(curves, spec, (90,))
    (at_hits,) = return_at_hits_tables(curves, thresholds, "pub", spec)
    step = at_hits.cell("walker_walk", "md_h15").note  # "at 40k"
    (at,) = return_at_tables(curves, (float(step.split()[1][:-1]) * 1e3,), spec)
    assert at.cell("walker_walk", "pub").ci == at_hits.cell("walker_walk", "md_h15").ci
    assert at.cell("walker_walk", "pub").ci is not None


def test_improvement_bars_stay_within_0_and_1():
    from md_bench.analysis.plotting import plot_improvement

    fig = plot_improvement({"md,dreamerv3": np.array([0.98])}, {"md,dreamerv3": np.array([[0.9], [1.0]])})
    ax = fig.axes[0]
    assert ax.get_xlim() == (0.0, 1.0)
    assert all(p.get_x() >= 0 and p.get_x() + p.get_width() <= 1.0 for p in ax.patches if p.get_width())
    assert ax.get_xlabel().startswith("P(X > Y)")
