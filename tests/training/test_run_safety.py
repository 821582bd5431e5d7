"""A run directory is data: torn logs are never continued, checkpoints never run code, no run.json is no
resume, a crash is recorded, and signals at awkward moments end in one line with the documented code.

The probe run (tests/training/probe_agent.py): 1200 env steps, evaluations at 400/800/1200, periodic
checkpoints every 500 env steps, update u at env step 100 + u / 2, a metrics row every 5 updates.
"""

import os
import pickle
import random
import signal

import numpy as np
import pytest
import torch

from md_bench.cli import main
from md_bench.errors import EXIT_STOPPED
from md_bench.launch.status import collect_status
from md_bench.training import checkpoint, loop
from md_bench.training.run_dir import RunDir
from tests.training.probe_agent import ProbeAgent, probe_argv, probe_config
from tests.training.test_damaged_runs import (
    EVALS,
    UPDATES,
    _error_line,
    _files,
    _steps,
    _stopped_run,
    _updates,
)

pytestmark = pytest.mark.usefixtures("probe_algo")

TRUST_ENV = "MD_BENCH_TRUST_CHECKPOINT"  # the documented opt-in (docs/runs.md)


def _cut(path, n):
    path.write_bytes(path.read_bytes()[:-n])


# --- 1. torn logs -----------------------------------------------------------------------------------------


def test_torn_logs_the_issue_repro_is_refused_naming_the_log_and_nothing_changes(tmp_path, monkeypatch,
                                                                                   capsys):
    out = _stopped_run(tmp_path, monkeypatch, capsys)  # checkpoint/ at 600, checkpoint.old/ at 500
    _cut(out / "eval.csv", 5)  # both checkpoints recorded eval.csv with its row at 400: both disagree
    _cut(out / "metrics.jsonl", 100)
    before = _files(out)
    assert main(probe_argv(out)) == 2
    line = _error_line(capsys)
    size = len(before[0]["eval.csv"])
    assert line.startswith(f"md-bench: error: {out / 'eval.csv'}: {size} bytes, shorter than the "
                           f"{size + 5} bytes checkpoint/state.json records (a torn or cut log); "
                           "checkpoint.old/ does not fit either: "), line
    assert "md-bench run --restart" in line
    assert _files(out) == before, "a refused resume glues nothing and cuts nothing"
    assert RunDir(out).read_meta()["status"] == "running"


def test_a_log_shorter_than_checkpoint_but_whole_for_checkpoint_old_falls_back_and_says_so(tmp_path,
                                                                                           monkeypatch,
                                                                                           capsys):
    out = _stopped_run(tmp_path, monkeypatch, capsys)
    _cut(out / "metrics.jsonl", 100)  # rows of updates 800..1000 (env steps 500..600): after checkpoint.old
    assert main(probe_argv(out)) == 0
    err = capsys.readouterr().err
    assert f"md-bench: {out / 'metrics.jsonl'}: " in err and "shorter than the" in err
    assert "moved checkpoint/ to checkpoint.damaged-" in err
    assert "resuming from checkpoint.old/ at 500 env steps instead" in err
    assert f"resuming {out} from env step 500 of 1200" in err
    assert _steps(out / "eval.csv") == EVALS and _updates(out) == UPDATES, "every row once, none glued"


def test_a_recorded_size_that_does_not_end_a_row_is_refused(tmp_path, monkeypatch, capsys):
    out = _stopped_run(tmp_path, monkeypatch, capsys)
    scores = out / "scores.csv"
    scores.write_bytes(b"#" + scores.read_bytes())  # edited: each recorded size now falls inside a row
    before = _files(out)
    assert main(probe_argv(out)) == 2
    line = _error_line(capsys)
    assert line.startswith(f"md-bench: error: {scores}: byte "), line
    assert "is not a newline (the log was changed)" in line
    assert _files(out) == before


def test_logs_are_fsynced_before_their_sizes_go_into_a_checkpoint(tmp_path, monkeypatch):
    synced, events = set(), []
    real_fsync, real_save = os.fsync, loop.save_checkpoint

    def fsync(fd):
        synced.add(os.path.basename(os.readlink(f"/proc/self/fd/{fd}")))
        return real_fsync(fd)

    def save(run, agent_state, rng, state):
        events.append({name for name in state["logs"] if name in synced})
        synced.clear()
        return real_save(run, agent_state, rng, state)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(loop, "save_checkpoint", save)
    loop.train(probe_config(steps=600), tmp_path / "run", say=lambda line: None)
    assert len(events) == 2 and all(names >= {"eval.csv", "scores.csv", "metrics.jsonl", "episodes.jsonl"}
                                    for names in events), events


# --- 2. checkpoints load as data ------------------------------------------------------------------------


class _MakesAFile:
    """Unpickling this calls ``open(path, "w")``: a stand-in for any code a crafted file could run."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_a_crafted_rng_pt_is_refused_by_eval_and_resume_and_its_code_never_runs(tmp_path, monkeypatch,
                                                                              capsys):
    out = _stopped_run(tmp_path, monkeypatch, capsys)
    marker = tmp_path / "pwned"
    rng_pt = out / "checkpoint" / "rng.pt"
    rng = torch.load(rng_pt, weights_only=False)  # the test's own file (any format)
    torch.save({**rng, "extra": _MakesAFile(marker)}, rng_pt)
    with pytest.raises(pickle.UnpicklingError):  # the test's premise: a full unpickle would run it
        torch.load(rng_pt, weights_only=True)
    before = _files(out)
    for argv in (["eval", str(out)], probe_argv(out)):
        assert main(argv) == 2
        line = _error_line(capsys)
        assert line.startswith(f"md-bench: error: {rng_pt}: holds pickled objects beyond tensors and plain "
                               "values ("), line
        assert f"rerun with {TRUST_ENV}=1" in line
        assert not marker.exists(), "the crafted object was unpickled"
    assert _files(out) == before


def _to_old_format(path):
    """rng.pt as md-bench wrote it before: numpy's own state tuple (an ndarray inside)."""
    rng = torch.load(path, weights_only=True)
    state = rng["numpy"]
    rng["numpy"] = (state["name"], state["key"].numpy().astype(np.uint32), state["pos"], state["has_gauss"],
                    state["gauss"])
    torch.save(rng, path)


def test_an_old_checkpoint_loads_only_when_trusted_then_resumes_exactly(tmp_path, monkeypatch, capsys):
    out = _stopped_run(tmp_path, monkeypatch, capsys)
    for folder in ("checkpoint", "checkpoint.old"):
        _to_old_format(out / folder / "rng.pt")
    monkeypatch.delenv(TRUST_ENV, raising=False)
    assert main(probe_argv(out)) == 2
    line = _error_line(capsys)
    assert line.startswith(f"md-bench: error: {out / 'checkpoint' / 'rng.pt'}: holds pickled objects"), line
    assert "numpy" in line, "says what it refused"
    monkeypatch.setenv(TRUST_ENV, "1")
    assert main(probe_argv(out)) == 0
    err = capsys.readouterr().err
    warnings = [w for w in err.splitlines() if "warning:" in w]
    assert len(warnings) == 1 and f"{out / 'checkpoint' / 'rng.pt'}: loading pickled objects" in warnings[0]
    assert f"because {TRUST_ENV}=1" in warnings[0]
    assert f"resuming {out} from env step 600 of 1200" in err
    assert _steps(out / "eval.csv") == EVALS and _updates(out) == UPDATES
    torch.load(out / "checkpoint" / "rng.pt", weights_only=True)  # the new checkpoint is in the safe format


def test_every_rng_state_round_trips_through_a_weights_only_load(tmp_path):
    trainer = loop._Trainer(probe_config(), RunDir(tmp_path / "run"), say=lambda line: None)
    random.random(), np.random.random(), torch.rand(1), np.random.standard_normal()  # has_gauss set
    torch.save(trainer._rng_state(), tmp_path / "rng.pt")

    def draws():
        return (random.random(), float(np.random.standard_normal()), float(np.random.random()),
                float(torch.rand(1)), trainer.act_space.sample().tolist())

    expected = draws()
    trainer._set_rng_state(torch.load(tmp_path / "rng.pt", weights_only=True))
    assert draws() == expected


# --- 3. no run.json ----------------------------------------------------------------------------------------


def test_a_checkpoint_without_run_json_is_refused_not_resumed_under_another_config(tmp_path, monkeypatch,
                                                                                  capsys):
    out = _stopped_run(tmp_path, monkeypatch, capsys)
    (out / "run.json").unlink()
    before = _files(out)
    assert main(probe_argv(out, "run.log_every=10")) == 2  # a different config nothing could check
    line = _error_line(capsys)
    assert line.startswith(f"md-bench: error: {out / 'run.json'}: missing, but the directory holds eval.csv, "
                           "scores.csv, metrics.jsonl, episodes.jsonl"), line
    assert ("replay/, checkpoint/, checkpoint.old/ of a run; restore it, or start the run over with md-bench "
            "run --restart") in line
    assert _files(out) == before
    assert [r.state for r in collect_status(tmp_path)] == ["corrupt"], "status agrees"


def test_logs_and_replay_without_run_json_or_checkpoints_are_not_wiped(tmp_path, monkeypatch, capsys):
    out = _stopped_run(tmp_path, monkeypatch, capsys)
    for name in ("run.json", "checkpoint/agent.pt", "checkpoint/rng.pt", "checkpoint/state.json",
                 "checkpoint.old/agent.pt", "checkpoint.old/rng.pt", "checkpoint.old/state.json"):
        (out / name).unlink()
    before = _files(out)
    assert main(probe_argv(out)) == 2
    assert _error_line(capsys).startswith(f"md-bench: error: {out / 'run.json'}: missing, but ")
    assert _files(out) == before, "no log cut, no replay chunk deleted"
    assert main([*probe_argv(out), "--restart"]) == 0
    assert _steps(out / "eval.csv") == EVALS and _updates(out) == UPDATES


# --- 5. crashes and signals -------------------------------------------------------------------------------


def test_a_crash_marks_run_json_failed_with_the_reason_and_a_rerun_resumes(tmp_path, monkeypatch):
    out = tmp_path / "run"
    real = ProbeAgent.update

    def update(self, batch):
        if int(self.updates) == 1100:  # env step 650: the checkpoint at 500 is the last
            raise RuntimeError("probe exploded")
        return real(self, batch)

    monkeypatch.setattr(ProbeAgent, "update", update)
    with pytest.raises(RuntimeError, match="probe exploded"):  # a bug keeps its traceback
        main(probe_argv(out))
    meta = RunDir(out).read_meta()
    assert (meta["status"], meta["error"]) == ("failed", "crashed: RuntimeError: probe exploded")
    [row] = collect_status(tmp_path)
    assert (row.state, row.note, row.env_steps) == ("failed", "crashed: RuntimeError: probe exploded", 500)
    monkeypatch.setattr(ProbeAgent, "update", real)
    assert main(probe_argv(out)) == 0
    assert RunDir(out).read_meta()["status"] == "done"
    assert _steps(out / "eval.csv") == EVALS and _updates(out) == UPDATES


def _second_sigint_inside_agent_pt(monkeypatch, first_at):
    """SIGINT after update ``first_at``; a second one while the next checkpoint's agent.pt is written."""
    real_update, real_save, fired = ProbeAgent.update, checkpoint._save_synced, []

    def update(self, batch):
        metrics = real_update(self, batch)
        if int(self.updates) == first_at and not fired:
            fired.append(1)
            os.kill(os.getpid(), signal.SIGINT)
        return metrics

    class Interrupting:
        def __init__(self, handle):
            self.handle, self.writes = handle, 0

        def write(self, data):
            self.writes += 1
            if self.writes == 2:
                os.kill(os.getpid(), signal.SIGINT)
            return self.handle.write(data)

        def __getattr__(self, name):
            return getattr(self.handle, name)

    def save(path, write):
        if path.name == "agent.pt" and fired:
            return real_save(path, lambda handle: write(Interrupting(handle)))
        return real_save(path, write)

    monkeypatch.setattr(ProbeAgent, "update", update)
    monkeypatch.setattr(checkpoint, "_save_synced", save)
    return real_update, real_save


def test_a_second_ctrl_c_during_the_final_checkpoint_exits_75_in_one_line(tmp_path, monkeypatch, capsys):
    out = tmp_path / "run"
    real_update, real_save = _second_sigint_inside_agent_pt(monkeypatch, 1000)  # env step 600
    assert main(probe_argv(out)) == EXIT_STOPPED
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1] == (f"md-bench: stopped by SIGINT; {out} resumes from its checkpoint "
                                            "at 500 env steps when rerun")
    monkeypatch.setattr(ProbeAgent, "update", real_update)
    monkeypatch.setattr(checkpoint, "_save_synced", real_save)
    assert main(probe_argv(out)) == 0
    assert f"resuming {out} from env step 500" in capsys.readouterr().err
    assert _steps(out / "eval.csv") == EVALS and _updates(out) == UPDATES


def test_a_second_ctrl_c_before_any_checkpoint_exits_cleanly_and_the_rerun_starts_over(tmp_path, monkeypatch,
                                                                                      capsys):
    out = tmp_path / "run"
    real_update, real_save = _second_sigint_inside_agent_pt(monkeypatch, 300)  # env step 250, no checkpoint
    assert main(probe_argv(out)) == 128 + signal.SIGINT
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1] == (f"md-bench: stopped by SIGINT before a checkpoint was written; "
                                            f"rerunning starts {out} from step 0")
    monkeypatch.setattr(ProbeAgent, "update", real_update)
    monkeypatch.setattr(checkpoint, "_save_synced", real_save)
    assert main(probe_argv(out)) == 0
    assert _steps(out / "eval.csv") == EVALS and _updates(out) == UPDATES


def _sigterm_while_starting(monkeypatch):
    """SIGTERM while ``md-bench run`` starts (as it loads plugins: after torch, before the run is built).

    A handler of the test's own stands in for the default one, which would end pytest itself.
    """
    from md_bench.launch import plugins

    real = plugins.load_plugins

    def load(*args):
        os.kill(os.getpid(), signal.SIGTERM)
        return real(*args)

    def default(signum, frame):
        pytest.fail("SIGTERM reached the process's own handler: nothing held it while starting")

    monkeypatch.setattr(plugins, "load_plugins", load)
    previous = signal.signal(signal.SIGTERM, default)
    return lambda: signal.signal(signal.SIGTERM, previous)


def test_sigterm_while_starting_exits_75_when_resumable_and_cleanly_when_not(tmp_path, monkeypatch, capsys):
    out = _stopped_run(tmp_path, monkeypatch, capsys)
    before, state = _files(out), (out / "checkpoint" / "state.json").read_bytes()
    restore = _sigterm_while_starting(monkeypatch)
    try:
        assert main(probe_argv(out)) == EXIT_STOPPED
        said = capsys.readouterr()
        assert said.out.startswith(f"stopped: {out} at 600 env steps, last eval return "), said.out
        assert said.out.strip().endswith("(stopped by SIGTERM before training started; nothing changed, "
                                         "rerun the same command to resume)")
        assert _files(out) == before and (out / "checkpoint" / "state.json").read_bytes() == state

        fresh = tmp_path / "fresh"
        assert main(probe_argv(fresh)) == 128 + signal.SIGTERM
        assert _error_line(capsys) == (f"md-bench: stopped by SIGTERM before a checkpoint was written; "
                                       f"rerunning starts {fresh} from step 0")
        assert not fresh.exists(), "nothing was created"
    finally:
        restore()


# --- issue 28: provenance ---------------------------------------------------------------------------------


def test_run_json_records_the_code_and_every_resume(tmp_path, monkeypatch, capsys):
    out = _stopped_run(tmp_path, monkeypatch, capsys)
    meta = RunDir(out).read_meta()
    code = meta["code"]
    assert set(code) == {"commit", "dirty", "version"} and meta["resumes"] == []
    assert code["commit"] is None or (len(code["commit"]) == 40 and isinstance(code["dirty"], bool))
    # an older run.json, without the fields, resumes too: its start stays unrecorded, the resume is recorded
    RunDir(out).write_meta({k: v for k, v in meta.items() if k not in ("code", "resumes")})
    assert main(probe_argv(out)) == 0
    meta = RunDir(out).read_meta()
    assert meta["code"] is None
    [resume] = meta["resumes"]
    assert (resume["env_step"], resume["code"]) == (600, code)
    assert resume["time"].endswith("Z") and len(resume["time"]) == len("2025-01-01T00:00:00Z")
