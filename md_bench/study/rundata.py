"""What the study reads from a run directory: its status, training episodes, evaluations and start snapshots.

Only files: run.json, episodes.jsonl, eval.csv and starts/update_*.npz (never checkpoints, never torch).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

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


def _read_episodes(path: Path) -> pd.DataFrame:
    rows = []
    if path.exists():
        for line in path.read_text().splitlines():
            if line.strip():
                rows.append(json.loads(line))
    frame = pd.DataFrame(rows)
    for column in EPISODE_COLUMNS:
        if column not in frame:
            frame[column] = pd.Series(dtype=np.float64)
    return frame[list(EPISODE_COLUMNS)].sort_values("step", kind="stable").reset_index(drop=True)


def read_run(algo: str, seed: int, path: Path, budget: int) -> RunData:
    """Read the run in ``path``; a directory without run.json reads as status ``missing``."""
    path = Path(path)
    try:
        meta = json.loads((path / "run.json").read_text())
    except (OSError, ValueError):
        meta = {"status": "missing"}
    evals = pd.read_csv(path / "eval.csv") if (path / "eval.csv").exists() else pd.DataFrame(
        columns=["step", "return", "episodes"])
    snapshots = tuple(sorted((path / "starts").glob("update_*.npz")))
    return RunData(algo, seed, path, str(meta.get("status", "missing")), int(meta.get("budget", budget)),
                   int(meta.get("env_steps", 0)), _read_episodes(path / "episodes.jsonl"), evals, snapshots)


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
