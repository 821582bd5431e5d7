"""Nothing lost when a run's files are damaged: refusals in one line, fallbacks, exit codes, no phantom dirs.

The probe run (tests/training/probe_agent.py): 1200 env steps, evaluations at 400/800/1200, periodic
checkpoints every 500 env steps, update u happens at env step 100 + u / 2, a metrics row every 5 updates.
"""

import csv
import json
import os
import signal

import pytest
import torch

import md_envs
from md_bench.cli import main
from md_bench.errors import EXIT_STOPPED, UserError
from md_bench.training import loop, train
from md_bench.training.run_dir import LOGS, RunDir
from tests.training.probe_agent import ProbeAgent, probe_argv, probe_config

pytestmark = pytest.mark.usefixtures("probe_algo")

EVALS = [400, 800, 1200]
UPDATES = list(range(5, 2201, 5))  # (1200 - 100) * 2 = 2200 updates, a row every 5


def _sigterm_at(monkeypatch, at):
    """SIGTERM to this process right after update ``at`` (once): the loop checkpoints and stops."""
    real, fired = ProbeAgent.update, []

    def update(self, batch):
        metrics = real(self, batch)
        if int(self.updates) == at and not fired:
            fired.append(at)
            os.kill(os.getpid(), signal.SIGTERM)
        return metrics

    monkeypatch.setattr(ProbeAgent, "update", update)


def _steps(path):
    with open(path) as handle:
        return [int(row["step"]) for row in csv.DictReader(handle)]


def _updates(out):
    return [json.loads(line)["updates"] for line in (out / "metrics.jsonl").read_text().splitlines()]


def _files(out):
    """Every log's bytes and the replay chunk names: what a refusal must leave as it was."""
    logs = {name: (out / name).read_bytes() for name in LOGS}
    return logs, sorted(p.name for p in (out / "replay").glob("*.npz"))


def _error_line(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def _truncate(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _stopped_run(tmp_path, monkeypatch, capsys, *overrides):
    """A run stopped by SIGTERM at env step 600 (update 1000): checkpoint/ at 600, checkpoint.old/ at 500."""
    out = tmp_path / "run"
    _sigterm_at(monkeypatch, 1000)
    assert main(probe_argv(out, *overrides)) == EXIT_STOPPED
    assert "stopped: " in capsys.readouterr().out
    return out


def test_d5_a_missing_checkpoint_is_refused_and_restart_moves_the_old_files_aside(tmp_path, monkeypatch,
                                                                                  capsys):
    # The repro: stopped part-way, agent.pt deleted, no checkpoint.old (only the signal's checkpoint).
    out = _stopped_run(tmp_path, monkeypatch, capsys, "run.checkpoint_every=5000")
    assert not (out / "checkpoint.old").exists()
    (out / "checkpoint" / "agent.pt").unlink()
    before = _files(out)
    assert main(probe_argv(out, "run.checkpoint_every=5000")) == 2
    line = _error_line(capsys)
    assert line.startswith(f"md-bench: error: {out / 'checkpoint'}: agent.pt missing (and no whole "
                           "checkpoint.old), but run.json records a checkpoint at 600 env steps; restore it, "
                           "or start the run over with md-bench run --restart"), line
    assert _files(out) == before, "a refused run keeps every log row and replay chunk"
    assert RunDir(out).read_meta()["checkpoint_env_steps"] == 600
    assert _steps(out / "eval.csv") == [400]

    assert main([*probe_argv(out, "run.checkpoint_every=5000"), "--restart"]) == 0
    moved = list(out.glob("restarted-*"))
    assert len(moved) == 1 and (moved[0] / "eval.csv").read_bytes() == before[0]["eval.csv"]
    assert "restarting" in capsys.readouterr().err
    assert _steps(out / "eval.csv") == EVALS and _updates(out) == UPDATES
    assert (out / "lock").exists(), "the lock stays where it is"
    argv = probe_argv(out)
    sweep = [*argv[:argv.index("--out")], "--seeds", "2", "--results", str(tmp_path), "--restart"]
    assert main(sweep) == 2
    assert "--restart starts one run over" in _error_line(capsys)


def test_d2_sigterm_exits_75_and_the_rerun_says_where_it_resumes(tmp_path, monkeypatch, capsys):
    out = tmp_path / "run"
    _sigterm_at(monkeypatch, 1000)
    assert main(probe_argv(out)) == EXIT_STOPPED == 75
    said = capsys.readouterr().out
    assert said.startswith(f"stopped: {out} at 600 env steps") and "stopped by SIGTERM" in said
    assert main(probe_argv(out)) == 0
    captured = capsys.readouterr()
    assert f"resuming {out} from env step 600 of 1200 (checkpoint at update 1000)" in captured.err
    assert captured.out.startswith(f"done: {out} at 1200 env steps")
    assert _steps(out / "eval.csv") == EVALS and _updates(out) == UPDATES


def test_d1_a_resume_from_a_periodic_checkpoint_writes_no_extra_checkpoint(tmp_path, monkeypatch):
    out = tmp_path / "run"
    monkeypatch.setenv("PROBE_CRASH_AT_UPDATE", "1000")  # env step 600: the checkpoint at 500 is the last
    with pytest.raises(SystemExit):
        train(probe_config(), out)
    state = json.loads((out / "checkpoint" / "state.json").read_text())["counters"]
    assert (state["env_steps"], state["next_checkpoint"]) == (500, 1000)
    monkeypatch.delenv("PROBE_CRASH_AT_UPDATE")
    saved, real = [], loop.save_checkpoint

    def counting(run, agent_state, rng, state):
        saved.append(state["counters"]["env_steps"])
        real(run, agent_state, rng, state)

    monkeypatch.setattr(loop, "save_checkpoint", counting)
    assert train(probe_config(), out).resumed_from == 500
    assert saved == [1000, 1200], "the periodic one at 1000 and the final one, nothing at 501"
    chunks = sorted(p.name for p in (out / "replay").glob("*.npz"))
    rows = [int(n.split("-")[2].split(".")[0]) - int(n.split("-")[1]) for n in chunks]
    assert min(rows) > 1, chunks


def test_d3_a_truncated_run_json_is_one_line_in_run_eval_and_sweep_dry_run(tmp_path, monkeypatch, capsys):
    out = _stopped_run(tmp_path, monkeypatch, capsys)
    _truncate(out / "run.json")
    expected = f"md-bench: error: {out / 'run.json'}: not readable JSON ("
    assert main(probe_argv(out)) == 2
    assert _error_line(capsys).startswith(expected)
    assert main(["eval", str(out)]) == 2
    assert _error_line(capsys).startswith(expected)
    results = tmp_path / "results"
    swept = results / "three-ring" / "probe" / "three_ring" / "seed_0"
    swept.mkdir(parents=True)
    (swept / "run.json").write_bytes((out / "run.json").read_bytes())
    argv = probe_argv(out)
    sweep = [*argv[:argv.index("--out")], "--seeds", "1", "--results", str(results), "--dry-run",
             *argv[argv.index("--set"):]]
    assert main(sweep) == 2
    assert _error_line(capsys).startswith(f"md-bench: error: {swept / 'run.json'}: not readable JSON (")


@pytest.mark.parametrize("name", ["agent.pt", "state.json"])
def test_d3_a_damaged_checkpoint_falls_back_to_checkpoint_old_and_says_so(name, tmp_path, monkeypatch,
                                                                          capsys):
    out = _stopped_run(tmp_path, monkeypatch, capsys)
    _truncate(out / "checkpoint" / name)
    assert main(["eval", str(out)]) == 0
    assert "evaluating checkpoint.old/ (500 env steps)" in capsys.readouterr().err
    assert main(probe_argv(out)) == 0
    err = capsys.readouterr().err
    assert f"md-bench: {out / 'checkpoint' / name}: not " in err  # a torch file / JSON that does not read
    assert "resuming from checkpoint.old/ at 500 env steps instead" in err
    assert f"resuming {out} from env step 500 of 1200" in err
    assert len(list(out.glob("checkpoint.damaged-*"))) == 1, "the damaged checkpoint is kept aside"
    assert _steps(out / "eval.csv") == EVALS and _updates(out) == UPDATES


def test_d3_damaged_checkpoints_and_replay_chunks_are_refused_naming_the_file(tmp_path, monkeypatch, capsys):
    out = _stopped_run(tmp_path, monkeypatch, capsys)
    chunk = sorted((out / "replay").glob("*.npz"))[-1]
    _truncate(chunk)
    assert main(probe_argv(out)) == 2
    line = _error_line(capsys)
    assert line.startswith(f"md-bench: error: {chunk}: not a readable replay chunk ("), line
    for folder in ("checkpoint", "checkpoint.old"):
        _truncate(out / folder / "agent.pt")
    assert main(probe_argv(out)) == 2
    line, agent_pt = _error_line(capsys), out / "checkpoint" / "agent.pt"
    assert line.startswith(f"md-bench: error: {agent_pt}: not a readable torch file ("), line
    assert "(checkpoint.old/ does not read either); restore it, or start the run over" in line
    assert main(["eval", str(out)]) == 2
    assert _error_line(capsys).startswith(f"md-bench: error: {agent_pt}: not a readable torch file (")


def test_d8_a_smaller_budget_than_the_checkpoint_is_refused(tmp_path, monkeypatch, capsys):
    out = _stopped_run(tmp_path, monkeypatch, capsys)
    assert main(probe_argv(out, steps=500)) == 2
    assert _error_line(capsys) == (f"md-bench: error: {out} has a checkpoint at 600 env steps, past the 500 "
                                   "asked for; give --steps 600 or more to finish it, or --restart to start "
                                   "it over")
    assert RunDir(out).read_meta()["status"] == "running"


def test_d6_out_of_range_values_and_failed_starts_leave_no_directory(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "nested" / "run"
    argv = probe_argv(out)
    assert main([*argv[:1], "--seed", "-1", *argv[1:]]) == 2
    assert "run.seed (--seed) must be in 0..2**32-1, got -1" in _error_line(capsys)
    assert main(["run", "--algo", "probe", "--seed", "-1", "--dry-run"]) == 2
    capsys.readouterr()
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert main([*argv, "run.device=cuda"]) == 2
    assert "torch sees no CUDA device" in _error_line(capsys)

    def broken(*args, **kwargs):
        raise UserError("the env cannot start here")

    monkeypatch.setattr(md_envs, "make", broken)  # fails inside the trainer, after the lock was taken
    assert main(argv) == 2
    assert _error_line(capsys) == "md-bench: error: the env cannot start here"
    assert sorted(p.name for p in tmp_path.iterdir()) == [], "no run directory, no results/ (the default)"
