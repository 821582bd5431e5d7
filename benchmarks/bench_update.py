"""Seconds per training update on CPU of any registered agent, and the figures of docs/backbone.md.

    python benchmarks/bench_update.py                                   # small and paper, fp32 and bf16
    python benchmarks/bench_update.py --presets small --precision fp32 --updates 5
    python benchmarks/bench_update.py --threads 2 --batch 16 --length 64
    python benchmarks/bench_update.py --presets small --precision fp32 --algos dreamerv3,plan2explore
    python benchmarks/bench_update.py --presets reference --precision fp32 --algos dreamerv3,dreamerv2,md

One update = world-model step on a random replay batch (64x64x3 uint8 images, 6-dim continuous actions)
+ 15-step imagination from all B x T posterior states + actor and critic steps. Each (preset, precision)
runs in its own process (so the RSS high-water mark is its own): build, ``--warmup`` updates,
``--updates`` timed updates (median reported), then one update under
``torch.utils.flop_counter.FlopCounterMode`` (FLOPs of matmuls and convolutions, forward and backward).
Every run uses the same seed and batch, so the losses after the timed updates compare fp32 with bf16.
``--algos`` names agents of ``md_bench.agents`` (default dreamerv3); each (algo, preset, precision) gets its
own process, and with several algos the last lines give each one's median relative to the first algo's.
``--presets reference`` runs each algo at its own reference preset and run schedule (training/config.py:
DreamerV3 ``dmc`` at 16 x 64, DreamerV2 ``dmc`` at 16 x 50, MD ``paper`` at 16 x 64, ...) and also prints
the update time per policy step that schedule costs (s/update x updates per policy step).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from typing import Any

LOSSES = ("loss/world_model", "loss/image", "loss/reward", "loss/cont", "kl/dyn", "loss/actor", "loss/critic",
          "actor/entropy", "return/scale")


def _matmul_gflops(dtype_name: str, size: int = 2048, reps: int = 5) -> float:
    import torch

    dtype = getattr(torch, {"fp32": "float32", "bf16": "bfloat16"}[dtype_name])
    a, b = torch.randn(size, size, dtype=dtype), torch.randn(size, size, dtype=dtype)
    a @ b
    best = float("inf")
    for _ in range(reps):
        start = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - start)
    return 2 * size**3 / best / 1e9


def _random_batch(batch: int, length: int, seed: int) -> dict[str, Any]:
    import torch

    g = torch.Generator().manual_seed(seed)
    is_first = torch.zeros(batch, length, dtype=torch.bool)
    is_first[:, 0] = True
    return {"obs": torch.randint(0, 256, (batch, length, 64, 64, 3), generator=g, dtype=torch.uint8),
            "action": torch.rand(batch, length, 6, generator=g) * 2 - 1,
            "reward": torch.randn(batch, length, generator=g), "is_first": is_first,
            "is_last": torch.zeros(batch, length, dtype=torch.bool),
            "is_terminal": torch.zeros(batch, length, dtype=torch.bool)}


def _param_parts(agent: Any) -> dict[str, int]:
    """Parameter counts: world model, then actor and critic of each imagination learner, then the rest."""
    names = {"wm": "world_model"}
    parts: dict[str, int] = {}
    for name, module in agent.named_children():
        if hasattr(module, "actor") and hasattr(module, "critics"):  # an ActorCritic
            prefix = "" if name == "ac" else f"{name}."
            parts[f"{prefix}actor"] = sum(p.numel() for p in module.actor.parameters())
            parts[f"{prefix}critic"] = sum(p.numel() for p in module.critics.parameters())
        else:
            parts[names.get(name, name)] = sum(p.numel() for p in module.parameters())
    return parts


def worker(preset: str, precision: str, updates: int, warmup: int, threads: int, batch: int, length: int,
           seed: int, algo: str = "dreamerv3") -> dict[str, Any]:
    """Figures of one (algo, preset, precision) in this process."""
    import gymnasium as gym
    import numpy as np
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    from md_bench import agents

    torch.set_num_threads(threads)
    agent_cls, config_cls = agents.get(algo)
    cfg = config_cls.preset(preset)
    cfg.precision = precision
    torch.manual_seed(seed)
    obs_space = gym.spaces.Box(0, 255, (64, 64, 3), np.uint8)
    agent = agent_cls(cfg, obs_space, gym.spaces.Box(-1, 1, (6,), np.float32), torch.device("cpu"))
    data = _random_batch(batch, length, seed)
    params = _param_parts(agent)
    first = time.perf_counter()
    for _ in range(warmup):
        agent.update(data)
    first = (time.perf_counter() - first) / max(warmup, 1)
    times, metrics = [], {}
    for _ in range(updates):
        start = time.perf_counter()
        metrics = agent.update(data)
        times.append(time.perf_counter() - start)
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux, before the FLOP count
    counter = FlopCounterMode(display=False)
    with counter:
        agent.update(data)
    return {"algo": algo, "preset": preset, "precision": precision, "threads": threads,
            "seconds": statistics.median(times),
            "times": times, "warmup_seconds": first, "flops": counter.get_total_flops(), "params": params,
            "peak_rss_gb": peak_kb / 2**20, "losses": {k: float(metrics[k]) for k in LOSSES if k in metrics},
            "updates_done": warmup + updates}


def _run_worker(args: argparse.Namespace, algo: str, preset: str, precision: str) -> dict[str, Any]:
    spec = json.dumps({"algo": algo, "preset": preset, "precision": precision, "updates": args.updates,
                       "warmup": args.warmup, "threads": args.threads, "batch": args.batch,
                       "length": args.length, "seed": args.seed})
    cmd = [sys.executable, "-m", __spec__.name] if __spec__ is not None else [sys.executable, __file__]
    out = subprocess.run(cmd + ["--worker", spec], check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def _protocol(algo: str, preset: str, batch: int | None, length: int | None) -> tuple[str, int, int, float]:
    """(preset, batch, length, updates per policy step); ``reference``: the algo's own preset and schedule."""
    from md_bench.training.config import make_config, reference_preset

    name = reference_preset(algo) if preset == "reference" else preset
    cfg = make_config(algo, name, "walker_walk")
    batch = batch or (cfg.replay.batch_size if preset == "reference" else 16)
    length = length or (cfg.replay.batch_length if preset == "reference" else 64)
    return name, batch, length, cfg.run.train_ratio / (batch * length)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--presets", default="small,paper",
                        help="comma-separated: tiny, small, dmc, paper, or reference (each algo's own)")
    parser.add_argument("--preset", dest="presets", help="alias of --presets")
    parser.add_argument("--algos", default="dreamerv3",
                        help="comma-separated agent names (dreamerv3, dreamerv2, plan2explore, md, ...)")
    parser.add_argument("--precision", default="fp32,bf16", help="comma-separated: fp32, bf16")
    parser.add_argument("--updates", type=int, default=3, help="timed updates per run (median reported)")
    parser.add_argument("--warmup", type=int, default=1, help="untimed updates before the timed ones")
    parser.add_argument("--threads", type=int, default=2, help="torch.set_num_threads")
    parser.add_argument("--batch", type=int, help="batch size (default 16; reference: the algo's schedule)")
    parser.add_argument("--length", type=int, help="batch length (default 64; reference: the algo's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(**json.loads(args.worker))))
        return
    import torch

    from md_bench import agents

    algos = args.algos.split(",")
    for algo in algos:
        try:
            agents.get(algo)
        except agents.UserError as error:
            parser.error(str(error))
    torch.set_num_threads(args.threads)
    precisions = args.precision.split(",")
    peak = {p: _matmul_gflops(p) for p in precisions}
    given = args.batch is not None and args.length is not None
    shape = f"{args.batch} x {args.length}" if given else "each algo's batch"
    print(f"torch {torch.__version__}, {args.threads} threads, batch {shape}, "
          f"{args.warmup} warm-up + {args.updates} timed updates + 1 counted; "
          f"load average at start {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    print("matmul 2048^3: " + ", ".join(f"{p} {g:.0f} GFLOP/s" for p, g in peak.items()))
    header = (f"{'algo':15} {'preset':7} {'batch':>7} {'prec':5} {'s/update':>9} {'min':>7} {'max':>7} "
              f"{'params M':>9} {'TFLOP':>7} {'GFLOP/s':>8} {'% fp32 mm':>9} {'peak GB':>8}")
    print(header)
    results: dict[tuple[str, str, str], dict[str, Any]] = {}
    rates: dict[tuple[str, str], float] = {}
    for algo in algos:
        for label in args.presets.split(","):
            preset, batch, length, rates[algo, label] = _protocol(algo, label, args.batch, args.length)
            for precision in precisions:
                run = argparse.Namespace(**{**vars(args), "batch": batch, "length": length})
                r = _run_worker(run, algo, preset, precision)
                r.update(batch=batch, length=length)
                _print_row(results, r, peak, label)
    print(f"load average at the end (1, 5, 15 min): {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for algo in algos:
        _print_details(results, algo, args.presets.split(","), precisions)
    if "reference" in args.presets.split(","):
        print("\neach algo on its own schedule: s/update x updates per policy step = s per policy step")
        for precision in precisions:
            for algo in algos:
                r, rate = results[algo, "reference", precision], rates[algo, "reference"]
                print(f"  {algo:15} {r['preset']:6} {precision}: {r['seconds']:.2f} s x {rate:g} = "
                      f"{r['seconds'] * rate:.2f} s per policy step")
    if len(algos) > 1:
        print(f"\ns/update relative to {algos[0]} (median / median):")
        for preset in args.presets.split(","):
            for precision in precisions:
                base = results[algos[0], preset, precision]["seconds"]
                ratios = [f"{a} {results[a, preset, precision]['seconds'] / base:.2f}x" for a in algos]
                print(f"  {preset} {precision}: {', '.join(ratios)}")


def _print_row(results: dict[tuple[str, str, str], dict[str, Any]], r: dict[str, Any],
               peak: dict[str, float], label: str) -> None:
    algo, preset, precision = r["algo"], r["preset"], r["precision"]
    results[algo, label, precision] = r
    gflops = r["flops"] / r["seconds"] / 1e9
    share = 100 * gflops / peak.get("fp32", _matmul_gflops("fp32"))
    shape = f"{r['batch']}x{r['length']}"
    print(f"{algo:15} {preset:7} {shape:>7} {precision:5} {r['seconds']:9.2f} {min(r['times']):7.2f} "
          f"{max(r['times']):7.2f} {sum(r['params'].values()) / 1e6:9.2f} {r['flops'] / 1e12:7.3f} "
          f"{gflops:8.0f} {share:9.0f} {r['peak_rss_gb']:8.2f}", flush=True)


def _print_details(results: dict[tuple[str, str, str], dict[str, Any]], algo: str, presets: list[str],
                   precisions: list[str]) -> None:
    for preset in presets:
        r = results[algo, preset, precisions[0]]
        counts = ", ".join(f"{k} {v / 1e6:.2f} M" for k, v in r["params"].items())
        print(f"\n{algo} {preset}: params {counts}")
        if ("fp32" in precisions) and ("bf16" in precisions):
            a, b = results[algo, preset, "fp32"], results[algo, preset, "bf16"]
            print(f"{algo} {preset}: bf16 speed-up {a['seconds'] / b['seconds']:.2f}x; "
                  f"metrics after {a['updates_done']} identical updates (fp32 | bf16 | rel. diff):")
            for key in a["losses"]:
                x, y = a["losses"][key], b["losses"][key]
                rel = abs(x - y) / max(abs(x), 1e-8)
                print(f"  {key:18} {x:12.5g} | {y:12.5g} | {rel:8.2%}")


if __name__ == "__main__":
    main()
