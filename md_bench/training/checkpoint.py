"""Atomic checkpoints: a complete new directory replaces the old one by rename, or nothing changes.

``checkpoint/`` holds ``agent.pt`` (networks, optimisers, normalisers, counters of the agent),
``rng.pt`` (torch, numpy and Python RNG states) and ``state.json`` (loop counters, replay counts, the
size of every log). The replay rows live in ``replay/`` (chunk files, or the disk store's memory-mapped
arrays) that the checkpoint references by row counts; the checkpoint never copies them.

The previous checkpoint stays in ``checkpoint.old/``: when ``checkpoint/`` is damaged (a truncated copy,
a disk error) the run falls back to it and says so, instead of losing the run.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from md_bench.errors import DamagedFile, first_line
from md_bench.training.run_dir import (
    CHECKPOINT_FILES,
    RunDir,
    is_checkpoint,
    read_checkpoint_state,
    restart_remedy,
)

__all__ = [
    "Checkpoint",
    "Found",
    "find_checkpoint",
    "is_checkpoint",
    "promote_old",
    "read_checkpoint",
    "save_checkpoint",
]


class Checkpoint(dict):
    """What a checkpoint holds: keys ``agent``, ``rng`` and ``state``."""


@dataclass
class Found:
    """The checkpoint a resume or an evaluation uses, where it came from, and why if not ``checkpoint/``."""

    checkpoint: Checkpoint
    path: Path
    problem: DamagedFile | None = None  # what was wrong with checkpoint/ when checkpoint.old/ is used

    @property
    def env_steps(self) -> int:
        """The env step the checkpoint was written at."""
        return int(self.checkpoint["state"]["counters"]["env_steps"])


def _save_synced(path: Path, write: Callable[[Any], None]) -> None:
    with open(path, "wb") as handle:
        write(handle)
        handle.flush()
        os.fsync(handle.fileno())


def save_checkpoint(
    run: RunDir, agent_state: dict[str, Any], rng: dict[str, Any], state: dict[str, Any]
) -> None:
    """Write a checkpoint next to the current one, then swap it in by renaming (the current one -> old)."""
    tmp = run.path / "checkpoint.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    _save_synced(tmp / "agent.pt", lambda handle: torch.save(agent_state, handle))
    _save_synced(tmp / "rng.pt", lambda handle: torch.save(rng, handle))
    text = json.dumps(state, indent=2, sort_keys=True).encode()
    _save_synced(tmp / "state.json", lambda handle: handle.write(text))
    if is_checkpoint(run.checkpoint):  # a damaged or partial checkpoint/ never replaces a whole old one
        shutil.rmtree(run.checkpoint_old, ignore_errors=True)
        os.replace(run.checkpoint, run.checkpoint_old)
    else:
        shutil.rmtree(run.checkpoint, ignore_errors=True)
    os.replace(tmp, run.checkpoint)


def _torch_load(path: Path, map_location: str | torch.device) -> Any:
    try:
        return torch.load(path, map_location=map_location, weights_only=False)
    except Exception as error:  # torch, zipfile and pickle each raise their own kind for a torn file
        raise DamagedFile(path, f"not a readable torch file ({first_line(error)})") from None


def read_checkpoint(path: Path, map_location: str | torch.device = "cpu") -> Checkpoint:
    """One checkpoint directory (``checkpoint/`` of a run, or a copy); a bad file raises ``DamagedFile``."""
    path = Path(path)
    for name in CHECKPOINT_FILES:
        if not (path / name).is_file():
            raise DamagedFile(path / name, "missing")
    return Checkpoint(
        state=read_checkpoint_state(path / "state.json"),
        rng=_torch_load(path / "rng.pt", "cpu"),
        agent=_torch_load(path / "agent.pt", map_location),
    )


def find_checkpoint(run: RunDir, map_location: str | torch.device = "cpu") -> Found | None:
    """The newest checkpoint that reads: ``checkpoint/``, else ``checkpoint.old/`` (with what was wrong).

    None when neither exists (the caller checks run.json for steps that should have one); ``DamagedFile``
    when one exists and none reads.
    """
    problems: list[DamagedFile] = []
    for path in (run.checkpoint, run.checkpoint_old):
        if not path.exists():
            continue
        try:
            ckpt = read_checkpoint(path, map_location)
        except DamagedFile as error:
            problems.append(error)
            continue
        problem = None
        if path == run.checkpoint_old:
            problem = problems[0] if problems else DamagedFile(run.checkpoint, "missing")
        return Found(ckpt, path, problem)
    if not problems:
        return None
    first = problems[0]
    if len(problems) == 2:
        more = "checkpoint.old/ does not read either"
    elif first.path.parent == run.checkpoint:
        more = "no checkpoint.old/ to fall back to"
    else:
        more = "checkpoint/ is missing"
    raise DamagedFile(first.path, f"{first.problem} ({more})", restart_remedy(run.path))


def promote_old(run: RunDir, found: Found) -> str:
    """Make a ``checkpoint.old/`` a resume fell back to the current one; the damaged one is kept aside.

    Returns the line that tells the user what happened.
    """
    assert found.problem is not None and found.path == run.checkpoint_old
    note = f"{found.problem}"
    if run.checkpoint.exists():
        aside = run.path / f"checkpoint.damaged-{time.strftime('%Y%m%d-%H%M%S')}"
        os.replace(run.checkpoint, aside)
        note += f"; moved it to {aside.name}/"
    os.replace(run.checkpoint_old, run.checkpoint)
    found.path = run.checkpoint
    return f"{note}; resuming from checkpoint.old/ at {found.env_steps} env steps instead"
