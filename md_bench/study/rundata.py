"""What the study reads from a run directory: its status, training episodes, evaluations and start snapshots.

Only files: run.json, episodes.jsonl, eval.csv and starts/update_*.npz (never checkpoints, never torch).
A damaged file is one line naming it, as ``md-bench status`` says it: a run.json that does not read, logs
without a run.json, a torn row in a done run's log. A run that is not done may end in half a row (it is
still writing, or was killed): that row is left out.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from md_bench.errors import DamagedFile, first_line
from md_bench.logfiles import complete_text, read_jsonl
from md_bench.training.run_dir import RunDir, restart_remedy

__all__ = ["EPISODE_COLUMNS", "RunData", "StartSnapshot", "read_run"]

EPISODE_COLUMNS = ("step", "return", "length", "ring_max", "ring2_step", "ring3_step")


@dataclass(frozen=True)
class StartSnapshot:
    """Decoded imagination starts saved at one update (``obs`` [n, D] vectors or [n, H, W, C] images)."""

    env_step: int
    updates: int
    obs: np.ndarray
    generated: np.ndarray  # [n] bool: produced by a generator rather than replayed


@dataclass(frozen=True)
class RunData:
    """One run of the study as read from its directory."""

    algo: str
    seed: int
    path: Path
    status: str  # done | running | failed | missing
    budget: int
    env_steps: int
    episodes: pd.DataFrame  # EPISODE_COLUMNS, one row per training episode
    evals: pd.DataFrame  # step, return, episodes
    snapshot_paths: tuple[Path, ...]  # starts/update_*.npz, oldest first

    def snapshot(self, index: int) -> StartSnapshot:
        """Load one start snapshot (loaded lazily: a pixel run keeps many)."""
        with np.load(self.snapshot_paths[index]) as data:
            return StartSnapshot(int(data["env_step"]), int(data["updates"]), data["obs"],
                                 data["generated"].astype(bool))

    def snapshot_steps(self) -> list[int]:
        """Env step of every snapshot, from their files."""
        steps = []
        for path in self.snapshot_paths:
            with np.load(path) as data:
                steps.append(int(data["env_step"]))
        return steps


def _read_evals(path: Path, done: bool) -> pd.DataFrame:
    text = complete_text(path, done)
    if not text.strip():
        return pd.DataFrame(columns=["step", "return", "episodes"])
    try:
        return pd.read_csv(io.StringIO(text))
    except (pd.errors.ParserError, ValueError) as error:
        raise DamagedFile(path, f"not a readable CSV file ({first_line(error)})") from None


def _read_episodes(path: Path, done: bool) -> pd.DataFrame:
    frame = pd.DataFrame(read_jsonl(path, done))
    for column in EPISODE_COLUMNS:
        if column not in frame:
            frame[column] = pd.Series(dtype=np.float64)
    return frame[list(EPISODE_COLUMNS)].sort_values("step", kind="stable").reset_index(drop=True)


def read_run(algo: str, seed: int, path: Path, budget: int) -> RunData:
    """Read the run in ``path``; a directory without run.json (nor a run's files) reads as ``missing``.

    ``DamagedFile`` for a run.json that does not read, a run's files without one, or a torn done run.
    """
    path = Path(path)
    run = RunDir(path)
    run.check_run_json()
    meta = run.read_meta() if run.exists() else {"status": "missing"}
    status = str(meta.get("status", "missing"))
    try:
        budget, env_steps = int(meta.get("budget", budget)), int(meta.get("env_steps") or 0)
    except (TypeError, ValueError):
        problem = "budget and env_steps must be numbers"
        raise DamagedFile(run.run_json, problem, restart_remedy(path)) from None
    done = status == "done"
    snapshots = tuple(sorted((path / "starts").glob("update_*.npz")))
    return RunData(algo, seed, path, status, budget, env_steps, _read_episodes(path / "episodes.jsonl", done),
                   _read_evals(path / "eval.csv", done), snapshots)


EVAL_EPISODE_COLUMNS = ("step", "episode", "start_angle", "return", "length", "ring_max", "ring2_step",
                        "ring3_step")


def read_eval_episodes(path: Path) -> pd.DataFrame:
    """A run's ``eval_episodes.jsonl`` (one row per evaluation episode; empty if missing), sorted by step.

    Text after the last newline is a row cut by a kill and is skipped, as the run's logs do; any other row
    that is not a JSON object is a ``DamagedFile``. Missing columns read as NaN (``reach`` counts an episode
    whose ring step is null as never there).
    """
    from md_bench.errors import DamagedFile  # here, so this appended reader leaves the file's head alone

    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").split("\n")[:-1] if path.exists() else []
    except (OSError, UnicodeDecodeError) as error:
        raise DamagedFile(path, f"not readable ({type(error).__name__})") from None
    rows = []
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except ValueError:
            row = None
        if not isinstance(row, dict):
            raise DamagedFile(path, f"line {number} is not a JSON object", "remove that line or rerun")
        rows.append(row)
    frame = pd.DataFrame(rows)
    for column in EVAL_EPISODE_COLUMNS:
        if column not in frame:
            frame[column] = pd.Series(dtype=np.float64)
    return frame.sort_values(["step", "episode"], kind="stable").reset_index(drop=True)
