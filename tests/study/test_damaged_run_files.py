"""``study --analyse-only`` treats a damaged run as ``md-bench status`` does: exit 2, one line naming it.

A torn row is damage in a done run; in a run still going (or killed) it is the row being written, left out.
"""

import json

import pytest

from md_bench.cli import main
from md_bench.errors import DamagedFile
from md_bench.study.rundata import read_run

EPISODE = {"step": 500, "return": 1.0, "length": 500, "ring_max": 1, "ring2_step": None, "ring3_step": None}


def _run(tmp_path, status="done"):
    runs = tmp_path / "runs"
    run = runs / "three-ring" / "dreamerv3" / "three_ring" / "seed_0"  # where the smoke study looks for it
    run.mkdir(parents=True)
    meta = {"algo": "dreamerv3", "task": "three_ring", "suite": "three-ring", "seed": 0, "status": status,
            "budget": 1000, "env_steps": 1000 if status == "done" else 500}
    (run / "run.json").write_text(json.dumps(meta))
    (run / "eval.csv").write_text("step,return,episodes,std,seed\n1000,2.5,1,0,7\n")
    rows = [json.dumps({**EPISODE, "step": s}) for s in (500, 1000)]
    (run / "episodes.jsonl").write_text("\n".join(rows) + "\n" + rows[1][: len(rows[1]) // 2])  # torn last
    return runs, run


def _study(runs, out):
    return main(["study", "three-ring", "--budget", "smoke", "--algos", "dreamerv3", "--seeds", "1",
                 "--runs", str(runs), "--out", str(out), "--boot", "50", "--analyse-only"])


def _err_lines(capsys):
    return capsys.readouterr().err.strip().splitlines()


def test_a_damaged_run_json_is_exit_2_in_study_as_in_status(tmp_path, capsys):
    runs, run = _run(tmp_path)
    (run / "run.json").write_text('{"algo": "dreamerv3", "status": "do')  # truncated
    assert main(["status", str(runs)]) == 2
    status = _err_lines(capsys)
    assert _study(runs, tmp_path / "out") == 2
    study = _err_lines(capsys)
    assert study == status and len(study) == 1, (study, status)
    assert study[0].startswith(f"md-bench: error: {run / 'run.json'}: not readable JSON ("), study
    assert not (tmp_path / "out").exists(), "no table leaves the damaged run out as '(missing)'"


def test_logs_without_run_json_are_exit_2_in_study_as_in_status(tmp_path, capsys):
    runs, run = _run(tmp_path)
    (run / "run.json").unlink()
    assert main(["status", str(runs)]) == 2
    status = _err_lines(capsys)
    assert _study(runs, tmp_path / "out") == 2
    study = _err_lines(capsys)
    assert study == status and len(study) == 1, (study, status)
    assert study[0].startswith(f"md-bench: error: {run / 'run.json'}: missing, but the directory holds "
                               "eval.csv,"), study


def test_a_torn_last_row_of_a_done_run_is_one_line(tmp_path, capsys):
    runs, run = _run(tmp_path)
    assert _study(runs, tmp_path / "out") == 2
    [line] = _err_lines(capsys)
    assert line == (f"md-bench: error: {run / 'episodes.jsonl'}: line 3 is cut short (no newline after it), "
                    "though the run is done; restore the file")


def test_a_torn_last_row_of_a_running_run_is_left_out(tmp_path):
    _, run = _run(tmp_path, status="running")
    data = read_run("dreamerv3", 0, run, 1000)
    assert list(data.episodes["step"]) == [500, 1000] and list(data.evals["step"]) == [1000]
    (run / "episodes.jsonl").write_text("{not json}\n")  # a whole line that is not JSON: damage, in any run
    with pytest.raises(DamagedFile, match="episodes.jsonl: line 1 is not JSON"):
        read_run("dreamerv3", 0, run, 1000)


def test_a_torn_metrics_row_of_a_done_run_is_one_line_in_the_diagnostics(tmp_path):
    from md_bench.study.diagnostics import run_diagnostics
    from md_envs.three_ring.geometry import RingGeometry

    _, run = _run(tmp_path)
    (run / "episodes.jsonl").write_text(json.dumps(EPISODE) + "\n")
    (run / "metrics.jsonl").write_text(json.dumps({"step": 900, "updates": 5}) + "\n" + '{"step": 10')
    data = read_run("dreamerv3", 0, run, 1000)
    with pytest.raises(DamagedFile, match="metrics.jsonl: line 2 is cut short"):
        run_diagnostics(data, RingGeometry())


def test_tables_and_plots_refuse_a_done_run_whose_eval_csv_ends_in_a_cut_row(tmp_path):
    from md_bench.analysis.rundirs import load_results_tree
    from md_bench.errors import UserError

    runs, run = _run(tmp_path)
    (run / "eval.csv").write_text("step,return,episodes,std,seed\n500,1.5,1,0,7\n1000,2.")  # 2.5, cut
    with pytest.raises(UserError, match="eval.csv: line 3 is cut short"):
        load_results_tree(runs)  # before: read as a return of 2.0 at step 1000
    meta = json.loads((run / "run.json").read_text())
    (run / "run.json").write_text(json.dumps({**meta, "status": "running"}))
    data, *_ = load_results_tree(runs, include_partial=True)  # a run still writing: the cut row left out
    assert list(data["step"]) == [500]
