"""Interrupted at any moment and started again, a sweep completes with nothing lost or duplicated."""

import json
import os
import signal
import time

import pytest

from md_bench.errors import EXIT_STOPPED
from md_bench.launch.child import LAUNCH_LOG, ChildRun
from md_bench.launch.lock import holder
from md_bench.launch.plan import expand
from tests.launch.probe_sweep import (
    EVAL_STEPS,
    KEYS,
    SET,
    STEPS,
    assert_complete,
    run_dir,
    spawn_sweep,
    steps_in,
    sweep_argv,
)

SLOW = {"PROBE_UPDATE_SLEEP": "0.002"}  # 2 s of updates per run: time to interrupt it part-way


def _wait_for(condition, timeout=60.0, what="condition"):
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


def _evals(folder):
    path = folder / "eval.csv"
    return steps_in(path) if path.exists() else []


def _checkpoint(folder):
    return json.loads((folder / "checkpoint" / "state.json").read_text())["counters"]


def test_sigterm_makes_a_run_checkpoint_and_the_checkpoint_resumes(tmp_path, monkeypatch):
    monkeypatch.setenv("PROBE_UPDATE_SLEEP", SLOW["PROBE_UPDATE_SLEEP"])
    # No periodic checkpoint before the end: the only one written part-way is the one SIGTERM asks for.
    spec = expand(["probe"], ["three_ring"], [0], "tiny", [f"run.steps={STEPS}", "env.obs=state", *SET,
                                                          "run.checkpoint_every=100000"], tmp_path)[0]
    child = ChildRun(spec).start()
    _wait_for(lambda: _evals(spec.out) == [200], what="the first evaluation")
    child.terminate()
    outcome = child.wait(60)
    assert outcome.state == "stopped" and outcome.exit_code == EXIT_STOPPED == 75
    stopped_at = _checkpoint(spec.out)["env_steps"]
    assert 200 <= stopped_at < STEPS, "the checkpoint is from the signal, not from the end of the run"
    assert json.loads((spec.out / "run.json").read_text())["status"] == "running"
    assert holder(spec.out) is None

    monkeypatch.delenv("PROBE_UPDATE_SLEEP")
    outcome = ChildRun(spec).start().wait(60)
    assert outcome.state == "done" and outcome.env_steps == STEPS
    assert _checkpoint(spec.out)["resumes"] == 1, "the second attempt resumed from the checkpoint"
    assert steps_in(spec.out / "eval.csv") == EVAL_STEPS


def _live_workers(results):
    pids = []
    for key in KEYS:
        found = holder(run_dir(results, key))
        if found is not None:
            pids.append(found.pid)
    return pids


def _row_past_checkpoint(folder):
    """An evaluation row written after the run's last checkpoint: the row a resume must drop and redo."""
    evals = _evals(folder)
    if not evals or not (folder / "checkpoint" / "state.json").exists():
        return False
    return _checkpoint(folder)["env_steps"] < evals[-1] < STEPS


def _status(folder):
    path = folder / "run.json"
    return json.loads(path.read_text())["status"] if path.exists() else None


def test_sweep_stopped_by_ctrl_c_then_sigkill_and_restarted_completes_without_gaps_or_duplicates(tmp_path):
    results = tmp_path / "res"
    folders = [run_dir(results, key) for key in KEYS]
    argv = sweep_argv(results, "--gpus-per-run", "0", "--jobs", "2")

    # Ctrl-C: the sweep forwards SIGTERM, each running run writes a checkpoint where it is; exit code 75,
    # the same as a single md-bench run stopped by a signal.
    sweep = spawn_sweep(argv, tmp_path / "sweep1.log", **SLOW)
    _wait_for(lambda: sum(bool(_evals(f)) for f in folders) == 2, what="two runs part-way")
    sweep.send_signal(signal.SIGINT)
    assert sweep.wait(60) == EXIT_STOPPED, (tmp_path / "sweep1.log").read_text()
    log = (tmp_path / "sweep1.log").read_text()
    assert "stopping: 2 runs write a checkpoint and stop" in log and log.count("stopped probe") == 2, log
    stopped = [f for f in folders if _status(f) == "running"]
    assert len(stopped) == 2 and all(_checkpoint(f)["env_steps"] >= 200 for f in stopped)
    assert not _live_workers(results)

    # kill -9 of everything at once, as a power cut would, with a log row past a checkpoint somewhere.
    sweep = spawn_sweep(argv, tmp_path / "sweep2.log", **SLOW)
    _wait_for(lambda: any(_row_past_checkpoint(f) for f in folders) or sweep.poll() is not None,
              what="a run past its checkpoint")
    assert sweep.poll() is None, (tmp_path / "sweep2.log").read_text()
    for pid in _live_workers(results):
        os.kill(pid, signal.SIGKILL)
    sweep.send_signal(signal.SIGKILL)
    sweep.wait()
    _wait_for(lambda: not _live_workers(results), timeout=10, what="the killed workers' locks")
    assert any(_status(f) != "done" for f in folders), "the kill came mid-way"
    assert any(_row_past_checkpoint(f) for f in folders), "a log row waits to be dropped"

    again = spawn_sweep(argv, tmp_path / "sweep3.log")
    assert again.wait(180) == 0, (tmp_path / "sweep3.log").read_text()
    assert "to resume" in (tmp_path / "sweep3.log").read_text()
    assert_complete(results)


@pytest.mark.slow
def test_killing_only_the_sweep_lets_its_runs_checkpoint_and_a_restart_waits_for_them(tmp_path):
    """SIGKILL to the sweep alone: its workers get SIGTERM from the kernel (PR_SET_PDEATHSIG) and stop early
    instead of running on unsupervised; a restarted sweep then finishes every run, starting each at most
    once more."""
    results = tmp_path / "res"
    argv = sweep_argv(results, "--gpus-per-run", "0", "--jobs", "2")
    sweep = spawn_sweep(argv, tmp_path / "sweep.log", **SLOW)
    _wait_for(lambda: len(_live_workers(results)) == 2 and all(_evals(run_dir(results, k)) for k in KEYS[:2]),
              what="two workers part-way")
    held = [k for k in KEYS if holder(run_dir(results, k)) is not None]
    sweep.send_signal(signal.SIGKILL)
    sweep.wait()
    _wait_for(lambda: not _live_workers(results), timeout=30, what="the orphaned workers to exit")
    statuses = [json.loads((run_dir(results, k) / "run.json").read_text())["status"] for k in held]
    assert "running" in statuses, "an orphaned worker stopped part-way instead of finishing its run"

    again = spawn_sweep(argv, tmp_path / "sweep2.log")
    assert again.wait(180) == 0, (tmp_path / "sweep2.log").read_text()
    assert_complete(results)
    for key in KEYS:
        starts = (run_dir(results, key) / LAUNCH_LOG).read_text().count("=== ")
        assert starts == (2 if key in held and statuses[held.index(key)] == "running" else 1), key
