"""Fault injection: SIGKILL at seeded random points, inside checkpoint, replay and log writes included.

Each attempt trains in a forked child that kills itself with SIGKILL at one injected point; the next
attempt resumes. After every rerun, every log must start with exactly the bytes the resumed checkpoint
recorded (a prefix-consistent continuation) and hold its rows in order with none missing or doubled; the
last attempt, with no fault, must finish the run.
"""

import csv
import io
import json
import os
import random
import signal
import traceback

import numpy as np
import pytest

from md_bench import atomic
from md_bench.training import checkpoint, replay, train
from md_bench.training.checkpoint import find_checkpoint
from md_bench.training.run_dir import LOGS, AppendLog, RunDir
from tests.training.probe_agent import ProbeAgent, probe_config

pytestmark = pytest.mark.usefixtures("probe_algo")

# 1200 env steps, checkpoints every 150: 2200 updates, a metrics row every 5, evaluations every 400.
CONFIG = ("run.checkpoint_every=150",)
UPDATES = list(range(5, 2201, 5))
EVALS = [400, 800, 1200]
KINDS = ("update", "checkpoint_write", "checkpoint_rename", "replay_chunk", "log_row")


def _die() -> None:
    os.kill(os.getpid(), signal.SIGKILL)


def _inject(kind: str, at: int) -> None:
    """In the child: SIGKILL at the ``at``-th occurrence of ``kind`` (counted from 1 in this attempt)."""
    seen = [0]

    def due() -> bool:
        seen[0] += 1
        return seen[0] == at

    if kind == "update":
        real_update = ProbeAgent.update

        def update(self, batch):
            if due():
                _die()
            return real_update(self, batch)

        ProbeAgent.update = update
    elif kind == "checkpoint_write":  # agent.pt half written, then killed
        real_save = checkpoint._save_synced

        def save(path, write):
            if path.name != "agent.pt" or not due():
                return real_save(path, write)
            buffer = io.BytesIO()
            write(buffer)
            with open(path, "wb") as handle:
                handle.write(buffer.getvalue()[: buffer.tell() // 2])
                handle.flush()
            _die()

        checkpoint._save_synced = save
    elif kind == "checkpoint_rename":  # checkpoint/ already renamed to checkpoint.old/, the new one not yet
        real_replace = os.replace

        def replace(src, dst):
            if str(src).endswith("checkpoint.tmp") and due():
                _die()
            return real_replace(src, dst)

        checkpoint.os.replace = replace
    elif kind == "replay_chunk":  # a chunk file half written
        real_chunk = replay.save_npz_atomic

        def save_chunk(path, **arrays):
            if not due():
                return real_chunk(path, **arrays)
            buffer = io.BytesIO()
            np.savez(buffer, **arrays)
            with atomic.atomic_path(path, suffix=".npz") as tmp, open(tmp, "wb") as handle:
                handle.write(buffer.getvalue()[: buffer.tell() // 2])
                handle.flush()
                _die()

        replay.save_npz_atomic = save_chunk
    elif kind == "log_row":  # half a row of some log reached the file
        real_write = AppendLog.write

        def write(self, row):
            if not due():
                return real_write(self, row)
            text = json.dumps(row) if self.header is None else ",".join(str(row[k]) for k in self.header)
            self._handle.write(text[: len(text) // 2])
            self._handle.flush()
            _die()

        AppendLog.write = write


def _attempt(out, kind: str | None, at: int) -> int:
    """One ``train`` in a forked child with one fault injected; returns the signal that ended it (0: none)."""
    pid = os.fork()
    if pid == 0:  # the child: never returns into pytest
        code = 1
        try:
            if kind is not None:
                _inject(kind, at)
            code = 0 if train(probe_config(*CONFIG), out, say=lambda line: None).status == "done" else 3
        except BaseException:
            traceback.print_exc()
        finally:
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    return os.WTERMSIG(status) if os.WIFSIGNALED(status) else -os.WEXITSTATUS(status)


def _complete_lines(path) -> list[str]:
    """The rows of a log up to its last newline (a kill may leave half a row after it)."""
    return path.read_text().split("\n")[:-1] if path.exists() else []


def _rows_in_order(out) -> list[int]:
    """Every complete row in order: metrics every 5 updates from 5, evaluations every 400 from 400."""
    updates = [json.loads(line)["updates"] for line in _complete_lines(out / "metrics.jsonl")]
    assert updates == UPDATES[: len(updates)], updates[:5]
    evals = [int(row["step"]) for row in csv.DictReader(_complete_lines(out / "eval.csv"))]
    assert evals == EVALS[: len(evals)], evals
    for name in ("scores.csv", "episodes.jsonl"):
        steps = [int(float(line.split(",")[0])) for line in _complete_lines(out / name)[1:]] if name.endswith(
            "csv") else [json.loads(line)["step"] for line in _complete_lines(out / name)]
        assert steps == sorted(set(steps)), f"{name}: {steps}"
    return updates


def test_sigkill_at_seeded_random_points_then_resume_finishes_with_consistent_logs(tmp_path):
    rng = random.Random(19)
    out = tmp_path / "run"
    kinds = [*KINDS, *rng.sample(KINDS, 3)]
    # Early points (an attempt has up to 2200 updates, 8 checkpoints, ~500 log rows), so that every fault
    # finds the run unfinished: at most 400 updates (200 env steps), the first or second checkpoint.
    upper = {"update": 400, "checkpoint_write": 2, "checkpoint_rename": 2, "replay_chunk": 2, "log_row": 30}
    for kind in kinds:
        at = rng.randint(1, upper[kind])
        before = {name: (out / name).read_bytes() for name in LOGS if (out / name).exists()}
        found = find_checkpoint(RunDir(out)) if out.exists() else None
        kept = found.checkpoint["state"]["logs"] if found else {}
        ended = _attempt(out, kind, at)
        assert ended in (signal.SIGKILL, 0), f"{kind} at {at}: exit {-ended}"
        for name, old in before.items():
            size = min(kept.get(name, 0), len(old))
            assert (out / name).read_bytes()[:size] == old[:size], f"{name} after {kind} at {at}"
        _rows_in_order(out)
        if ended == 0:  # the fault came after the run had finished: nothing left to kill
            break
    assert _attempt(out, None, 0) == 0, "the run finishes after the last fault"
    meta = RunDir(out).read_meta()
    assert (meta["status"], meta["env_steps"], meta["updates"]) == ("done", 1200, 2200)
    assert _rows_in_order(out) == UPDATES
    assert not list((out / "replay").glob(".*")), "no half-written chunk left behind"
