"""Atomic checkpoints: a complete new directory replaces the old one by rename, or nothing changes.

``checkpoint/`` holds ``agent.pt`` (networks, optimisers, normalisers, counters of the agent),
``rng.pt`` (torch, numpy and Python RNG states) and ``state.json`` (loop counters, replay counts, the
size of every log). The replay rows live in ``replay/`` (chunk files, or the disk store's memory-mapped
arrays) that the checkpoint references by row counts; the checkpoint never copies them.

The previous checkpoint stays in ``checkpoint.old/``: when ``checkpoint/`` is damaged (a truncated copy,
a disk error), or the logs no longer hold the rows it counts, a resume falls back to it and says so,
instead of losing the run.

Both torch files load with ``weights_only=True``: a run directory is data, and unpickling arbitrary objects
from it could run code. The RNG states are stored as tensors, lists and ints for that reason. A checkpoint
that needs full unpickling (one written before this, or one altered) is refused unless the user says the
directory is trusted (``MD_BENCH_TRUST_CHECKPOINT=1``), and then loads after a warning.
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from md_bench.errors import DamagedFile, UserError, first_line
from md_bench.training.run_dir import (
    CHECKPOINT_FILES,
    RunDir,
    is_checkpoint,
    read_checkpoint_state,
    restart_remedy,
)

__all__ = [
    "TRUST_ENV",
    "Checkpoint",
    "Found",
    "UntrustedCheckpoint",
    "find_checkpoint",
    "find_resumable",
    "is_checkpoint",
    "promote_old",
    "read_checkpoint",
    "save_checkpoint",
]


#: Set to 1 to load checkpoints that need full unpickling (older md-bench ones) from directories you trust.
TRUST_ENV = "MD_BENCH_TRUST_CHECKPOINT"


class UntrustedCheckpoint(UserError):
    """A checkpoint file holds pickled objects beyond tensors and plain values, and nobody vouched for it.

    Not a ``DamagedFile``: the file reads, so no fallback to ``checkpoint.old/`` hides the question.
    """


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


def _unsafe_detail(error: pickle.UnpicklingError) -> str:
    """What torch's weights-only loader refused, from its long message (e.g. ``Unsupported global: ...``)."""
    for line in str(error).splitlines():
        if "error:" in line:
            return line.split("error:", 1)[1].strip().split(". ")[0].rstrip(".")[:120]
    return first_line(error)[:120]


def _torch_load(path: Path, map_location: str | torch.device) -> Any:
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as error:  # the weights-only loader refused an object: not a torn file
        refused = error
    except Exception as error:  # torch, zipfile and pickle each raise their own kind for a torn file
        raise DamagedFile(path, f"not a readable torch file ({first_line(error)})") from None
    detail = _unsafe_detail(refused)
    if os.environ.get(TRUST_ENV) != "1":
        raise UntrustedCheckpoint(
            f"{path}: holds pickled objects beyond tensors and plain values ({detail}), and loading it could "
            f"run code; it is from an older md-bench or was altered: if you trust this run directory, rerun "
            f"with {TRUST_ENV}=1 (a resumed run writes its next checkpoint in the safe format)"
        )
    print(f"md-bench: warning: {path}: loading pickled objects ({detail}) because {TRUST_ENV}=1; this can "
          "run code", file=sys.stderr, flush=True)
    try:
        return torch.load(path, map_location=map_location, weights_only=False)
    except Exception as error:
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


def find_resumable(run: RunDir, map_location: str | torch.device = "cpu") -> Found | None:
    """The checkpoint a resume continues from: ``find_checkpoint``'s, if the logs hold what it recorded.

    A log shorter than the size the checkpoint recorded, or whose recorded size does not end a row, would
    be continued from torn bytes: then ``checkpoint.old/`` is used if the logs agree with it (``problem``
    says what was wrong), else ``DamagedFile`` names the log.
    """
    found = find_checkpoint(run, map_location)
    if found is None:
        return None
    torn = run.torn_log(found.checkpoint["state"]["logs"], f"{found.path.name}/state.json")
    if torn is None:
        return found
    more = "no checkpoint.old/ to fall back to"
    if found.path == run.checkpoint and run.checkpoint_old.exists():
        more = "checkpoint.old/ does not read either"
        try:
            old = read_checkpoint(run.checkpoint_old, map_location)
        except DamagedFile:
            old = None
        if old is not None:
            older = run.torn_log(old["state"]["logs"], "checkpoint.old/state.json")
            if older is None:
                return Found(old, run.checkpoint_old, torn)
            more = f"checkpoint.old/ does not fit either: {older.problem}"
    elif found.path == run.checkpoint_old:
        more = f"checkpoint/ does not read either ({found.problem.problem if found.problem else 'missing'})"
    raise DamagedFile(torn.path, f"{torn.problem}; {more}", restart_remedy(run.path))


def promote_old(run: RunDir, found: Found) -> str:
    """Make a ``checkpoint.old/`` a resume fell back to the current one; the damaged one is kept aside.

    Returns the line that tells the user what happened.
    """
    assert found.problem is not None and found.path == run.checkpoint_old
    note = f"{found.problem}"
    if run.checkpoint.exists():
        aside = run.path / f"checkpoint.damaged-{time.strftime('%Y%m%d-%H%M%S')}"
        os.replace(run.checkpoint, aside)
        note += f"; moved checkpoint/ to {aside.name}/"
    os.replace(run.checkpoint_old, run.checkpoint)
    found.path = run.checkpoint
    return f"{note}; resuming from checkpoint.old/ at {found.env_steps} env steps instead"
