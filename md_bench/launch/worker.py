"""One run of a sweep, in its own process: ``python -m md_bench.launch.worker --algo A --env T ...``.

It takes ``md-bench run``'s arguments, loads ``MD_BENCH_PLUGINS``, takes the run directory's lock (or exits
with ``EXIT_BUSY`` when a live process holds it), trains, and says how the run ended by its exit code.
Every launcher (local processes, Slurm jobs, Ray tasks) starts runs through this one entry point, so a run
behaves the same wherever it runs.

SIGTERM, SIGUSR1 and SIGINT make the training loop checkpoint and stop between steps. SIGUSR2, Slurm's
advance warning before a time limit or preemption under submitit, is treated as SIGTERM, so a run that
receives it directly also checkpoints instead of dying.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from md_bench.errors import EXIT_BUSY, EXIT_DONE, EXIT_FAILED, EXIT_STOPPED, EXIT_USER_ERROR, UserError
from md_bench.training.run_dir import RunDir

__all__ = ["EXIT_BUSY", "EXIT_DONE", "EXIT_FAILED", "EXIT_STOPPED", "EXIT_USER_ERROR", "main"]


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m md_bench.launch.worker",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--algo", required=True)
    parser.add_argument("--env", required=True)
    parser.add_argument("--preset", required=True)
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--out", required=True)
    parser.add_argument("--set", nargs="+", action="extend", default=[], metavar="KEY=VALUE")
    return parser


def _usr2_as_sigterm(signum: int, frame: Any) -> None:
    os.kill(os.getpid(), signal.SIGTERM)


def run(argv: Sequence[str]) -> int:
    """Train one run under its lock; returns one of the ``EXIT_*`` codes.

    The lock is taken before torch is imported, so that of two sweeps reaching the same run at once, the
    loser learns it within a fraction of a second and moves on to its other runs.
    """
    from md_bench.launch.lock import RunLock, holder

    args = _parser().parse_args(argv)
    out = Path(args.out)
    lock = RunLock(out)
    if not lock.acquire():
        found = holder(out)
        print(f"md-bench: {out} is held by {found.describe() if found else 'another process'}; not started",
              file=sys.stderr)
        return EXIT_BUSY
    started = RunDir(out).exists()
    try:
        code = _train_held(args, out)
    finally:
        if not started and not RunDir(out).exists():
            lock.discard()  # nothing was trained: leave no phantom run behind
        else:
            lock.release()
    return code


def _train_held(args: argparse.Namespace, out: Path) -> int:
    import md_envs
    from md_bench.launch.plugins import load_plugins
    from md_bench.training import RunFailed, train
    from md_bench.training.config import resolve_config
    from md_bench.training.loop import preflight

    try:
        load_plugins()
        cfg = resolve_config(args.algo, args.preset, args.env, [*args.set, f"run.seed={args.seed}"])
        preflight(cfg)
    except (UserError, md_envs.UnknownEnvError) as error:
        print(f"md-bench: error: {error}", file=sys.stderr)
        return EXIT_USER_ERROR
    shown = ("CUDA_VISIBLE_DEVICES", "MUJOCO_EGL_DEVICE_ID", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
    env = " ".join(f"{k}={os.environ[k]}" for k in shown if k in os.environ)
    print(f"md-bench worker pid {os.getpid()}: {env}", flush=True)
    try:
        result = train(cfg, out)
    except RunFailed as error:
        print(f"md-bench: run failed: {error}", file=sys.stderr)
        return EXIT_FAILED
    except (UserError, md_envs.UnknownEnvError) as error:
        print(f"md-bench: error: {error}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt as error:  # a second SIGINT while checkpointing: the last checkpoint is whole
        from md_bench.launch.interrupts import interrupted_exit

        return interrupted_exit(out, error)
    except Exception as error:  # any crash is recorded in run.json (train does so too), then reported
        traceback.print_exc()
        RunDir(out).mark_crashed(error)
        return EXIT_FAILED
    last = "-" if result.last_eval is None else f"{result.last_eval:.1f}"
    note = f" ({result.message})" if result.message else ""
    print(f"{result.status}: {result.path} at {result.env_steps} env steps, last eval return {last}{note}",
          flush=True)
    for line in result.guard_notes:
        print(f"md-bench: guard: {line}", flush=True)
    return EXIT_DONE if result.status == "done" else EXIT_STOPPED


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m md_bench.launch.worker``."""
    if hasattr(signal, "SIGUSR2"):
        signal.signal(signal.SIGUSR2, _usr2_as_sigterm)
    return run(sys.argv[1:] if argv is None else argv)


if __name__ == "__main__":
    sys.exit(main())
