"""Atomic checkpoints: a complete new directory replaces the old one by rename, or nothing changes.

``checkpoint/`` holds ``agent.pt`` (networks, optimisers, normalisers, counters of the agent),
``rng.pt`` (torch, numpy and Python RNG states) and ``state.json`` (loop counters, replay counts, the
size of every log). The replay rows live in ``replay/`` (chunk files, or the disk store's memory-mapped
arrays) that the checkpoint references by row counts; the checkpoint never copies them.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import torch

from md_bench.training.run_dir import RunDir

__all__ = ["Checkpoint", "is_checkpoint", "load_checkpoint", "read_checkpoint", "save_checkpoint"]


class Checkpoint(dict):
    """What a checkpoint holds: keys ``agent``, ``rng`` and ``state``."""


def save_checkpoint(
    run: RunDir, agent_state: dict[str, Any], rng: dict[str, Any], state: dict[str, Any]
) -> None:
    """Write a checkpoint next to the current one, then swap it in by renaming."""
    tmp = run.path / "checkpoint.tmp"
    old = run.path / "checkpoint.old"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    torch.save(agent_state, tmp / "agent.pt")
    torch.save(rng, tmp / "rng.pt")
    with open(tmp / "state.json", "w") as handle:
        json.dump(state, handle, indent=2, sort_keys=True)
        handle.flush()
        os.fsync(handle.fileno())
    shutil.rmtree(old, ignore_errors=True)
    if run.checkpoint.exists():
        os.replace(run.checkpoint, old)
    os.replace(tmp, run.checkpoint)
    shutil.rmtree(old, ignore_errors=True)


def is_checkpoint(path: Path) -> bool:
    """Whether ``path`` is a complete checkpoint directory."""
    return all((Path(path) / name).exists() for name in ("agent.pt", "rng.pt", "state.json"))


def read_checkpoint(path: Path, map_location: str | torch.device = "cpu") -> Checkpoint:
    """One checkpoint directory (``checkpoint/`` of a run, or a copy of it)."""
    path = Path(path)
    return Checkpoint(
        agent=torch.load(path / "agent.pt", map_location=map_location, weights_only=False),
        rng=torch.load(path / "rng.pt", weights_only=False),
        state=json.loads((path / "state.json").read_text()),
    )


def load_checkpoint(run: RunDir, map_location: str | torch.device = "cpu") -> Checkpoint | None:
    """The newest complete checkpoint (``checkpoint.old`` if a crash came between the two renames)."""
    for path in (run.checkpoint, run.path / "checkpoint.old"):
        if is_checkpoint(path):
            return read_checkpoint(path, map_location)
    return None
