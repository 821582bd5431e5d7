"""The Ray launcher: each run one Ray task with its CPU/GPU request, retried when its worker or node dies.

A task supervises one worker process (the same as every launcher's), so the run itself is the unit that
resumes: a retried task finds the run's checkpoint and continues it (Ray's own trial restore is not used).
A task whose worker was stopped by a signal (a node draining, a spot instance reclaimed) raises
``RunInterrupted``, which Ray retries like a crash. Results must live on storage every node sees.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from md_bench.errors import UserError
from md_bench.launch.child import ChildRun, Outcome, job_env
from md_bench.launch.interrupts import Interrupts
from md_bench.launch.optional import require
from md_bench.launch.plan import RunSpec, checkpoint_steps
from md_bench.launch.plugins import PLUGINS_ENV

__all__ = ["RayOptions", "RunInterrupted", "run_ray"]


@dataclass(frozen=True)
class RayOptions:
    """Where the tasks run and what each asks for."""

    address: str | None = None  # an existing cluster (``auto``, ``ray://host:10001``); None: a local instance
    cpus: float = 1.0
    gpus: float | None = None  # None: 1 when the cluster has GPUs, else 0
    max_retries: int = 3
    grace_s: float = 120.0  # how long a cancelled task's worker gets to write its checkpoint
    local_cpus: int | None = None  # CPUs of a local instance (default: all usable cores)


class RunInterrupted(Exception):
    """The worker checkpointed and stopped on a signal it did not get from us; Ray retries the task."""


def _run_task(spec: RunSpec, cpus: float, cpu_only: bool, grace_s: float) -> Outcome:
    """The body of one Ray task."""
    if threading.current_thread() is threading.main_thread():
        # ray.cancel interrupts the task like a SIGINT, which does nothing where SIGINT is ignored
        # (a worker of a sweep started in the background): make it raise KeyboardInterrupt here.
        signal.signal(signal.SIGINT, signal.default_int_handler)
    child = ChildRun(spec, job_env(int(cpus), cpu_only)).start()
    try:
        outcome = child.wait()
    except KeyboardInterrupt:  # ray.cancel: let the run checkpoint, then end as cancelled
        child.stop(grace_s)
        raise
    assert outcome is not None
    if outcome.state in ("stopped", "crashed"):
        raise RunInterrupted(outcome.describe())
    return outcome


def _result(ray: Any, ref: Any, spec: RunSpec, interrupted: bool) -> Outcome:
    """A finished task's outcome; a task that raised (retries spent, cancelled, died) becomes one too."""
    try:
        return ray.get(ref)
    except Exception as error:  # ray wraps the task's exception, or reports the task lost or cancelled
        steps = checkpoint_steps(spec.out)
        if interrupted:
            return Outcome(spec.key, "stopped", None, steps, spec.budget,
                           message="cancelled; resumes from its checkpoint on the next sweep")
        lines = str(error).strip().splitlines() or [type(error).__name__]
        cause = next((ln for ln in reversed(lines) if "RunInterrupted" in ln), lines[-1])
        return Outcome(spec.key, "crashed", None, steps, spec.budget, message=cause.strip())


def _init(ray: Any, options: RayOptions) -> None:
    env_vars = {PLUGINS_ENV: os.environ[PLUGINS_ENV]} if os.environ.get(PLUGINS_ENV) else {}
    runtime_env = {"env_vars": env_vars} if env_vars else None
    if options.address:
        ray.init(address=options.address, runtime_env=runtime_env, log_to_driver=False)
    else:
        ray.init(num_cpus=options.local_cpus, include_dashboard=False, runtime_env=runtime_env,
                 log_to_driver=False, object_store_memory=200 * 2**20)


def run_ray(specs: list[RunSpec], options: RayOptions, say: Callable[[str], Any] = print
            ) -> tuple[dict[str, Outcome], bool]:
    """Run every spec as a Ray task; returns the outcomes by key and whether Ctrl-C stopped the sweep."""
    ray = require("ray")
    _init(ray, options)
    try:
        have_gpus = ray.cluster_resources().get("GPU", 0)
        gpus = options.gpus if options.gpus is not None else (1.0 if have_gpus else 0.0)
        if gpus > 0 and not have_gpus and not options.address:
            raise UserError(f"--gpus-per-run {gpus:g} asked for, but the local Ray instance has no GPU; "
                            "use --gpus-per-run 0")
        task = ray.remote(num_cpus=options.cpus, num_gpus=gpus, max_retries=options.max_retries,
                          retry_exceptions=[RunInterrupted])(_run_task)
        say(f"ray: {len(specs)} tasks, {options.cpus:g} CPUs and {gpus:g} GPUs each, "
            f"cluster has {ray.cluster_resources().get('CPU', 0):g} CPUs and {have_gpus:g} GPUs")
        pending = {task.remote(spec, options.cpus, gpus == 0, options.grace_s): spec for spec in specs}
        outcomes: dict[str, Outcome] = {}
        with Interrupts() as interrupts:
            handled = 0
            while pending:
                if interrupts.count > handled:
                    handled = interrupts.count
                    force = handled > 1
                    say(f"killing {len(pending)} tasks" if force else
                        f"stopping: cancelling {len(pending)} tasks; their runs write a checkpoint "
                        "(Ctrl-C again kills them)")
                    for ref in pending:
                        ray.cancel(ref, force=force)
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
                for ref in ready:
                    spec = pending.pop(ref)
                    outcomes[spec.key] = outcome = _result(ray, ref, spec, bool(interrupts.count))
                    done = sum(o.state == "done" for o in outcomes.values())
                    say(f"[{done}/{len(specs)} tasks done] {outcome.describe()}")
        interrupted = bool(interrupts.count)
        return outcomes, interrupted
    finally:
        ray.shutdown()
