"""The ``smoke`` budget end to end: sweep, references, tables and figures (about a minute on 2 cores)."""

import matplotlib.image
import pandas as pd

from md_bench import agents
from md_bench.cli import main
from md_bench.study.hitting import HITTING_COLUMNS
from md_bench.study.report import SUMMARY_CSV_COLUMNS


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
            "--runs", str(runs), "--out", str(out), "--boot", "200"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert f"sweep: {2 * len(algos)}/{2 * len(algos)} done" in printed
    assert f"outputs to {out}" in printed

    hits = pd.read_csv(out / "hitting_times.csv")
    assert list(hits.columns) == list(HITTING_COLUMNS)
    assert set(hits["algo"]) == {*algos, "expert", "random"}
    assert len(hits) == (len(algos) + 2) * 2 * 2  # policies x seeds x rings
    assert (hits["budget"] == 1000).all()
    assert (hits.loc[hits["censored"], "steps"] == 1000).all()
    assert (hits.loc[~hits["censored"], "steps"] == hits.loc[~hits["censored"], "first_hit_step"]).all()
    expert = hits[hits["algo"] == "expert"]
    assert not expert["censored"].any()

    summary = pd.read_csv(out / "summary.csv")
    assert list(summary.columns) == list(SUMMARY_CSV_COLUMNS)
    steps = summary[summary["kind"] == "hitting_time"]
    assert len(steps) == (len(algos) + 2) * 2
    assert (steps["median_ci_low"] <= steps["median"]).all()
    assert (steps["median"] <= steps["median_ci_high"]).all()
    ratios = summary[summary["kind"] == "ratio"]
    assert list(ratios["algo"]) == (["dreamerv3/md", "dreamerv3/md"] if "md" in algos else [])

    text = (out / "summary.md").read_text()
    assert "count as the budget (1,000 env steps)" in text
    assert "| policy | ring | runs | reached | censored (= budget) | median |" in text
    assert "| scripted expert | 2 | 2 | 2 | 0 |" in text
    assert "| uniform random actions | 3 | 2 | 0 | 2 | >= 1,000 |" in text
    for name in ("starts.png", "curves.png"):
        image = matplotlib.image.imread(out / name)
        assert image.ndim == 3 and min(image.shape[:2]) > 200

    # the same command again trains nothing: every run is done, the outputs are rewritten
    assert main(argv) == 0
    assert f"{2 * len(algos)} runs: {2 * len(algos)} done (skipped)" in capsys.readouterr().out


def test_analyse_only_without_runs_writes_tables_of_references(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["study", "three-ring", "--budget", "smoke", "--algos", "dreamerv3", "--seeds", "1",
                 "--runs", str(tmp_path / "runs"), "--out", str(out), "--boot", "50", "--analyse-only"]) == 0
    assert "left out (not done): dreamerv3/seed_0 (missing)" in capsys.readouterr().out
    hits = pd.read_csv(out / "hitting_times.csv")
    assert set(hits["algo"]) == {"expert", "random"}
    text = (out / "summary.md").read_text()
    assert "Runs not in these tables (not done): dreamerv3/seed_0 (missing)" in text
    assert "No ratio" in text
