"""Uniform replay over fixed-length windows, one circular stream per environment.

Rows follow the batch convention of docs/architecture.md (o_t, a_t taken at o_t, reward with o_t, flags).
Frames are stored once, as uint8, in one preallocated array per field; a batch is gathered by index, so
windows never duplicate frames in memory.

Two stores, one layout (``replay.store``):

- ``memory``: RAM arrays (allocated lazily by the OS, so RAM grows as rows arrive). Persistence is
  incremental: ``flush(directory)`` writes only the rows added since the last flush, as chunk files
  ``stream<i>-<first>-<end>.npz``, and a checkpoint records the row counts. ``restore`` reads the chunks back
  up to those counts, so resuming neither copies the buffer into the checkpoint nor loads it twice, and
  rows written after the checkpoint are dropped.
- ``disk``: the arrays are memory-mapped ``.npy`` files in ``<directory>/store/`` (the OS page cache holds
  what is hot; RAM is not reserved). ``flush`` only syncs the maps, ``restore`` only sets the counts: nothing
  is copied or read back. Each stream keeps ``slack`` rows beyond its capacity so that rows written after a
  checkpoint (and before a crash) overwrite only rows the checkpoint had already evicted; a stored logical
  row index per row detects the rare case where more than ``slack`` were written, and the overwritten
  oldest rows are then left out of sampling (``floor``) instead of being sampled as the wrong steps.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from md_bench.atomic import save_npz_atomic
from md_bench.errors import DamagedFile, first_line

__all__ = ["FIELDS", "STORES", "Replay", "read_rows"]

FIELDS = ("obs", "action", "reward", "is_first", "is_last", "is_terminal")
STORES = ("memory", "disk")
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
        store: str = "memory",
        directory: Path | None = None,
        slack: int = 0,
    ):
        if store not in STORES:
            raise ValueError(f"unknown replay store {store!r}; allowed: {', '.join(STORES)}")
        if store == "disk" and directory is None:
            raise ValueError("the disk store needs a directory for its memory-mapped files")
        self.store = store
        self.num_streams = num_streams
        self.stream_capacity = max(1, capacity // num_streams)
        # Physical rows per stream: the ring's modulus. Only the disk store keeps slack (see module doc).
        self.rows_per_stream = self.stream_capacity + (max(0, slack) if store == "disk" else 0)
        cap = (num_streams, self.rows_per_stream)
        layout = {
            "obs": (cap + tuple(obs_shape), obs_dtype),
            "action": (cap + tuple(action_shape), action_dtype),
            "reward": (cap, np.float32),
            "is_first": (cap, bool),
            "is_last": (cap, bool),
            "is_terminal": (cap, bool),
        }
        if store == "memory":
            self.data: dict[str, np.ndarray] = {k: np.zeros(shape, dt) for k, (shape, dt) in layout.items()}
            self.index: np.ndarray | None = None
        else:
            folder = Path(directory) / "store"
            self.data = {k: _open_map(folder / f"{k}.npy", shape, dt) for k, (shape, dt) in layout.items()}
            self.index = _open_map(folder / "index.npy", cap, np.int64, fill=-1)
        self.counts = np.zeros(num_streams, np.int64)  # rows ever written per stream
        self.flushed = np.zeros(num_streams, np.int64)  # rows already on disk per stream
        self.floor = np.zeros(num_streams, np.int64)  # no row below this is sampled (lost rows, disk store)
        self.rng = np.random.default_rng(seed)
        # Favoured rows (``favour``): a predicate on a row's observation marks rows, and a share of every
        # batch's windows is drawn among windows that contain one. Off (None) by default.
        self.flag: Any = None
        self.favour_fraction = 0.0
        self.flags = np.zeros((num_streams, self.rows_per_stream), bool)

    def favour(self, predicate: Any, fraction: float) -> None:
        """Draw ``fraction`` of each batch's windows among windows holding a row where ``predicate(obs)``.

        ``predicate`` maps observations [N, ...] to bools [N]. The flags are a pure function of the stored
        observations, so they are recomputed, not saved (``restore`` marks the reloaded rows again); the
        sampler's RNG is the replay's own, so a resumed run draws the same batches.
        """
        if not 0.0 <= fraction <= 1.0:
            raise ValueError(f"favour fraction must lie in [0, 1], got {fraction!r}")
        self.flag, self.favour_fraction = predicate, float(fraction)
        self._mark_all()

    def _mark_all(self) -> None:
        if self.flag is None:
            return
        for s in range(self.num_streams):
            logical = np.arange(self.oldest()[s], self.counts[s])
            pos = logical % self.rows_per_stream
            self.flags[s] = False
            if pos.size:
                self.flags[s, pos] = np.asarray(self.flag(np.asarray(self.data["obs"][s, pos])), bool)

    def nbytes(self) -> int:
        """Bytes the store's arrays take when full (RAM for memory, file size for disk)."""
        arrays = list(self.data.values()) + ([self.index] if self.index is not None else [])
        return int(sum(a.nbytes for a in arrays))

    def oldest(self) -> np.ndarray:
        """Logical index of the oldest sampled row per stream."""
        return np.maximum(self.counts - self.stream_capacity, np.maximum(self.floor, 0))

    def __len__(self) -> int:
        """Rows currently held (after eviction)."""
        return int((self.counts - self.oldest()).sum())

    def add(self, stream: int, row: dict[str, Any]) -> None:
        """Append one row to a stream, evicting its oldest row when full."""
        pos = self.counts[stream] % self.rows_per_stream
        for key in FIELDS:
            self.data[key][stream, pos] = row[key]
        if self.index is not None:  # written last: a torn row keeps its old index and is not trusted
            self.index[stream, pos] = self.counts[stream]
        if self.flag is not None:
            self.flags[stream, pos] = bool(self.flag(np.asarray(row["obs"])[None])[0])
        self.counts[stream] += 1

    def num_windows(self, length: int) -> np.ndarray:
        """Valid window starts per stream."""
        return np.maximum(self.counts - self.oldest() - length + 1, 0)

    def sample(
        self, batch_size: int, length: int, rng: np.random.Generator | None = None
    ) -> dict[str, np.ndarray]:
        """A batch ``[B, T, ...]`` of windows drawn uniformly over valid starts, ``is_first[:, 0]`` set.

        ``rng`` replaces the replay's own generator (videos draw with their own, so that turning them on
        does not change which batches training sees).
        """
        rng = self.rng if rng is None else rng
        windows = self.num_windows(length)
        total = int(windows.sum())
        if total == 0:
            raise RuntimeError(f"replay holds no window of length {length} yet ({len(self)} rows)")
        flat = rng.integers(0, total, size=batch_size)
        stream = np.searchsorted(np.cumsum(windows), flat, side="right")
        offset = flat - (np.cumsum(windows) - windows)[stream]
        start = self.oldest()[stream] + offset
        if self.flag is not None and self.favour_fraction > 0:
            self._favoured_starts(stream, start, length, rng)
        index = (start[:, None] + np.arange(length)[None]) % self.rows_per_stream
        batch = {key: value[stream[:, None], index] for key, value in self.data.items()}
        batch["is_first"][:, 0] = True
        return batch

    def _favoured_starts(self, stream: np.ndarray, start: np.ndarray, length: int,
                         rng: np.random.Generator) -> None:
        """Replace the first ``favour_fraction`` of the windows by windows around favoured rows (in place).

        A favoured row is drawn uniformly among those held, then a valid window start uniformly among the
        ``length`` starts whose window contains it; without favoured rows the uniform windows stay.
        """
        oldest = self.oldest()
        held = [np.arange(oldest[s], self.counts[s]) for s in range(self.num_streams)]
        rows = [logical[self.flags[s, logical % self.rows_per_stream]] for s, logical in enumerate(held)]
        owner = np.concatenate([np.full(len(r), s) for s, r in enumerate(rows)])
        flagged = np.concatenate(rows)
        n = int(round(self.favour_fraction * len(start)))
        if not flagged.size or n == 0:
            return
        for k, r in enumerate(rng.integers(0, flagged.size, size=n)):
            s, j = int(owner[r]), int(flagged[r])
            low = max(int(oldest[s]), j - length + 1)
            high = min(j, int(self.counts[s]) - length)
            if high < low:  # the row sits in a stretch shorter than a window: keep the uniform one
                continue
            stream[k], start[k] = s, rng.integers(low, high + 1)

    # --- persistence -------------------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """Counters and sampler RNG (the rows themselves live in the chunk files or the mapped store)."""
        return {
            "counts": self.counts.tolist(),
            "floor": self.floor.tolist(),
            "store": self.store,
            "rng": self.rng.bit_generator.state,
        }

    def flush(self, directory: Path) -> None:
        """Make every row so far durable: chunk files of the new rows (memory) or an msync (disk)."""
        if self.store == "disk":
            for array in [*self.data.values(), self.index]:
                array.flush()
            self.flushed = self.counts.copy()
            return
        directory.mkdir(parents=True, exist_ok=True)
        for s in range(self.num_streams):
            end = int(self.counts[s])
            start = max(int(self.flushed[s]), end - self.stream_capacity)
            if end > start:
                index = np.arange(start, end) % self.rows_per_stream
                path = directory / f"stream{s}-{start:012d}-{end:012d}.npz"
                save_npz_atomic(path, **{k: v[s, index] for k, v in self.data.items()})
            self.flushed[s] = end

    def prune(self, directory: Path, counts: np.ndarray | None = None) -> None:
        """Delete chunks whose rows are all evicted at ``counts`` (default: now).

        The loop passes the previous checkpoint's counts, so ``checkpoint.old`` can still be resumed.
        """
        if self.store == "disk":
            return
        counts = self.counts if counts is None else np.asarray(counts, np.int64)
        for s in range(self.num_streams):
            for chunk, (_, last) in self._chunks(directory, s):
                if last <= counts[s] - self.stream_capacity:
                    chunk.unlink()

    @staticmethod
    def clear(directory: Path, temporary_only: bool = False) -> None:
        """Delete the chunk files (a fresh start), or only the half-written ones a kill left behind."""
        for path in directory.glob(".stream*.npz"):  # atomic writes' temporary names
            path.unlink()
        if not temporary_only:
            for path in directory.glob("stream*.npz"):
                path.unlink()

    def restore(self, directory: Path, state: dict[str, Any]) -> None:
        """Reload rows up to the checkpoint's counts; chunks written after it are trimmed or removed.

        Every chunk is read (and every row the checkpoint holds found) before any file changes; a missing
        row or an unreadable chunk raises ``DamagedFile`` naming it. The disk store reads nothing back: it
        checks the stored row indices of the window the checkpoint holds and raises ``floor`` above any row
        that was overwritten after the checkpoint.
        """
        counts = np.asarray(state["counts"], np.int64)
        assert counts.shape == (self.num_streams,), (
            f"checkpoint has {counts.shape} streams, replay {self.num_streams}"
        )
        saved_store = state.get("store", "memory")
        assert saved_store == self.store, f"checkpoint used the {saved_store} store, this replay {self.store}"
        self.floor = np.asarray(state.get("floor", [0] * self.num_streams), np.int64)
        if self.store == "disk":
            self.counts = counts.copy()
            self.floor = np.maximum(self.floor, self._first_intact())
            self.flushed = counts.copy()
            self.rng.bit_generator.state = state["rng"]
            self._mark_all()
            return
        self.clear(directory, temporary_only=True)
        loaded, changes = [], []
        for s in range(self.num_streams):
            end = int(counts[s])
            need = max(0, end - self.stream_capacity, int(self.floor[s]))  # the oldest row sampled
            covered = need
            for chunk, (first, last) in self._chunks(directory, s):
                if first >= end:
                    changes.append((chunk, None))
                    continue
                if last <= need:  # evicted rows a prune has not removed yet
                    continue
                if first > covered:
                    break
                rows = _read_chunk(chunk, last - first)
                if last > end:  # written after the checkpoint: keep only what the checkpoint knew
                    rows = {k: v[: end - first] for k, v in rows.items()}
                    changes.append((chunk, (directory / f"stream{s}-{first:012d}-{end:012d}.npz", rows)))
                    last = end
                loaded.append((s, first, last, rows))
                covered = max(covered, last)
            if covered < end:
                raise DamagedFile(directory / f"stream{s}-{covered:012d}-{end:012d}.npz",
                                  f"missing: the checkpoint holds rows {covered}-{end} of stream {s} and no "
                                  "chunk file has them")
        for chunk, trimmed in changes:
            if trimmed is not None:
                save_npz_atomic(trimmed[0], **trimmed[1])
            chunk.unlink()
        for s, first, last, rows in loaded:
            keep_from = max(first, int(counts[s]) - self.stream_capacity)
            logical = np.arange(keep_from, last)
            for k, v in rows.items():
                self.data[k][s, logical % self.rows_per_stream] = v[keep_from - first :]
        self.counts = counts.copy()
        self.flushed = counts.copy()
        self.rng.bit_generator.state = state["rng"]
        self._mark_all()

    def _first_intact(self) -> np.ndarray:
        """Per stream, the oldest logical row from which every held row still carries its own index."""
        first = self.oldest().copy()
        for s in range(self.num_streams):
            logical = np.arange(first[s], self.counts[s])
            stored = np.asarray(self.index[s, logical % self.rows_per_stream])
            wrong = np.flatnonzero(stored != logical)
            if wrong.size:
                first[s] = logical[wrong[-1]] + 1
        return first

    @staticmethod
    def _chunks(directory: Path, stream: int) -> list[tuple[Path, tuple[int, int]]]:
        found = []
        for path in directory.glob(f"stream{stream}-*.npz"):
            match = _CHUNK.search(path.name)
            if match and int(match.group(1)) == stream:
                found.append((path, (int(match.group(2)), int(match.group(3)))))
        return sorted(found, key=lambda item: item[1])


def read_rows(directory: Path, counts: list[int] | np.ndarray) -> list[dict[str, np.ndarray]]:
    """Every row a memory-store checkpoint holds, per stream, in order (read-only: no file changes).

    For offline analyses of a run's experience (the study's precondition check); rows written after the
    checkpoint are left out, and evicted rows are simply absent (the first chunk read starts the stream).
    """
    streams = []
    for s, end in enumerate(np.asarray(counts, np.int64)):
        parts = []
        for chunk, (first, last) in Replay._chunks(Path(directory), s):
            if first >= end:
                continue
            rows = _read_chunk(chunk, last - first)
            parts.append({k: v[: int(end) - first] for k, v in rows.items()})
        streams.append({k: np.concatenate([p[k] for p in parts]) for k in FIELDS} if parts else {})
    return streams


def _read_chunk(path: Path, rows: int) -> dict[str, np.ndarray]:
    """One chunk file's fields, checked to hold ``rows`` rows; ``DamagedFile`` when it does not read."""
    try:
        with np.load(path) as arrays:
            data = {k: arrays[k] for k in FIELDS}
    except KeyError as error:
        raise DamagedFile(path, f"not a replay chunk (no field {error})") from None
    except Exception as error:  # numpy, zipfile and pickle raise their own kinds for a torn file
        raise DamagedFile(path, f"not a readable replay chunk ({first_line(error)})") from None
    wrong = {k: len(v) for k, v in data.items() if len(v) != rows}
    if wrong:
        raise DamagedFile(path, f"holds {min(wrong.values())} rows, its name says {rows}")
    return data


def _open_map(path: Path, shape: tuple[int, ...], dtype: Any, fill: int | None = None) -> np.memmap:
    """An ``.npy`` memory map of ``shape``: reopened when it exists with that layout, else created sparse."""
    path.parent.mkdir(parents=True, exist_ok=True)
    dtype = np.dtype(dtype)
    if path.exists():
        try:
            array = np.load(path, mmap_mode="r+")
        except ValueError:
            array = None
        if array is not None and array.shape == tuple(shape) and array.dtype == dtype:
            return array
        del array
    array = np.lib.format.open_memmap(path, mode="w+", dtype=dtype, shape=tuple(shape))
    if fill is not None:
        array[:] = fill
    return array
