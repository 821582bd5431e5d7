"""Does ``torch.compile`` make a small CPU update faster? Eager against compiled parts, same seed and batch.

    python benchmarks/bench_compile.py                                   # eager, rssm-steps, imagination
    python benchmarks/bench_compile.py --parts eager,wm-loss --updates 10
    python benchmarks/bench_compile.py --algo md --preset tiny --task three_ring --obs state --batch 8

One update of the agent on a fixed random replay batch of the task's spaces (``md-bench run``'s config for
``--algo/--preset/--task``, default the dmc-proprio-cpu DreamerV3 setting: cup_catch proprio, batch 16 x
32). Each variant runs in its own process: build, ``--warmup`` updates (the first one includes the
compilation, reported as "first s"), then ``--updates`` timed ones (median wall and CPU seconds). Parts:

- ``eager``: nothing compiled (the baseline);
- ``rssm-steps``: the RSSM's one-step functions (the GRU step, prior and posterior), which the observe and
  imagination loops call once per step;
- ``imagination``: the actor-critic's whole imagination rollout (policy, dynamics and heads, 15 steps);
- ``wm-loss``: the world model's whole loss (encoder, the 32-step observe loop, heads, KL).

Compiled with ``torch._inductor.config.fallback_random = True``, so random draws are eager's and the losses
printed after the same updates match eager's (within float tolerance: the fused kernels round differently).
Nothing in md_bench uses ``torch.compile``; this measures whether it should (docs/backbone.md).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from typing import Any

PARTS = ("eager", "rssm-steps", "imagination", "wm-loss")
LOSSES = ("loss/world_model", "loss/actor", "loss/critic")


def _batch(obs_space: Any, action_dim: int, batch: int, length: int, seed: int) -> dict[str, Any]:
    import numpy as np
    import torch

    g = torch.Generator().manual_seed(seed)
    if obs_space.dtype == np.uint8:
        obs = torch.randint(0, 256, (batch, length, *obs_space.shape), generator=g, dtype=torch.uint8)
    else:
        obs = torch.randn(batch, length, *obs_space.shape, generator=g)
    first = torch.zeros(batch, length, dtype=torch.bool)
    first[:, 0] = True
    return {"obs": obs, "action": torch.rand(batch, length, action_dim, generator=g) * 2 - 1,
            "reward": torch.rand(batch, length, generator=g), "is_first": first,
            "is_last": torch.zeros_like(first), "is_terminal": torch.zeros_like(first)}


def _compile(agent: Any, part: str) -> None:
    import torch
    import torch._inductor.config as inductor

    inductor.fallback_random = True
    if part == "rssm-steps":
        rssm = agent.wm.rssm
        for name in ("_deter_step", "_posterior", "_prior"):
            setattr(rssm, name, torch.compile(getattr(rssm, name), dynamic=False))
    elif part == "imagination":
        agent.ac._imagine = torch.compile(agent.ac._imagine, dynamic=False)
    elif part == "wm-loss":
        agent.wm.loss = torch.compile(agent.wm.loss, dynamic=False)


def worker(part: str, algo: str, preset: str, task: str, obs: str, batch: int | None, length: int | None,
           updates: int, warmup: int, threads: int, seed: int) -> dict[str, Any]:
    """One variant in this process."""
    import torch

    import md_envs
    from md_bench import agents
    from md_bench.training.config import resolve_config

    torch.set_num_threads(threads)
    cfg = resolve_config(algo, preset, task, [f"env.obs={obs}"] if obs else [])
    env = md_envs.make(cfg.env.task, obs_type=cfg.env.obs or None)
    agent_cls, _ = agents.get(cfg.algo)
    torch.manual_seed(seed)
    agent = agent_cls(cfg.agent, env.observation_space, env.action_space, "cpu")
    action_dim = env.action_space.shape[0] if env.action_space.shape else int(env.action_space.n)
    b, t = batch or cfg.replay.batch_size, length or cfg.replay.batch_length
    data = _batch(env.observation_space, action_dim, b, t, seed)
    if part != "eager":
        _compile(agent, part)
    start = time.perf_counter()
    agent.update(data)
    first = time.perf_counter() - start
    for _ in range(warmup - 1):
        agent.update(data)
    wall, cpu, metrics = [], [], {}
    for _ in range(updates):
        w, c = time.perf_counter(), time.process_time()
        metrics = agent.update(data)
        wall.append(time.perf_counter() - w)
        cpu.append(time.process_time() - c)
    return {"part": part, "batch": f"{b}x{t}", "first": first, "wall": statistics.median(wall),
            "cpu": statistics.median(cpu), "losses": {k: float(metrics[k]) for k in LOSSES if k in metrics}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--parts", default="eager,rssm-steps,imagination",
                        help=f"comma-separated variants: {', '.join(PARTS)} (default %(default)s)")
    parser.add_argument("--algo", default="dreamerv3")
    parser.add_argument("--preset", default="dmc-proprio-cpu")
    parser.add_argument("--task", default="cup_catch")
    parser.add_argument("--obs", default="", help="env.obs override: state, proprio or pixels")
    parser.add_argument("--batch", type=int, help="batch size (default the preset's)")
    parser.add_argument("--length", type=int, help="batch length (default the preset's)")
    parser.add_argument("--updates", type=int, default=10, help="timed updates per variant (median reported)")
    parser.add_argument("--warmup", type=int, default=2, help="untimed updates first (the first compiles)")
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads (default 1)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(**json.loads(args.worker))))
        return
    parts = [p for p in args.parts.split(",") if p]
    bad = [p for p in parts if p not in PARTS]
    if bad or not parts or args.warmup < 1 or args.updates < 1:
        parser.error(f"--parts takes {', '.join(PARTS)} (got {args.parts!r}); --warmup and --updates >= 1")
    print(f"{args.algo} {args.preset} on {args.task}, {args.threads} thread(s), {args.warmup} warm-up + "
          f"{args.updates} timed updates; load average at start {os.getloadavg()[0]:.2f} "
          f"on {os.cpu_count()} CPUs")
    print(f"{'variant':12} {'batch':>6} {'first s':>8} {'s/update':>9} {'cpu s':>7} {'vs eager':>9}  losses")
    base = None
    for part in parts:
        spec = {"part": part, "algo": args.algo, "preset": args.preset, "task": args.task, "obs": args.obs,
                "batch": args.batch, "length": args.length, "updates": args.updates, "warmup": args.warmup,
                "threads": args.threads, "seed": args.seed}
        done = subprocess.run([sys.executable, __file__, "--worker", json.dumps(spec)], capture_output=True,
                              text=True)
        if done.returncode != 0:
            why = done.stderr.strip().splitlines()[-1] if done.stderr.strip() else f"exit {done.returncode}"
            print(f"{part:12} failed: {why}")
            continue
        r = json.loads(done.stdout.strip().splitlines()[-1])
        base = r["wall"] if part == "eager" else base
        ratio = f"{base / r['wall']:.2f}x" if base else "-"
        losses = ", ".join(f"{k.split('/')[1]} {v:.6g}" for k, v in r["losses"].items())
        print(f"{part:12} {r['batch']:>6} {r['first']:8.1f} {r['wall']:9.3f} {r['cpu']:7.3f} {ratio:>9}  "
              f"{losses}", flush=True)
    print(f"load average at the end (1, 5, 15 min): {', '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
