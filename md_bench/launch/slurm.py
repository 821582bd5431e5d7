"""The Slurm launcher: one submitit job array, one array task per run, requeued on preemption and timeout.

Each array task runs ``SlurmRun``, which supervises one worker process. Slurm warns a job with SIGUSR2
``--slurm-signal-delay`` seconds before its time limit (and, with submitit, on preemption); submitit then
calls ``SlurmRun.checkpoint``, which makes the worker write its checkpoint and stop, and returns a
resubmission of the same run; submitit requeues the array task, and the requeued task resumes the run from
that checkpoint. What resumes is the run's own checkpoint, not anything submitit pickles. Nothing on the
submitting machine has to stay alive: the command returns once the array is queued (``--wait`` blocks
until it ends).
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from md_bench.errors import UserError
from md_bench.launch.child import ChildRun, Outcome, job_env
from md_bench.launch.optional import require
from md_bench.launch.plan import RunSpec

__all__ = ["SlurmOptions", "SlurmRun", "collect", "submit"]


@dataclass(frozen=True)
class SlurmOptions:
    """What each array task asks Slurm for, and how the array is throttled and requeued."""

    folder: Path  # submitit's job files and logs (``%j`` is the job id)
    cluster: str = "slurm"  # slurm | local (submitit's local executor: the same path, on this machine)
    partition: str | None = None
    time_min: float = 24 * 60  # time limit per array task; a longer run is requeued and resumes
    gpus: int = 1
    cpus: int = 4
    mem_gb: float | None = None
    array_parallelism: int = 64
    signal_delay_s: int = 120  # seconds between SIGUSR2 and the time limit: time to write a checkpoint
    max_requeues: int = 30  # timeouts a run may be requeued after (preemptions do not count)
    extra: dict[str, str] = field(default_factory=dict)  # more sbatch options, e.g. account, qos, constraint
    setup: tuple[str, ...] = ()  # shell lines run before each task, e.g. "module load cuda"
    linger_s: float = 120.0  # wait this long for Slurm's requeue after a worker stopped on its own SIGTERM


class SlurmRun:
    """The callable of every array task (submitit recognises it as checkpointable by its ``checkpoint``).

    ``__call__`` starts one worker and waits for it; ``checkpoint`` (called by submitit on SIGUSR2) stops
    the worker so that it writes a checkpoint, and returns a resubmission of this run.
    """

    def __init__(self, grace_s: float = 100.0, cpus: int = 4, cpu_only: bool = False,
                 linger_s: float = 120.0):
        self.grace_s, self.cpus, self.cpu_only, self.linger_s = grace_s, cpus, cpu_only, linger_s
        self._child: ChildRun | None = None
        self._checkpointed = False

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state.update(_child=None, _checkpointed=False)
        return state

    def __call__(self, spec: RunSpec) -> Outcome:
        """Run (or resume) ``spec`` in a worker process and return how it ended."""
        self._child = ChildRun(spec, job_env(self.cpus, self.cpu_only)).start()
        outcome = self._child.wait()
        assert outcome is not None
        if outcome.state == "stopped" and not self._checkpointed:
            # SIGTERM reached the worker without submitit's SIGUSR2 first (Slurm preemption): give Slurm
            # time to requeue or to signal us, instead of reporting the array task as finished at once.
            deadline = time.monotonic() + self.linger_s
            while time.monotonic() < deadline and not self._checkpointed:
                time.sleep(1.0)
        return outcome

    def checkpoint(self, spec: RunSpec) -> Any:
        """Make the worker checkpoint and stop, then return the resubmission that resumes it."""
        helpers = require("submitit").helpers
        self._checkpointed = True
        if self._child is not None:
            self._child.stop(self.grace_s)
        again = SlurmRun(self.grace_s, self.cpus, self.cpu_only, self.linger_s)
        return helpers.DelayedSubmission(again, spec)


def check_slurm(cluster: str) -> None:
    """Refuse before anything is written where the array could not be submitted (no submitit, no Slurm)."""
    require("submitit")
    if cluster not in ("slurm", "local"):
        raise UserError(f"unknown submitit cluster {cluster!r}; allowed: slurm, local")
    missing = [tool for tool in ("sbatch", "srun") if shutil.which(tool) is None]
    if cluster == "slurm" and missing:
        raise UserError(f"--launcher slurm: {' and '.join(missing)} not found on PATH, so this is not a "
                        "Slurm login node; run there, or try the array here with --submitit-cluster local")


def _executor(options: SlurmOptions) -> Any:
    submitit = require("submitit")
    if options.cluster == "local":
        executor = submitit.LocalExecutor(folder=options.folder, max_num_timeout=options.max_requeues)
        executor.update_parameters(timeout_min=options.time_min, signal_delay_s=options.signal_delay_s,
                                   gpus_per_node=options.gpus, tasks_per_node=1, nodes=1)
        return executor
    if options.cluster != "slurm":
        raise UserError(f"unknown submitit cluster {options.cluster!r}; allowed: slurm, local")
    executor = submitit.AutoExecutor(folder=options.folder, cluster="slurm",
                                     slurm_max_num_timeout=options.max_requeues)
    params: dict[str, Any] = dict(
        name="md-bench", timeout_min=int(options.time_min), nodes=1, tasks_per_node=1,
        cpus_per_task=options.cpus, gpus_per_node=options.gpus,
        slurm_array_parallelism=options.array_parallelism,
        slurm_signal_delay_s=options.signal_delay_s, slurm_additional_parameters=dict(options.extra),
    )
    if options.partition:
        params["slurm_partition"] = options.partition
    if options.mem_gb:
        params["mem_gb"] = options.mem_gb
    if options.setup:
        params["slurm_setup"] = list(options.setup)
    executor.update_parameters(**params)
    return executor


def submit(specs: list[RunSpec], options: SlurmOptions) -> list[Any]:
    """Queue one array task per spec; returns submitit's jobs (in the order of ``specs``)."""
    if options.signal_delay_s < 10:
        raise UserError(f"--slurm-signal-delay {options.signal_delay_s} leaves no time to write a "
                        "checkpoint; use >= 10")
    executor = _executor(options)
    grace = max(5.0, options.signal_delay_s - 10.0)
    callable_ = SlurmRun(grace, options.cpus, cpu_only=options.gpus == 0, linger_s=options.linger_s)
    return list(executor.map_array(callable_, specs))


def collect(jobs: list[Any], specs: list[RunSpec], say: Callable[[str], Any] = print) -> dict[str, Outcome]:
    """Wait for every job and report each as it ends; a job that ended without a result counts as crashed."""
    submitit = require("submitit")
    by_job = {id(job): spec for job, spec in zip(jobs, specs, strict=True)}
    outcomes: dict[str, Outcome] = {}
    for job in submitit.helpers.as_completed(jobs, poll_frequency=1.0):
        spec = by_job[id(job)]
        try:
            outcome = job.result()
        except Exception as error:  # the job died, was cancelled, or ran out of requeues
            first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
            outcome = Outcome(spec.key, "crashed", None, 0, spec.budget, message=f"job {job.job_id}: {first}")
        outcomes[spec.key] = outcome
        done = sum(o.state == "done" for o in outcomes.values())
        say(f"[{done}/{len(jobs)} jobs done] {outcome.describe()}")
    return outcomes
