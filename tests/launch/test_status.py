"""``md-bench status``: one row per run with steps, last eval return and state, and the totals."""

import json
import os
import socket

import pytest

from md_bench.errors import UserError
from md_bench.launch.lock import RunLock
from md_bench.launch.plan import expand, write_manifest
from md_bench.launch.status import collect_status, format_status
from md_bench.training.run_dir import RunDir
from tests.launch import sweep_main


def _run(spec, status, env_steps=0, evals=(), checkpoint=None, error=None):
    RunDir(spec.out).write_meta({"algo": spec.algo, "task": spec.task, "suite": spec.suite, "seed": spec.seed,
                                 "status": status, "env_steps": env_steps, "budget": spec.budget,
                                 "error": error})
    (spec.out / "eval.csv").write_text("step,return,episodes\n" + "".join(f"{s},{r},1\n" for s, r in evals))
    if checkpoint is not None:
        (spec.out / "checkpoint").mkdir()
        state = {"counters": {"env_steps": checkpoint}, "replay": {"counts": []}, "logs": {}}
        (spec.out / "checkpoint" / "state.json").write_text(json.dumps(state))


def test_table_states_and_totals(tmp_path, capsys):
    specs = expand(["probe"], ["three_ring"], [0, 1, 2, 3, 4], "tiny", ["run.steps=600"], tmp_path)
    done, failed, partial, held, unstarted = specs
    write_manifest(tmp_path, specs, "md-bench run ...")
    _run(done, "done", env_steps=600, evals=[(200, 10.0), (400, 20.0), (600, 31.25)])
    error = "non-finite loss (loss/probe) at update 9"
    _run(failed, "failed", evals=[(200, 5.0)], checkpoint=300, error=error)
    _run(partial, "running", env_steps=0, evals=[(200, 1.5), (400, 2.5)], checkpoint=300)
    _run(held, "running", env_steps=0, evals=[(200, 7.0)], checkpoint=0)
    with RunLock(held.out):
        rows = collect_status(tmp_path)
        assert [(r.seed, r.state, r.env_steps, r.last_eval) for r in rows] == [
            (0, "done", 600, 31.25), (1, "failed", 300, 5.0), (2, "pending", 300, 2.5),
            (3, "running", 200, 7.0), (4, "pending", 0, None)]
        assert rows[3].note == f"on {socket.gethostname()}:{os.getpid()}"
        text = format_status(rows, tmp_path)
    lines = text.splitlines()
    assert lines[0].split() == ["algo", "task", "seed", "env", "steps", "last", "eval", "state", "note"]
    assert lines[1].split() == ["probe", "three_ring", "0", "600/600", "31.2", "done"]
    assert lines[2].split()[:6] == ["probe", "three_ring", "1", "300/600", "5.0", "failed"]
    assert lines[3].split() == ["probe", "three_ring", "2", "300/600", "2.5", "pending",
                                "resumes", "from", "300", "env", "steps"]
    assert lines[5].split() == ["probe", "three_ring", "4", "0/600", "-", "pending", "not", "started"]
    # 600 + 300 + 300 + 200 + 0 = 1400 of 5 x 600 = 3000 env steps
    assert lines[-2] == "totals: 5 runs: 1 done, 1 running, 2 pending, 1 failed; env steps 1,400/3,000 (47%)"
    assert lines[-1] == "failed: probe/three_ring/seed_1: non-finite loss (loss/probe) at update 9"


def test_status_command(tmp_path, capsys):
    spec = expand(["probe"], ["three_ring"], [0], "tiny", [], tmp_path)[0]
    _run(spec, "done", env_steps=20000, evals=[(20000, 3.0)])
    assert sweep_main.main(["status", str(tmp_path)]) == 0
    assert "totals: 1 runs: 1 done; env steps 20,000/20,000 (100%)" in capsys.readouterr().out


def test_missing_results_directory_is_a_user_error(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        collect_status(tmp_path / "nope")


def test_d4_corrupt_runs_are_marked_left_out_of_the_totals_and_named_on_stderr(tmp_path, capsys):
    specs = expand(["probe"], ["three_ring"], [0, 1, 2], "tiny", ["run.steps=3000"], tmp_path)
    write_manifest(tmp_path, specs, "md-bench run ...")
    good, truncated, lost = specs
    _run(good, "done", env_steps=3000, evals=[(3000, 4.0)])
    _run(truncated, "running", checkpoint=1454)
    (truncated.out / "run.json").write_text('{"algo": "probe", "sta')
    _run(lost, "running", env_steps=1454)  # run.json says 1454 steps were done; no checkpoint is there
    (lost.out / "replay").mkdir()
    (lost.out / "replay" / "stream0-000000000000-000000001454.npz").write_bytes(b"rows")  # but its replay is
    rows = collect_status(tmp_path)
    assert [(r.seed, r.state) for r in rows] == [(0, "done"), (1, "corrupt"), (2, "corrupt")]
    assert rows[1].note.startswith("run.json: not readable JSON")
    assert rows[2].note.startswith("checkpoint: missing (and no whole checkpoint.old), but run.json records")
    # only the good run counts: 3,000 of its 3,000 env steps
    assert format_status(rows, tmp_path).splitlines()[-1] == (
        "totals: 3 runs: 1 done, 2 corrupt; env steps 3,000/3,000 (100%)")
    assert sweep_main.main(["status", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2
    assert err[0].startswith(f"md-bench: error: {truncated.out / 'run.json'}: not readable JSON (")
    assert err[1].startswith(f"md-bench: error: {lost.out / 'checkpoint'}: missing (and no whole "
                             "checkpoint.old), but run.json records a checkpoint at 1454 env steps; restore")


def test_a_partial_run_with_its_small_files_only_is_stopped_not_corrupt(tmp_path, capsys):
    # git keeps a partial run's logs and run.json, never its checkpoint or replay (results/dreamerv3/)
    spec = expand(["probe"], ["three_ring"], [0], "tiny", ["run.steps=3000"], tmp_path)[0]
    _run(spec, "running", env_steps=1454, evals=[(1000, 2.0)])
    rows = collect_status(tmp_path)
    assert [(r.seed, r.state, r.env_steps) for r in rows] == [(0, "stopped", 1454)]
    assert rows[0].note.startswith("small files only (no checkpoint, no replay)")
    assert sweep_main.main(["status", str(tmp_path)]) == 0
    assert "totals: 1 runs: 1 stopped; env steps 1,454/3,000 (48%)" in capsys.readouterr().out


def test_d7_a_running_run_shows_its_latest_logged_step(tmp_path):
    spec = expand(["probe"], ["three_ring"], [0], "tiny", ["run.steps=600"], tmp_path)[0]
    _run(spec, "running", env_steps=0)  # no evaluation and no checkpoint yet
    rows = '{"step": 150, "updates": 100}\n{"step": 350, "updates": 500}\n{"step": 3'  # a torn last row
    (spec.out / "metrics.jsonl").write_text(rows)
    (spec.out / "scores.csv").write_text("step,return,length\n300,1.0,300\n")
    with RunLock(spec.out):
        row = collect_status(tmp_path)[0]
    assert (row.state, row.env_steps) == ("running", 350)


def test_a_lock_left_by_a_start_that_never_began_is_not_a_run(tmp_path):
    lock = RunLock(tmp_path / "three-ring" / "probe" / "three_ring" / "seed_-1")
    assert lock.acquire()
    lock.release()  # as a failed start before this fix left it: a directory holding only the lock
    assert format_status(collect_status(tmp_path), tmp_path) == f"no runs under {tmp_path}"
