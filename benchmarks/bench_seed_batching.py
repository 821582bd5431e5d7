"""What batching N seeds into one process could gain on this machine: the figures of docs/backbone.md.

    python benchmarks/bench_seed_batching.py                  # both settings, dreamerv3 and md, N = 1,4,10
    python benchmarks/bench_seed_batching.py --settings three-ring-mech --algos dreamerv3 --seeds 1,4,10,20
    python benchmarks/bench_seed_batching.py --threads 2      # one process on both cores

Seeds batched into every op (``torch.func.vmap`` over stacked parameters, or modules with a seed axis) do
at least the FLOPs of one seed's update on an N-times larger batch, in the same number of ops. So the
time of one agent's update on a batch of N x B sequences is the cost of an ideal seed-batched update
(per-seed weights add no FLOPs, and a batched matmul over seeds is no faster than one matmul over their
rows), and ``N x t(B) / t(N x B)`` bounds the per-seed speedup seed batching can give. Printed per
(setting, algo, N), each in its own process (its peak RSS its own):

- ``s/update``: median seconds of one full update (world model, imagination, actor, critic; MD's
  generator, relays and pools too) on a random batch of N x B sequences of the setting's shapes;
- ``x one seed``: that time over the N = 1 time (the target of issue 27: 10 seeds in <= 2.5x);
- ``ceiling``: N / (x one seed), the best per-seed throughput gain over N single-seed updates in a row;
- ``vs 2-at-a-time``: N seeds in this one process against N single-seed processes two at a time on two
  cores (N / 2 x t(B)), i.e. the gain over today's sweeps when this process has ``--threads`` cores;
- ``wm vmap x``: the world-model loss, forward and backward, ``vmap``-ed over N seeds of stacked
  parameters (``torch.func.stack_module_state``), over one seed's: what a real vmap costs on the part of
  the update with the smallest ops;
- ``env steps/s``: env steps per second of update time alone (the setting's env steps per update; acting
  and env stepping come on top), for each seed and for all N together;
- ``peak GB``: the process's RSS high-water mark.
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

#: setting -> (preset, task, observation type)
SETTINGS = {"three-ring-mech": ("three-ring-mech", "three_ring_medium", "state"),
            "dmc-proprio-cpu": ("dmc-proprio-cpu", "cup_catch", "proprio")}


def _batch(obs_dim: int, act_dim: int, batch: int, length: int, seed: int) -> dict[str, Any]:
    import torch

    g = torch.Generator().manual_seed(seed)
    is_first = torch.zeros(batch, length, dtype=torch.bool)
    is_first[:, 0] = True
    return {"obs": torch.randn(batch, length, obs_dim, generator=g).clamp(-1, 1),
            "action": torch.rand(batch, length, act_dim, generator=g) * 2 - 1,
            "reward": torch.rand(batch, length, generator=g), "is_first": is_first,
            "is_last": torch.zeros(batch, length, dtype=torch.bool),
            "is_terminal": torch.zeros(batch, length, dtype=torch.bool)}


def _median_seconds(fn: Any, warmup: int, reps: int) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(reps):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def worker(setting: str, algo: str, seeds: int, threads: int, warmup: int, reps: int) -> dict[str, Any]:
    """Figures of one (setting, algo, N) in this process."""
    import copy
    import warnings

    import gymnasium as gym
    import numpy as np
    import torch
    from torch.func import stack_module_state, vmap
    from torch.nn.utils.stateless import _reparametrize_module

    from md_bench import agents
    from md_bench.training.config import make_config

    torch.set_num_threads(threads)
    preset, task, obs = SETTINGS[setting]
    cfg = make_config(algo, preset, task)
    import md_envs

    env = md_envs.make(task, obs_type=obs)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    env_steps_per_update = md_envs.action_repeat(env) * cfg.replay.batch_size * cfg.replay.batch_length \
        / cfg.run.train_ratio
    env.close()
    obs_space = gym.spaces.Box(-1.0, 1.0, (obs_dim,), np.float32)
    act_space = gym.spaces.Box(-1.0, 1.0, (act_dim,), np.float32)
    agent_cls, _ = agents.get(algo)
    b, t = cfg.replay.batch_size, cfg.replay.batch_length
    torch.manual_seed(0)
    agent = agent_cls(cfg.agent, obs_space, act_space, torch.device("cpu"))
    big = _batch(obs_dim, act_dim, b * seeds, t, 0)
    seconds = _median_seconds(lambda: agent.update(big), warmup, reps)

    # The world-model loss vmap-ed over `seeds` copies (their own weights), against one copy.
    models = []
    for k in range(seeds):
        torch.manual_seed(k)
        models.append(agent_cls(cfg.agent, obs_space, act_space, torch.device("cpu")).wm)
    params, buffers = stack_module_state(models)
    params = {k: v.detach().requires_grad_() for k, v in params.items()}
    template = copy.deepcopy(models[0])
    batches = [_batch(obs_dim, act_dim, b, t, k) for k in range(seeds)]
    stacked = {k: torch.stack([x[k] for x in batches]) for k in batches[0]}

    def one_loss(p: dict[str, Any], bu: dict[str, Any], data: dict[str, Any]) -> Any:
        with _reparametrize_module(template, {**p, **bu}):
            return template.loss(data).loss

    def vmapped() -> None:
        vmap(one_loss, randomness="different")(params, buffers, stacked).sum().backward()

    def single() -> None:
        models[0].loss(batches[0]).loss.backward()

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        wm_vmap = _median_seconds(vmapped, warmup, reps)
    fallbacks = sorted({str(w.message).split("batching rule for ")[-1].split(".")[0]
                        for w in caught if "batching rule" in str(w.message)})
    wm_single = _median_seconds(single, warmup, reps)
    return {"setting": setting, "algo": algo, "seeds": seeds, "threads": threads, "seconds": seconds,
            "wm_vmap_ratio": wm_vmap / wm_single, "wm_single": wm_single,
            "env_steps_per_update": env_steps_per_update, "fallbacks": fallbacks,
            "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20}


def _run(spec: dict[str, Any]) -> dict[str, Any]:
    cmd = [sys.executable, __file__, "--worker", json.dumps(spec)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--settings", default=",".join(SETTINGS), help=f"comma list of {', '.join(SETTINGS)}")
    parser.add_argument("--algos", default="dreamerv3,md", help="comma list of registered algos")
    parser.add_argument("--seeds", default="1,4,10", help="comma list of N (1 is the reference, always run)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads of the batched process")
    parser.add_argument("--warmup", type=int, default=2, help="untimed updates before the timed ones")
    parser.add_argument("--reps", type=int, default=5, help="timed updates (median reported)")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(**json.loads(args.worker))))
        return
    settings = args.settings.split(",")
    unknown = [s for s in settings if s not in SETTINGS]
    if unknown:
        parser.error(f"unknown setting {unknown[0]!r}; allowed: {', '.join(SETTINGS)}")
    try:
        counts = sorted({1, *(int(n) for n in args.seeds.split(","))})
    except ValueError:
        parser.error(f"--seeds takes a comma list of positive integers, not {args.seeds!r}")
    if counts[0] < 1:
        parser.error("--seeds: every N must be at least 1")
    print(f"{args.threads} thread(s) in the batched process; single-seed reference: 1 thread; "
          f"load average at start {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    print(f"{'setting':16} {'algo':10} {'N':>3} {'s/update':>9} {'x one seed':>10} {'ceiling':>8} "
          f"{'vs 2-at-a-time':>14} {'wm vmap x':>9} {'env steps/s: seed':>17} {'all':>6} {'peak GB':>8}")
    for setting in settings:
        for algo in args.algos.split(","):
            base = None
            for n in counts:
                r = _run({"setting": setting, "algo": algo, "seeds": n,
                          "threads": 1 if n == 1 else args.threads, "warmup": args.warmup, "reps": args.reps})
                base = base or r
                ratio = r["seconds"] / base["seconds"]
                pair = (n / 2 * base["seconds"]) / r["seconds"] if n > 1 else 1.0
                rate = r["env_steps_per_update"] / r["seconds"]
                print(f"{setting:16} {algo:10} {n:>3} {r['seconds']:>9.3f} {ratio:>9.2f}x {n / ratio:>7.2f}x "
                      f"{pair:>13.2f}x {r['wm_vmap_ratio']:>8.2f}x {rate:>17.2f} {rate * n:>6.1f} "
                      f"{r['peak_rss_gb']:>8.2f}", flush=True)
                if r["fallbacks"]:
                    print(f"  vmap fell back to a loop for: {', '.join(r['fallbacks'])}")
    print(f"load average at the end (1, 5, 15 min): {', '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
