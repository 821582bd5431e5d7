"""Whether a run's replay fits this machine, checked before the run directory is made.

The memory store allocates one array per field for ``replay.capacity`` rows at start (the OS fills pages
lazily, but an allocation larger than RAM plus swap fails at once), so a capacity far beyond the machine
(``replay.capacity=1e15``) is refused in one line instead of a numpy allocation error. The disk store's
files are checked against the free space of the disk they go to.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np

from md_bench.errors import UserError
from md_bench.training.config import ExperimentConfig

__all__ = ["check_replay_fits", "machine_memory", "replay_bytes"]

_GIB = 2**30


def machine_memory() -> int | None:
    """RAM plus swap in bytes (None where it cannot be read)."""
    try:
        fields = {}
        for line in Path("/proc/meminfo").read_text().splitlines():
            name, _, rest = line.partition(":")
            fields[name] = int(rest.split()[0]) * 1024
        return fields["MemTotal"] + fields.get("SwapTotal", 0)
    except (OSError, KeyError, ValueError, IndexError):
        try:
            return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
        except (ValueError, OSError, AttributeError):
            return None


def replay_bytes(cfg: ExperimentConfig, obs_shape: tuple[int, ...], obs_dtype: np.dtype,
                 act_shape: tuple[int, ...], act_dtype: np.dtype) -> int:
    """Bytes of the replay arrays at ``replay.capacity`` (obs, action, reward and three flags per row)."""
    row = (int(np.prod(obs_shape)) * np.dtype(obs_dtype).itemsize
           + int(np.prod(act_shape)) * np.dtype(act_dtype).itemsize + 4 + 3)
    return int(cfg.replay.capacity) * row


def check_replay_fits(cfg: ExperimentConfig, out: Path) -> None:
    """Refuse a replay that cannot be allocated here (memory store) or stored (disk store, in ``out``)."""
    import md_envs

    env = md_envs.make(cfg.env.task, obs_type=cfg.env.obs or None)
    obs, act = env.observation_space, env.action_space
    env.close()
    need = replay_bytes(cfg, obs.shape, obs.dtype, act.shape, act.dtype)
    if cfg.replay.store == "memory":
        have = machine_memory()
        if have is not None and need > have:
            raise UserError(
                f"replay.capacity={cfg.replay.capacity} needs {need / _GIB:,.1f} GiB for the replay arrays, "
                f"more than this machine's {have / _GIB:,.1f} GiB of RAM and swap; lower replay.capacity "
                "(it counts policy steps)")
        return
    existing = Path(out).absolute()
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    free = shutil.disk_usage(existing).free
    if need > free and not (Path(out) / "replay" / "store").exists():
        raise UserError(
            f"replay.capacity={cfg.replay.capacity} with replay.store=disk needs {need / _GIB:,.1f} GiB in "
            f"{out}, more than the {free / _GIB:,.1f} GiB free there; lower replay.capacity")
