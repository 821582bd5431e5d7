"""Replay sampling time per batch (16 x 64 of 64x64x3 uint8) for the memory and disk stores, and their size.

    python benchmarks/bench_replay.py                             # memory 100k, 300k; disk 100k, 1M
    python benchmarks/bench_replay.py --memory 100000,1000000     # 1M in RAM needs ~12.4 GB free
    python benchmarks/bench_replay.py --update-preset small       # also time one update at preset small

Each (store, size) runs in its own process, so its RSS is its own. The buffer is filled by writing rows
straight into the store's arrays in blocks of 8,192 rows, each followed by ``flush`` as at a checkpoint
(the memory store writes its chunk files, the disk store syncs its maps); ``Replay.add`` is timed
separately, on 5,000 rows. Every 64th frame is random pixels, the others a cheap pattern (the content does
not change the timing).
Sampling is timed for ``--batches`` batches after ``--warmup`` ones (median and 90th percentile per batch).
For the disk store the first batches are also timed "cold": its file pages are first dropped from the
page cache with ``posix_fadvise(DONTNEED)`` (only this benchmark's file; nothing system-wide).
RAM is the process's anonymous RSS (``RssAnon``: what the store cannot give back) and its file-backed RSS
(``RssFile``: page cache mapped by the disk store, reclaimable); disk is the blocks the files occupy.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

OBS, ACTION, BATCH, LENGTH = (64, 64, 3), (6,), 16, 64


def _status_kb(key: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    return 0


def _disk_bytes(folder: Path) -> int:
    return sum(p.stat().st_blocks * 512 for p in folder.rglob("*") if p.is_file())


def _fill(replay: Any, folder: Path, rows: int, block: int = 8192) -> None:
    import numpy as np

    rng = np.random.default_rng(0)
    noise = rng.integers(0, 256, (block,) + OBS, dtype=np.uint8)
    for start in range(0, rows, block):
        n = min(block, rows - start)
        step = (np.arange(start, start + n) % 256).astype(np.uint8)[:, None, None, None]
        obs = np.broadcast_to(step, (n,) + OBS).copy()
        obs[::64] = noise[: len(obs[::64])]
        replay.data["obs"][0, start : start + n] = obs
        replay.data["action"][0, start : start + n] = rng.uniform(-1, 1, (n,) + ACTION)
        replay.data["reward"][0, start : start + n] = rng.normal(size=n)
        replay.data["is_first"][0, start : start + n] = False
        if replay.index is not None:
            replay.index[0, start : start + n] = np.arange(start, start + n)
        replay.counts[0] = start + n
        replay.flush(folder)  # as the loop does at each checkpoint: memory writes chunk files, disk syncs


def _time_batches(replay: Any, count: int) -> list[float]:
    times = []
    for _ in range(count):
        start = time.perf_counter()
        replay.sample(BATCH, LENGTH)
        times.append(time.perf_counter() - start)
    return times


def worker(store: str, rows: int, batches: int, warmup: int) -> dict[str, Any]:
    """Figures of one (store, size) in this process."""
    import numpy as np

    from md_bench.training.replay import Replay

    folder = Path(tempfile.mkdtemp(prefix=f"bench_replay_{store}_", dir=os.environ.get("BENCH_DIR")))
    try:
        anon0 = _status_kb("RssAnon")
        replay = Replay(rows, 1, OBS, np.uint8, ACTION, np.float32, seed=0, store=store,
                        directory=folder if store == "disk" else None)
        start = time.perf_counter()
        _fill(replay, folder, rows)
        fill_s = time.perf_counter() - start
        out: dict[str, Any] = {"store": store, "rows": rows, "fill_s": fill_s, "nbytes": replay.nbytes()}
        if store == "disk":
            fd = os.open(folder / "store" / "obs.npy", os.O_RDONLY)
            os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
            os.close(fd)
            out["cold"] = _time_batches(replay, 5)
        _time_batches(replay, warmup)
        times = _time_batches(replay, batches)
        out.update(
            median_ms=1000 * statistics.median(times),
            p90_ms=1000 * sorted(times)[int(0.9 * (len(times) - 1))],
            rss_anon_gb=(_status_kb("RssAnon") - anon0) / 2**20,
            rss_file_gb=_status_kb("RssFile") / 2**20,
            disk_gb=_disk_bytes(folder) / 2**30,
        )
        row = {"obs": np.zeros(OBS, np.uint8), "action": np.zeros(ACTION, np.float32), "reward": 0.0,
               "is_first": False, "is_last": False, "is_terminal": False}
        start = time.perf_counter()
        for _ in range(5000):
            replay.add(0, row)
        out["add_us"] = 1e6 * (time.perf_counter() - start) / 5000
        return out
    finally:
        import shutil

        shutil.rmtree(folder, ignore_errors=True)


def _run(spec: dict[str, Any]) -> dict[str, Any]:
    cmd = [sys.executable, __file__, "--worker", json.dumps(spec)]
    done = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def _update_seconds(preset: str) -> str:
    cmd = [sys.executable, str(Path(__file__).with_name("bench_update.py")), "--presets", preset,
           "--precision", "fp32,bf16", "--updates", "2", "--warmup", "1"]
    lines = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.splitlines()
    return "\n".join(line for line in lines if preset in line.split()[:2] or "s/update" in line)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--memory", default="100000,300000", help="sizes (rows) for the memory store")
    parser.add_argument("--disk", default="100000,1000000", help="sizes (rows) for the disk store")
    parser.add_argument("--batches", type=int, default=50)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--update-preset", default="", help="also time updates at this preset (bench_update)")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(**json.loads(args.worker))))
        return
    print(f"batch {BATCH} x {LENGTH} of {OBS} uint8 + {ACTION} float32 actions; {args.warmup} warm-up + "
          f"{args.batches} timed batches; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    print(f"{'store':6} {'rows':>9} {'ms/batch':>9} {'p90 ms':>7} {'cold ms':>8} {'add us':>7} "
          f"{'full GB':>8} {'RAM anon GB':>11} {'RAM file GB':>11} {'disk GB':>8} {'fill s':>7}")
    results = []
    for store, sizes in (("memory", args.memory), ("disk", args.disk)):
        for rows in [int(float(s)) for s in sizes.split(",") if s]:
            r = _run({"store": store, "rows": rows, "batches": args.batches, "warmup": args.warmup})
            results.append(r)
            cold = f"{1000 * statistics.median(r['cold']):8.1f}" if "cold" in r else f"{'-':>8}"
            print(f"{store:6} {rows:9,d} {r['median_ms']:9.2f} {r['p90_ms']:7.2f} {cold} {r['add_us']:7.1f} "
                  f"{r['nbytes'] / 2**30:8.2f} {r['rss_anon_gb']:11.2f} {r['rss_file_gb']:11.2f} "
                  f"{r['disk_gb']:8.2f} {r['fill_s']:7.1f}", flush=True)
    per_row = {r["store"]: r["nbytes"] / r["rows"] for r in results}
    for store, size in per_row.items():
        print(f"{store}: {size:,.0f} bytes per row -> {size * 1e6 / 2**30:.2f} GiB for 1M rows "
              f"({'RAM' if store == 'memory' else 'disk, plus the checkpoint slack rows'})")
    print(f"load average at the end: {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    if args.update_preset:
        print(f"\nupdate time (benchmarks/bench_update.py --presets {args.update_preset} --updates 2):")
        print(_update_seconds(args.update_preset))


if __name__ == "__main__":
    main()
