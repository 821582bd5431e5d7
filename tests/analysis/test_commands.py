"""`md-bench tables` and `md-bench plots` end to end, through argparse (and md_bench.cli.main if present)."""

import argparse
import importlib
import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from md_bench.analysis.commands import parse_steps, register
from md_bench.errors import UserError


def run_cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="md-bench")
    register(parser.add_subparsers(required=True))
    args = parser.parse_args(argv)
    return args.func(args)


@pytest.fixture
def tree(tmp_path, make_run):
    """Two tasks; dreamerv3 climbs 1 point per 1k steps to 100, md_h15 twice as fast, 2 seeds each."""
    root = tmp_path / "runs"
    steps = list(range(0, 100_001, 10_000))
    for seed, offset in ((0, -1.0), (1, 1.0)):
        for task in ("walker_walk", "hopper_hop"):
            make_run(root, "dreamerv3", task, seed, steps, [min(100.0, s / 1000) + offset for s in steps])
            make_run(root, "md_h15", task, seed, steps, [min(100.0, s / 500) + offset for s in steps])
    make_run(root, "md_h15", "walker_walk", 2, steps[:3], [0, 1, 2], status="running", budget=100_000)
    return root


def test_parse_steps():
    assert parse_steps("1M") == 1e6 and parse_steps("500k") == 5e5 and parse_steps("2e4") == 2e4
    with pytest.raises(argparse.ArgumentTypeError, match="not a number of env steps"):
        parse_steps("lots")


@pytest.mark.parametrize("fmt,suffix", [("markdown", ".md"), ("latex", ".tex"), ("csv", ".csv")])
def test_tables_from_a_results_tree(tree, tmp_path, capsys, fmt, suffix):
    out = tmp_path / "tables"
    assert run_cli(["tables", str(tree), "--format", fmt, "--out", str(out), "--final-window", "0"]) == 0
    printed = capsys.readouterr().out
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(
        [
            f"{k}{suffix}"
            for k in (
                "performance",
                "threshold_90",
                "threshold_85",
                "threshold_80",
                "threshold_75",
                "speedup_90",
                "speedup_85",
                "speedup_80",
                "speedup_75",
            )
        ]
        + ["reference_max.csv"]
    )
    assert "partial runs excluded (pass --include-partial to include them)" in printed
    assert "| Walker Walk | **100.0 ± 1.0** | **100.0 ± 1.0** |" in printed  # 99 and 101; a tie: both bold
    # Thresholds from the seed-mean curves (mean = the noiseless line): M = 100; 90 -> 90k vs 45k -> grid 50k.
    # Resampling the two seeds (offsets -1 and +1): the mean curve of {0, 0} sits 1 below the line and
    # reaches 90 one grid point later (100k; 50k for md_h15 stays), of {1, 1} 1 above (90k, 50k).
    assert "| Walker Walk | <u>90.0k [90.0k, 100.0k]</u> | **50.0k [50.0k, 50.0k]** |" in printed
    assert "| **Ratio of mean steps** | 1.80x (2/2) [1.80x, 2.00x] |" in printed
    assert "Threshold X% = X/100 x Dreamer V3's maximum return per task" in printed
    assert (
        "Seeds per (method, task): Dreamer V3 2 on 2 of 2 tasks; Mind Dreamer 15 Horizon 2 on 2 of 2 tasks"
        in printed
    )


def test_tables_csv_numbers_and_include_partial(tree, tmp_path):
    out = tmp_path / "t"
    assert (
        run_cli(
            [
                "tables",
                str(tree),
                "--format",
                "csv",
                "--out",
                str(out),
                "--include-partial",
                "--hit",
                "per-seed",
                "--thresholds",
                "90",
            ]
        )
        == 0
    )
    thr = pd.read_csv(out / "threshold_90.csv", dtype=str, keep_default_na=False)
    row = thr[(thr.task == "walker_walk") & (thr.method == "md_h15")].iloc[0]
    # Seeds 0 and 1 reach 90 at 50k and 50k (45.5k and 44.5k on the line); the partial seed 2 never does.
    assert (row["mean"], row["std"], row["note"]) == ("50.0", "0.0", "2/3")
    assert not list(out.glob(".*.tmp"))  # atomic writes leave no temporary files


def test_tables_claims_on_the_paper(tmp_path, capsys):
    assert run_cli(["tables", "paper", "--claims", "--out", str(tmp_path)]) == 0
    text = (tmp_path / "claims.txt").read_text()
    assert "6 of 8 claims reproduced" in text
    assert text.count("MATCHES") == 6 and text.count("NOT REPRODUCED") == 2
    assert (
        "formula: ratio of mean steps, mean(Dreamer V3) / mean(Mind Dreamer 15 Horizon), over the 19 tasks "
        "both reach" in text
    )
    assert "6 of 8 claims reproduced" in capsys.readouterr().out


def test_bad_option_values_are_argparse_errors(tmp_path, capsys):
    for argv in (["--thresholds", "90,x"], ["--thresholds", "150"], ["--budget", "-5"]):
        with pytest.raises(SystemExit) as e:
            run_cli(["tables", "paper", "--out", str(tmp_path), *argv])
        assert e.value.code == 2
    assert "argument --budget: env steps must be > 0, got '-5'" in capsys.readouterr().err


def test_tables_user_errors(tmp_path, tree):
    with pytest.raises(UserError, match="no such file or directory"):
        run_cli(["tables", str(tmp_path / "missing"), "--out", str(tmp_path / "o")])
    with pytest.raises(UserError, match="threshold tables for 90, 85, 80, 75% only, not 70"):
        run_cli(["tables", "paper", "--thresholds", "70", "--out", str(tmp_path / "o")])
    with pytest.raises(UserError, match="--reference 'nope' is not a method of the sources"):
        run_cli(["tables", str(tree), "--reference", "nope", "--out", str(tmp_path / "o")])
    with pytest.raises(UserError, match="--max-of 'nope' is not a method of the sources"):
        run_cli(["tables", str(tree), "--max-of", "nope", "--out", str(tmp_path / "o")])
    with pytest.raises(UserError, match="--max-of: the paper's thresholds are relative to its DreamerV3"):
        run_cli(["tables", "paper", "--max-of", "dreamerv3", "--out", str(tmp_path / "o")])


def test_tables_at_hits_reads_one_method_where_each_reaches_the_threshold(tree, tmp_path, capsys):
    """--at-hits dreamerv3 (its shown name): its return, s/1000 -+ 1, where each method reaches 90."""
    out = tmp_path / "tables"
    argv = ["tables", str(tree), "--at-hits", "Dreamer V3", "--thresholds", "90", "--reps", "0"]
    assert run_cli([*argv, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert (out / "at_hits_90.md").is_file()
    # dreamerv3 reaches 90 at 90k (reads 90 there), md_h15 at 50k, where dreamerv3 reads 50 +- 1.
    assert "| Walker Walk | 90.0 ± 1.0 (at 90k) | 50.0 ± 1.0 (at 50k) |" in printed
    with pytest.raises(UserError, match="--at-hits 'nope' is not a method of the sources"):
        run_cli(["tables", str(tree), "--at-hits", "nope", "--out", str(tmp_path / "o")])
    with pytest.raises(UserError, match="--at-hits reads learning curves"):
        run_cli(["tables", "paper", "--at-hits", "dreamerv3", "--out", str(tmp_path / "o")])


def test_tables_and_plots_with_the_thresholds_of_another_method(tree, tmp_path, capsys):
    """--max-of md_h15 up to 70k: its maximum (100) sets the bar, not dreamerv3's (70); speedups stay."""
    out = tmp_path / "tables"
    argv = ["--max-of", "md_h15", "--max-steps", "70k"]
    assert run_cli(["tables", str(tree), *argv, "--thresholds", "60", "--reps", "0", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert (out / "reference_max.csv").read_text().splitlines() == [
        "task,md_h15_max",
        "hopper_hop,100",
        "walker_walk,100",
    ]
    # 60% of 100 = 60: dreamerv3 (s/1000 -+ 1) at 60k, md_h15 (s/500 -+ 1) at 30k -> 2.00x (with dreamerv3's
    # own bar, 60% of 70 = 42, it would be 50k and 30k -> 1.67x).
    assert "Env steps (k) to reach 60% of Mind Dreamer 15 Horizon's maximum return" in printed
    assert "| Walker Walk | <u>60.0k</u> | **30.0k** |" in printed
    assert "| Walker Walk | 2.00x |" in printed
    plots = tmp_path / "plots"
    assert run_cli(["plots", str(tree), *argv, "--reps", "20", "--out", str(plots)]) == 0
    printed = capsys.readouterr().out
    assert "final return / 1000 (the DMC maximum)" in printed
    agg = pd.read_csv(plots / "aggregates.csv")
    # DMC aggregates divide by 1000 whatever --max-of says (no method's own curve sets them): final return =
    # the 70k point, 70 (seed offsets -1, +1 cancel) -> 0.07.
    assert agg[(agg.method == "dreamerv3") & (agg.metric == "Mean")]["point"].item() == pytest.approx(0.07)


def test_tables_return_at_steps(tree, tmp_path, capsys):
    """--at: dreamerv3 reads s/1000 -+ 1 and md_h15 min(100, s/500) -+ 1 at env step s (95k between points)"""
    out = tmp_path / "tables"
    assert run_cli(["tables", str(tree), "--at", "50k,95k", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert {"return_at_50k.md", "return_at_95k.md"} <= {p.name for p in out.iterdir()}
    # Two seeds {49, 51}: resampled means 49, 50, 51, so the 95% interval is [49.0, 51.0].
    assert "| Walker Walk | <u>50.0 ± 1.0 [49.0, 51.0]</u> | **100.0 ± 1.0 [99.0, 101.0]** |" in printed
    assert "| Hopper Hop | <u>95.0 ± 1.0 [94.0, 96.0]</u> | **100.0 ± 1.0 [99.0, 101.0]** |" in printed
    with pytest.raises(UserError, match="--at reads learning curves"):
        run_cli(["tables", "paper", "--at", "50k", "--out", str(tmp_path / "o")])
    with pytest.raises(SystemExit):
        run_cli(["tables", str(tree), "--at", ",", "--out", str(tmp_path / "o")])


def test_plots_write_png_and_pdf(tree, tmp_path, capsys):
    out = tmp_path / "plots"
    assert run_cli(["plots", str(tree), "--out", str(out), "--reps", "20"]) == 0
    for stem in ("curves", "aggregates", "profiles", "improvement"):
        assert (out / f"{stem}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (out / f"{stem}.pdf").read_bytes()[:5] == b"%PDF-"
    agg = pd.read_csv(out / "aggregates.csv")
    iqm = agg[(agg.method == "dreamerv3") & (agg.metric == "Mean")].iloc[0]
    # Final returns over the last 10% (steps 90k, 100k): (89 + 99) / 2 and (91 + 101) / 2; mean 95 / 1000.
    assert iqm["point"] == pytest.approx(0.095)
    poi = pd.read_csv(out / "improvement.csv")
    assert list(poi[["x", "y"]].itertuples(index=False, name=None)) == [("md_h15", "dreamerv3")]
    printed = capsys.readouterr().out
    assert "| Dreamer V3 |" in printed and "Mind Dreamer 15 Horizon > Dreamer V3" in printed
    assert not list(out.glob(".*.tmp"))


def test_plots_with_a_norm_table_and_from_a_scores_file(tmp_path):
    records = [
        {
            "task": f"dmc_{t}",
            "method": m,
            "seed": s,
            "xs": list(range(0, 50_001, 5_000)),
            "ys": list(np.linspace(0, top, 11) + s),
        }
        for t in ("walker_walk", "cheetah_run")
        for m, top in (("dreamerv3", 500), ("md_h5", 700))
        for s in range(3)
    ]
    path = tmp_path / "scores.json"
    path.write_text(json.dumps(records))
    norm = tmp_path / "norm.csv"
    norm.write_text("task,min,max\nwalker_walk,0,1000\ncheetah_run,0,1000\n")
    out = tmp_path / "p"
    assert (
        run_cli(
            [
                "plots",
                str(path),
                "--out",
                str(out),
                "--reps",
                "10",
                "--norm-table",
                str(norm),
                "--band",
                "std",
            ]
        )
        == 0
    )
    agg = pd.read_csv(out / "aggregates.csv")
    # Last 10% of 50k steps: 45k and 50k -> (450 + 500) / 2 + mean seed offset 1 = 476 -> 0.476.
    assert agg[(agg.method == "dreamerv3") & (agg.metric == "Mean")]["point"].item() == pytest.approx(0.476)


def test_plots_refuse_the_paper(tmp_path):
    with pytest.raises(UserError, match="the paper ships tables, not learning curves"):
        run_cli(["plots", "paper", "--out", str(tmp_path)])


def test_through_the_md_bench_cli(tmp_path, capsys):
    try:
        cli = importlib.import_module("md_bench.cli")
    except ImportError:
        pytest.skip("md_bench/cli.py does not exist yet")
    if not hasattr(cli, "main"):
        pytest.skip("md_bench.cli has no main yet")
    assert cli.main(["tables", "paper", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "performance.md").is_file()


def test_no_heavy_or_forbidden_imports():
    code = (
        "import sys\n"
        "import md_bench.analysis.commands\n"
        "heavy = [m for m in ('pandas', 'matplotlib', 'rliable', 'scipy') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
        "import md_bench.analysis.reports, md_bench.analysis.plotting, md_bench.analysis.synthetic\n"
        "bad = [m for m in sys.modules\n"
        "       if m.split('.')[0] == 'torch' or m.startswith('md_bench.agents')]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
