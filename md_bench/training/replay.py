"""Uniform replay over fixed-length windows, one circular stream per environment.

Rows follow the batch convention of docs/architecture.md (o_t, a_t taken at o_t, reward with o_t, flags).
Frames are stored once, as uint8, in one preallocated array per field; a batch is gathered by index, so
windows never duplicate frames in memory.

Persistence is incremental: ``flush(directory)`` writes only the rows added since the last flush, as
chunk files ``stream<i>-<first>-<end>.npz``, and a checkpoint records the row counts. ``restore`` reads the
chunks back up to those counts, so resuming neither copies the buffer into the checkpoint nor loads it
twice, and rows written after the checkpoint are dropped.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["FIELDS", "Replay"]

FIELDS = ("obs", "action", "reward", "is_first", "is_last", "is_terminal")
_CHUNK = re.compile(r"stream(\d+)-(\d+)-(\d+)\.npz$")


class Replay:
    """Circular per-stream storage with uniform sampling of ``T``-step windows."""

    def __init__(
        self,
        capacity: int,
        num_streams: int,
        obs_shape: tuple[int, ...],
        obs_dtype: np.dtype,
        action_shape: tuple[int, ...],
        action_dtype: np.dtype,
        seed: int = 0,
    ):
        self.num_streams = num_streams
        self.stream_capacity = max(1, capacity // num_streams)
        cap = (num_streams, self.stream_capacity)
        self.data: dict[str, np.ndarray] = {
            "obs": np.zeros(cap + tuple(obs_shape), obs_dtype),
            "action": np.zeros(cap + tuple(action_shape), action_dtype),
            "reward": np.zeros(cap, np.float32),
            "is_first": np.zeros(cap, bool),
            "is_last": np.zeros(cap, bool),
            "is_terminal": np.zeros(cap, bool),
        }
        self.counts = np.zeros(num_streams, np.int64)  # rows ever written per stream
        self.flushed = np.zeros(num_streams, np.int64)  # rows already on disk per stream
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        """Rows currently held (after eviction)."""
        return int(np.minimum(self.counts, self.stream_capacity).sum())

    def add(self, stream: int, row: dict[str, Any]) -> None:
        """Append one row to a stream, evicting its oldest row when full."""
        pos = self.counts[stream] % self.stream_capacity
        for key in FIELDS:
            self.data[key][stream, pos] = row[key]
        self.counts[stream] += 1

    def num_windows(self, length: int) -> np.ndarray:
        """Valid window starts per stream."""
        return np.maximum(np.minimum(self.counts, self.stream_capacity) - length + 1, 0)

    def sample(self, batch_size: int, length: int) -> dict[str, np.ndarray]:
        """A batch ``[B, T, ...]`` of windows drawn uniformly over valid starts, ``is_first[:, 0]`` set."""
        windows = self.num_windows(length)
        total = int(windows.sum())
        if total == 0:
            raise RuntimeError(f"replay holds no window of length {length} yet ({len(self)} rows)")
        flat = self.rng.integers(0, total, size=batch_size)
        stream = np.searchsorted(np.cumsum(windows), flat, side="right")
        offset = flat - (np.cumsum(windows) - windows)[stream]
        oldest = self.counts[stream] - np.minimum(self.counts[stream], self.stream_capacity)
        index = (oldest + offset)[:, None] + np.arange(length)[None]
        index %= self.stream_capacity
        batch = {key: value[stream[:, None], index] for key, value in self.data.items()}
        batch["is_first"][:, 0] = True
        return batch

    # --- persistence -------------------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """Counters and sampler RNG (the rows themselves live in the chunk files)."""
        return {"counts": self.counts.tolist(), "rng": self.rng.bit_generator.state}

    def flush(self, directory: Path) -> None:
        """Write the rows added since the last flush as chunk files, atomically."""
        directory.mkdir(parents=True, exist_ok=True)
        for s in range(self.num_streams):
            end = int(self.counts[s])
            start = max(int(self.flushed[s]), end - self.stream_capacity)
            if end > start:
                index = np.arange(start, end) % self.stream_capacity
                path = directory / f"stream{s}-{start:012d}-{end:012d}.npz"
                tmp = path.with_suffix(".tmp.npz")
                np.savez(tmp, **{k: v[s, index] for k, v in self.data.items()})
                os.replace(tmp, path)
            self.flushed[s] = end

    def prune(self, directory: Path) -> None:
        """Delete chunks whose rows are all evicted; call it only once a checkpoint no longer needs them."""
        for s in range(self.num_streams):
            for chunk, (_, last) in self._chunks(directory, s):
                if last <= self.counts[s] - self.stream_capacity:
                    chunk.unlink()

    def restore(self, directory: Path, state: dict[str, Any]) -> None:
        """Reload rows up to the checkpoint's counts; chunks written after it are trimmed or removed."""
        counts = np.asarray(state["counts"], np.int64)
        assert counts.shape == (self.num_streams,), (
            f"checkpoint has {counts.shape} streams, replay {self.num_streams}"
        )
        for s in range(self.num_streams):
            end = int(counts[s])
            for chunk, (first, last) in self._chunks(directory, s):
                if first >= end:
                    chunk.unlink()
                    continue
                with np.load(chunk) as arrays:
                    rows = {k: arrays[k] for k in FIELDS}
                if last > end:  # written after the checkpoint: keep only what the checkpoint knew
                    rows = {k: v[: end - first] for k, v in rows.items()}
                    trimmed = directory / f"stream{s}-{first:012d}-{end:012d}.npz"
                    tmp = trimmed.with_suffix(".tmp.npz")
                    np.savez(tmp, **rows)
                    os.replace(tmp, trimmed)
                    chunk.unlink()
                    last = end
                keep_from = max(first, end - self.stream_capacity)
                logical = np.arange(keep_from, last)
                for k, v in rows.items():
                    self.data[k][s, logical % self.stream_capacity] = v[keep_from - first :]
        self.counts = counts.copy()
        self.flushed = counts.copy()
        self.rng.bit_generator.state = state["rng"]

    @staticmethod
    def _chunks(directory: Path, stream: int) -> list[tuple[Path, tuple[int, int]]]:
        found = []
        for path in directory.glob(f"stream{stream}-*.npz"):
            match = _CHUNK.search(path.name)
            if match and int(match.group(1)) == stream:
                found.append((path, (int(match.group(2)), int(match.group(3)))))
        return sorted(found, key=lambda item: item[1])
