"""The ``smoke`` budget end to end: sweep, references, tables and figures (about a minute on 2 cores), and
``--analyse-only`` on the files git keeps of the runs rebuilding the same CSVs byte for byte."""

import matplotlib.image
import pandas as pd

from md_bench import agents
from md_bench.cli import main
from md_bench.study.diagnostics import DIAGNOSTIC_COLUMNS
from md_bench.study.hitting import HITTING_COLUMNS
from md_bench.study.ladder import LADDER_FILES
from md_bench.study.report import DIFFICULTY_COLUMNS, SUMMARY_CSV_COLUMNS
from tests.study.committed import copy_committed


def _has(algo):
    try:
        agents.get(algo)
        return True
    except Exception:
        return False


def test_smoke_budget_end_to_end(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    algos = ["md", "dreamerv3"] if _has("md") else ["dreamerv3"]
    runs, out = tmp_path / "runs", tmp_path / "out"
    argv = ["study", "three-ring", "--budget", "smoke", "--algos", ",".join(algos), "--seeds", "2",
            "--runs", str(runs), "--out", str(out), "--boot", "200", "--jobs", "1"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert f"sweep: {len(algos)}/{len(algos)} done" in printed  # one sweep per seed: md and dreamerv3
    assert f"outputs to {out}" in printed
    level = out / "hard"  # the default difficulty, today's env

    hits = pd.read_csv(level / "hitting_times.csv")
    assert list(hits.columns) == list(HITTING_COLUMNS)
    assert set(hits["algo"]) == {*algos, "expert", "random"}
    assert len(hits) == (len(algos) + 2) * 2 * 2  # policies x seeds x rings
    assert (hits["budget"] == 1000).all()
    assert (hits.loc[hits["censored"], "steps"] == 1000).all()
    assert (hits.loc[~hits["censored"], "steps"] == hits.loc[~hits["censored"], "first_hit_step"]).all()
    expert = hits[hits["algo"] == "expert"]
    assert not expert["censored"].any()

    summary = pd.read_csv(level / "summary.csv")
    assert list(summary.columns) == list(SUMMARY_CSV_COLUMNS)
    steps = summary[summary["kind"] == "hitting_time"]
    assert len(steps) == (len(algos) + 2) * 2
    assert (steps["median_ci_low"] <= steps["median"]).all()
    assert (steps["median"] <= steps["median_ci_high"]).all()
    ratios = summary[summary["kind"] == "ratio"]
    assert list(ratios["algo"]) == (["dreamerv3/md", "dreamerv3/md"] if "md" in algos else [])

    text = (level / "summary.md").read_text()
    assert "count as the budget (1,000 env steps)" in text
    assert "| policy | ring | runs | reached | censored (= budget) | median |" in text
    assert "| scripted expert | 2 | 2 | 2 | 0 |" in text
    assert "| uniform random actions | 3 | 2 | 0 | 2 | >= 1,000 |" in text
    diagnostics = pd.read_csv(level / "diagnostics.csv")
    assert list(diagnostics.columns) == list(DIAGNOSTIC_COLUMNS) and len(diagnostics) == 2 * len(algos)
    landscape = pd.read_csv(level / "landscape.csv")
    assert set(landscape["map"]) >= {"V"} and set(landscape["seed"]) == {0, 1}
    for name in ("starts.png", "curves.png", "landscape.png"):
        image = matplotlib.image.imread(level / name)
        assert image.ndim == 3 and min(image.shape[:2]) > 200
    over = pd.read_csv(out / "summary.csv")  # one row per (difficulty, policy)
    assert list(over.columns) == list(DIFFICULTY_COLUMNS)
    assert list(zip(over["difficulty"], over["algo"], strict=True)) == [
        ("hard", algo) for algo in [*algos, "expert", "random"]]
    image = matplotlib.image.imread(out / "hitting_vs_difficulty.png")
    assert image.ndim == 3 and min(image.shape[:2]) > 200

    first = {p: p.read_bytes() for p in out.rglob("*.csv")}  # landscapes computed from the checkpoints

    # the same command again trains nothing: every run is done, the outputs are rewritten
    assert main(argv) == 0
    assert "to start" not in capsys.readouterr().out
    assert {p: p.read_bytes() for p in out.rglob("*.csv")} == first

    # a fresh clone: the small files alone, no checkpoint, rebuild every CSV byte for byte
    clone_runs, clone_out = tmp_path / "clone_runs", tmp_path / "clone_out"
    copy_committed(runs, clone_runs)
    assert main([*argv[:argv.index("--runs")], "--runs", str(clone_runs), "--out", str(clone_out),
                 "--boot", "200", "--analyse-only"]) == 0
    assert "to start" not in capsys.readouterr().out
    csvs = sorted(p.relative_to(out) for p in out.rglob("*.csv"))
    # hard/{hitting_times,summary,diagnostics,landscape,ladder*}.csv and summary.csv
    assert sorted(p.name for p in csvs) == sorted(
        [*(f"{n}.csv" for n in ("hitting_times", "summary", "diagnostics", "landscape")), *LADDER_FILES,
         "summary.csv"])
    def tables(path):  # the precondition and ladder rows of a summary.md
        return [line for line in path.read_text().splitlines() if line.startswith(("| md", "| dreamerv3"))]

    summary = (out / "hard" / "summary.md").read_text()
    assert "## The precondition at each run's final checkpoint" in summary  # from precondition.json
    assert ("## The oracle ladder (paired by seed)" in summary) == ("md" in algos)  # needs two arms
    if "md" in algos:  # the ladder's result leads both summaries; first hitting times follow as secondary
        for text in (summary, (out / "summary.md").read_text()):
            result, secondary = "## Result: the oracle ladder", "## Secondary: first hitting times"
            assert text.index(result) < text.index(secondary)
            assert "| hard | md | 2 |" in text and "runs pass every check" in text
    assert tables(out / "hard" / "summary.md") == tables(clone_out / "hard" / "summary.md")
    for name in csvs:
        assert (clone_out / name).read_bytes() == (out / name).read_bytes(), name


def test_analyse_only_without_runs_writes_nothing(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["study", "three-ring", "--budget", "smoke", "--algos", "dreamerv3", "--seeds", "1",
                 "--runs", str(tmp_path / "runs"), "--out", str(out), "--boot", "50", "--analyse-only"]) == 0
    assert "difficulty hard: no done runs, so its tables are not written" in capsys.readouterr().out
    assert not out.exists()  # committed tables of a level are never replaced by reference-only ones
