"""The local launcher: ``--jobs N`` worker processes on this machine, each pinned to its share of the GPUs.

Every run gets its own process and its own ``CUDA_VISIBLE_DEVICES`` and ``MUJOCO_EGL_DEVICE_ID`` (one GPU
per run by default; ``--gpus-per-run 0.5`` packs two runs on each GPU) and a fair share of the cores
(``OMP_NUM_THREADS`` and ``MKL_NUM_THREADS``; a value the user set wins for both). Ctrl-C or SIGTERM asks
every run to checkpoint and stop; a second Ctrl-C kills them. A run found held by another process (another
sweep, or a worker of a killed sweep still writing its checkpoint) is set aside and never started twice:
the sweep first runs everything else it can, then waits for the held runs and, when a lock frees, runs the
run here if it is not finished. So N sweeps on one results directory share out its runs.
"""

from __future__ import annotations

import os
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from md_bench.errors import UserError
from md_bench.launch.child import ChildRun, Outcome, set_threads
from md_bench.launch.interrupts import Interrupts
from md_bench.launch.lock import holder
from md_bench.launch.plan import PlannedRun, RunSpec, classify

__all__ = ["Slot", "child_env", "make_slots", "run_local", "usable_cores", "visible_gpus"]


@dataclass(frozen=True)
class Slot:
    """A place for one run: the GPUs it sees (none: CPU only) and the threads it may use."""

    index: int
    gpus: tuple[str, ...]
    threads: int

    def describe(self) -> str:
        """``GPU 0`` or ``CPU``, for progress lines."""
        return f"GPU {','.join(self.gpus)}" if self.gpus else "CPU"


def usable_cores() -> int:
    """Cores this process may run on (its affinity mask, not the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def visible_gpus(environ: dict[str, str] | None = None) -> list[str]:
    """GPU ids this process may hand out: ``CUDA_VISIBLE_DEVICES`` if set, else every device torch sees."""
    env = os.environ if environ is None else environ
    text = env.get("CUDA_VISIBLE_DEVICES")
    if text is not None:
        ids = []
        for item in (part.strip() for part in text.split(",")):
            if not item or item.startswith("-"):  # CUDA stops at the first invalid entry
                break
            ids.append(item)
        return ids
    import torch

    return [str(i) for i in range(torch.cuda.device_count())]


def _runs_per_gpu(gpus_per_run: float) -> int:
    per = round(1 / gpus_per_run)
    if abs(per * gpus_per_run - 1) > 1e-6:
        raise UserError(f"--gpus-per-run {gpus_per_run:g} does not divide a GPU; "
                        "use 1, 0.5, 0.25, ... or 0 (CPU)")
    return per


def make_slots(gpus: list[str], gpus_per_run: float, jobs: int | None, cores: int,
               cpus_per_run: int | None = None, note: Callable[[str], Any] = print) -> list[Slot]:
    """The places runs go: GPUs shared ``1/gpus_per_run`` ways (or whole GPUs per run), within the cores.

    At most ``cores // cpus_per_run`` runs at a time (``cores`` when unset); each run gets
    ``cpus_per_run`` threads, or an equal share of the cores. Slots alternate between GPUs
    (GPU 0, GPU 1, GPU 0, GPU 1, ...) so that fewer jobs than slots spread out.
    """
    if jobs is not None and jobs < 1:
        raise UserError(f"--jobs must be at least 1, got {jobs}")
    if gpus_per_run < 0:
        raise UserError(f"--gpus-per-run must be >= 0, got {gpus_per_run:g}")
    if cpus_per_run is not None and not 1 <= cpus_per_run <= cores:
        raise UserError(f"--cpus-per-run must be between 1 and the {cores} usable cores, got {cpus_per_run}")
    fit = cores // (cpus_per_run or 1)
    if gpus_per_run == 0:
        groups: list[tuple[str, ...]] = [()] * (jobs or fit)
    elif not gpus:
        raise UserError(f"--gpus-per-run {gpus_per_run:g} asked for, but no GPU is visible "
                        "(CUDA_VISIBLE_DEVICES or torch); use --gpus-per-run 0 to run on CPU")
    elif gpus_per_run < 1:
        groups = [(gpu,) for _ in range(_runs_per_gpu(gpus_per_run)) for gpu in gpus]
    else:
        whole = int(gpus_per_run)
        if whole != gpus_per_run or whole > len(gpus):
            raise UserError(f"--gpus-per-run {gpus_per_run:g} needs a whole number of GPUs, at most "
                            f"the {len(gpus)} visible")
        groups = [tuple(gpus[i:i + whole]) for i in range(0, len(gpus) - whole + 1, whole)]
    if jobs is not None and jobs > len(groups):
        note(f"note: --jobs {jobs} is more than the {len(groups)} GPU slots; running {len(groups)} at a time")
    count = min(jobs or len(groups), len(groups))
    if count > fit:
        per = f" at {cpus_per_run} CPUs each" if cpus_per_run else ""
        note(f"note: {count} runs at a time do not fit the {cores} usable cores{per}; "
             f"running {fit} at a time")
        count = fit
    threads = cpus_per_run or max(1, cores // count)
    return [Slot(i, groups[i], threads) for i in range(count)]


def child_env(slot: Slot, base: dict[str, str] | None = None) -> dict[str, str]:
    """The environment of a run in ``slot``: its GPUs, the matching EGL device, its thread count."""
    env = dict(os.environ if base is None else base)
    env["CUDA_VISIBLE_DEVICES"] = ",".join(slot.gpus)
    if slot.gpus and slot.gpus[0].isdigit():
        env["MUJOCO_EGL_DEVICE_ID"] = slot.gpus[0]
    else:
        env.pop("MUJOCO_EGL_DEVICE_ID", None)
    set_threads(env, slot.threads)
    env["PYTHONUNBUFFERED"] = "1"
    return env


class _Tally:
    def __init__(self, planned: list[PlannedRun], say: Callable[[str], Any]):
        self.total = len(planned)
        self.final: dict[str, Outcome] = {}
        self.say = say
        for run in planned:
            if run.state in ("done", "failed"):
                self.final[run.spec.key] = Outcome(run.spec.key, run.state, None, run.env_steps,
                                                   run.spec.budget, message=run.error or "")

    def counts(self, active: int) -> str:
        done = sum(o.state == "done" for o in self.final.values())
        failed = sum(o.state in ("failed", "user_error") for o in self.final.values())
        return f"[{done}/{self.total} done, {failed} failed, {active} running]"

    def record(self, outcome: Outcome, active: int) -> None:
        self.final[outcome.key] = outcome
        self.say(f"{self.counts(active)} {outcome.describe()}")


def run_local(planned: list[PlannedRun], slots: list[Slot], retry_failed: bool = False, *,
              say: Callable[[str], Any] = print, poll_s: float = 0.2,
              recheck_s: float = 2.0) -> tuple[dict[str, Outcome], bool]:
    """Run the launchable runs of ``planned`` in ``slots``; returns the final outcomes and if interrupted.

    Runs held by another process are waited for and, once free, run here if still unfinished.
    """
    tally = _Tally(planned, say)
    queue: deque[RunSpec] = deque(run.spec for run in planned if run.to_launch)
    waiting: list[RunSpec] = [run.spec for run in planned if run.state == "running"]
    for spec in waiting:
        found = holder(spec.out)
        say(f"{spec.key} is held by {found.describe() if found else 'another process'}; waiting for it")
    free = list(slots)
    active: dict[int, ChildRun] = {}
    last_recheck = time.monotonic()
    with Interrupts() as interrupts:
        handled = 0
        while active or (not interrupts.count and (queue or waiting)):
            if interrupts.count > handled:
                handled = interrupts.count
                if handled == 1:
                    say(f"stopping: {len(active)} runs write a checkpoint and stop "
                        "(Ctrl-C again kills them)")
                    for child in active.values():
                        child.terminate()
                else:
                    say(f"killing {len(active)} runs; they resume from their last periodic checkpoint")
                    for child in active.values():
                        child.kill()
            while free and queue and not interrupts.count:
                spec = queue.popleft()
                found = holder(spec.out)
                if found is not None:  # taken by another sweep since planning: on to the next run
                    waiting.append(spec)
                    say(f"{spec.key} is held by {found.describe()}; running others first")
                    continue
                slot = free.pop(0)
                child = ChildRun(spec, child_env(slot)).start()
                active[slot.index] = child
                say(f"{tally.counts(len(active))} started {spec.key} on {slot.describe()} (pid {child.pid})")
            for index, child in list(active.items()):
                outcome = child.poll()
                if outcome is None:
                    continue
                del active[index]
                free.append(next(s for s in slots if s.index == index))
                free.sort(key=lambda s: s.index)
                if outcome.state == "busy":
                    waiting.append(child.spec)
                    say(f"{child.spec.key} was taken by another process meanwhile; waiting for it")
                else:
                    tally.record(outcome, len(active))
            if waiting and time.monotonic() - last_recheck >= recheck_s:
                last_recheck = time.monotonic()
                for spec in list(waiting):
                    if holder(spec.out) is not None:
                        continue
                    waiting.remove(spec)
                    try:
                        again = classify(spec, retry_failed)
                    except UserError as error:  # left damaged by the other process: report, go on
                        damaged = Outcome(spec.key, "user_error", None, 0, spec.budget, message=str(error))
                        tally.record(damaged, len(active))
                        continue
                    if again.to_launch:
                        queue.append(spec)  # behind the runs nobody holds
                        continue
                    why = "finished by another process" if again.state == "done" else again.error or ""
                    outcome = Outcome(spec.key, again.state, None, again.env_steps, spec.budget, message=why)
                    tally.record(outcome, len(active))
            time.sleep(poll_s)
    return tally.final, bool(interrupts.count)
