"""md-bench guards: each run's guards by hand, the mean over seeds, partial and non-MD runs left out."""

import json

import numpy as np
import pytest

from md_bench.analysis.guard_table import guard_markdown, guard_rows, guard_summary
from md_bench.cli import main
from tests.analysis.conftest import write_run


def _md_run(root, algo, seed, gen, imagined, psi_gen, psi_rep, status="done", extra=None):
    run = write_run(root, algo, "cup_catch", seed, [5000, 10000], [100.0, 300.0 + seed], status=status)
    rows = [{"md/cycle_err_generated": g, "md/cycle_err_imagined": i, "md/psi_generated": p,
             "md/psi_replay": q, "md/cycle_kl": 2.0, **(extra or {})}
            for g, i, p, q in zip(gen, imagined, psi_gen, psi_rep, strict=True)]
    torn = '{"torn' if status != "done" else ""  # a run being written may end in half a row
    (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows) + torn)
    return run


def test_rows_by_hand_then_the_mean_over_seeds(tmp_path):
    early = [100.0] * 30  # outside the last 10 logged rows: ignored
    _md_run(tmp_path, "md", 0, early + [3.0] * 5 + [1.0] * 5, [1.0] * 40, [2.0] * 40, [1.0] * 40)
    _md_run(tmp_path, "md", 1, [2.0] * 10, [1.0] * 10, [6.0] * 10, [2.0] * 10,
            extra={"guard/ruf_gap_share": 0.9})
    _md_run(tmp_path, "md", 2, [1.0] * 10, [1.0] * 10, [1.0] * 10, [1.0] * 10, status="running")  # partial
    plain = write_run(tmp_path, "dreamerv3", "cup_catch", 0, [5000], [10.0])  # no MD metrics
    (plain / "metrics.jsonl").write_text(json.dumps({"loss/actor": 1.0}) + "\n")
    rows = guard_rows([tmp_path])
    assert list(rows["seed"]) == [0, 1] and set(rows["algo"]) == {"md"}
    assert rows.loc[0, "cycle_err_ratio"] == 2.0  # median of five 3.0 and five 1.0
    assert rows.loc[1, "cycle_err_ratio"] == 2.0 and rows.loc[1, "psi_ratio"] == 3.0
    assert np.isnan(rows.loc[0, "ruf_gap_share"]) and rows.loc[1, "ruf_gap_share"] == 0.9
    assert list(rows["eval_return"]) == [300.0, 301.0]  # the last evaluation
    summary = guard_summary(rows, n_boot=500)
    (row,) = summary.to_dict("records")
    assert row["seeds"] == 2 and row["psi_ratio"] == 2.5  # mean of 2 and 3
    assert row["psi_ratio_low"] == 2.0 and row["psi_ratio_high"] == 3.0  # two seeds: their spread
    assert row["ruf_gap_share_n"] == 1 and np.isnan(row["ruf_gap_share_low"])  # one value: no interval
    text = guard_markdown(summary, rows, 500)
    assert "| cup_catch | Mind Dreamer | 2 | 2 [2, 2] | 2.5 [2, 3] |" in text and "0.023" in text


def test_the_command_writes_its_files_and_refuses_bad_input(tmp_path, capsys):
    _md_run(tmp_path / "runs", "md_guarded", 0, [0.5] * 10, [1.0] * 10, [1.0] * 10, [1.0] * 10)
    runs = str(tmp_path / "runs")
    assert main(["guards", runs, "--out", str(tmp_path / "out"), "--tasks", "cup_catch"]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith((tmp_path / "out" / "guards.md").read_text())  # the file, then what was written
    assert "| cup_catch | md_guarded | 0 | 10000 | 0.5 | 1 | 2 | - | 300 |" in printed
    assert {p.name for p in (tmp_path / "out").iterdir()} == {"guards.md", "guards.csv", "guards_runs.csv"}
    assert main(["guards", str(tmp_path / "missing")]) == 2
    assert "not a directory of run directories" in capsys.readouterr().err
    assert main(["guards", runs, "--tasks", "finger_spin", "--out", str(tmp_path / "o")]) == 2
    assert "no finished Mind Dreamer runs" in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:
        main(["guards", str(tmp_path / "runs"), "--tasks", "cupcatch"])
    assert stop.value.code == 2


def test_a_torn_row_in_a_finished_run_is_one_line_naming_the_file(tmp_path, capsys):
    run = _md_run(tmp_path, "md", 0, [2.0] * 10, [1.0] * 10, [1.0] * 10, [1.0] * 10)
    with (run / "metrics.jsonl").open("a") as handle:
        handle.write('{"md/cycle_err_generated": 9')  # cut by a kill or a bad copy, though the run is done
    assert main(["guards", str(tmp_path), "--out", str(tmp_path / "out")]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "metrics.jsonl" in line and "cut short" in line and "restore the file" in line
