"""Starting one worker process for one run, stopping it gracefully, and reading how it ended.

Every launcher goes through ``ChildRun``: the local launcher keeps several at once, a Slurm job or a Ray
task supervises exactly one. The child's stdout and stderr are appended to ``<run dir>/launch.log``.
On Linux the child gets SIGTERM when its supervisor dies (``PR_SET_PDEATHSIG``), so killing the sweep
with ``kill -9`` still lets every run write a checkpoint.
"""

from __future__ import annotations

import ctypes
import functools
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from md_bench.errors import DamagedFile
from md_bench.launch import worker
from md_bench.launch.plan import RunSpec, checkpoint_steps
from md_bench.training.run_dir import LAUNCH_LOG, RunDir

__all__ = [
    "LAUNCH_LOG",
    "THREAD_VARS",
    "ChildRun",
    "Outcome",
    "job_env",
    "read_outcome",
    "set_threads",
    "thread_count",
    "worker_command",
]

_PR_SET_PDEATHSIG = 1
THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS")


def thread_count(share: int, environ: dict[str, str] | None = None) -> int:
    """Threads per run: what the user set in ``OMP_NUM_THREADS`` (or ``MKL_NUM_THREADS``), else ``share``."""
    env = os.environ if environ is None else environ
    for var in THREAD_VARS:
        text = env.get(var, "").strip()
        if text.isdigit() and int(text) >= 1:
            return int(text)
    return max(1, share)


def set_threads(env: dict[str, str], share: int) -> None:
    """Give both thread variables one value: the user's own setting wins over the launcher's ``share``."""
    threads = str(thread_count(share, env))
    for var in THREAD_VARS:
        env.setdefault(var, threads)


@dataclass(frozen=True)
class Outcome:
    """How one attempt at a run ended.

    ``state``: done | failed | stopped (checkpointed after a signal; resumes) | busy (held by another
    process; not touched) | user_error | crashed (killed or died without recording a status; resumes).
    """

    key: str
    state: str
    exit_code: int | None
    env_steps: int = 0
    budget: int = 0
    last_eval: float | None = None
    message: str = ""

    def describe(self) -> str:
        """One progress line: what happened, how far the run got, and why if it did not finish."""
        last = "" if self.last_eval is None else f", eval {self.last_eval:.1f}"
        why = f": {self.message}" if self.message else ""
        return f"{self.state} {self.key} ({self.env_steps}/{self.budget} env steps{last}){why}"


def worker_command(spec: RunSpec) -> list[str]:
    """The worker's command line for ``spec``, with this interpreter."""
    return [sys.executable, "-m", "md_bench.launch.worker", *spec.worker_args()]


def _last_line(path: Path) -> str:
    try:
        with open(path, "rb") as handle:
            handle.seek(max(0, path.stat().st_size - 4096))
            text = handle.read().decode(errors="replace")
    except OSError:
        return ""
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return lines[-1] if lines else ""


#: How a worker's exit code reads: (state, message); None messages are filled in from the run.
_EXITS = {
    worker.EXIT_DONE: ("done", ""),
    worker.EXIT_FAILED: ("failed", None),
    worker.EXIT_STOPPED: ("stopped", "checkpoint written; resumes on the next sweep"),
    worker.EXIT_BUSY: ("busy", "held by another process; left alone"),
    worker.EXIT_USER_ERROR: ("user_error", None),
    # SIGTERM outside the training loop (while setting up, or during the final save): nothing is lost.
    -signal.SIGTERM: ("stopped", "SIGTERM outside the training loop; resumes from its last checkpoint"),
}


def read_outcome(spec: RunSpec, exit_code: int | None) -> Outcome:
    """Classify an ended attempt by the worker's exit code and what run.json now says."""
    run = RunDir(spec.out)
    try:
        meta = run.read_meta() if run.exists() else {}
    except DamagedFile:  # the worker said what is wrong on its last line, which becomes the message
        meta = {}
    if exit_code in _EXITS:
        state, message = _EXITS[exit_code]
    elif exit_code is not None and exit_code < 0:
        name = signal.Signals(-exit_code).name
        state, message = "crashed", f"killed by {name}; resumes from its last checkpoint"
    else:
        state, message = "crashed", f"exit code {exit_code}; resumes from its last checkpoint"
    if message is None:
        message = (meta.get("error") if state == "failed" else None) or _last_line(spec.out / LAUNCH_LOG)
    finished = state in ("done", "failed")
    steps = int(meta.get("env_steps") or 0) if finished else checkpoint_steps(spec.out)
    return Outcome(spec.key, state, exit_code, steps, spec.budget, meta.get("last_eval"), message)


def job_env(cpus: int, cpu_only: bool, base: dict[str, str] | None = None) -> dict[str, str]:
    """The environment of a run inside a scheduler's allocation (a Slurm job, a Ray task).

    The scheduler has set ``CUDA_VISIBLE_DEVICES``; the EGL device follows its first entry unless
    ``MUJOCO_EGL_DEVICE_ID`` is already set (set it yourself where EGL numbers devices differently).
    """
    env = dict(os.environ if base is None else base)
    if cpu_only:
        env["CUDA_VISIBLE_DEVICES"] = ""
    first = env.get("CUDA_VISIBLE_DEVICES", "").split(",")[0].strip()
    if first.isdigit():
        env.setdefault("MUJOCO_EGL_DEVICE_ID", first)
    set_threads(env, cpus)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _prctl() -> Callable[..., int] | None:
    """The C library's ``prctl``, found in the parent: a forked child of a threaded process cannot dlopen."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None


def _die_with_parent(prctl: Callable[..., int], parent: int) -> None:
    """``preexec_fn``: the child gets SIGTERM when the process that started it dies (``PR_SET_PDEATHSIG``)."""
    prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM))
    if os.getppid() != parent:  # the parent died before prctl took effect
        os.kill(os.getpid(), signal.SIGTERM)


class ChildRun:
    """One worker process for one run.

    A reaper thread waits for the process, so ``poll`` and ``wait`` never block on the process itself and
    can be called from a signal handler (submitit calls ``checkpoint`` from one while ``__call__`` waits).
    """

    def __init__(self, spec: RunSpec, env: dict[str, str] | None = None):
        self.spec = spec
        self.env = dict(os.environ if env is None else env)
        self.process: subprocess.Popen[bytes] | None = None
        self.terminated = False
        self._outcome: Outcome | None = None

    def start(self) -> ChildRun:
        """Start the worker in a session of its own (Ctrl-C in a terminal reaches only the sweep)."""
        self.spec.out.mkdir(parents=True, exist_ok=True)
        prctl = _prctl()
        preexec = None if prctl is None else functools.partial(_die_with_parent, prctl, os.getpid())
        command = worker_command(self.spec)
        with open(self.spec.out / LAUNCH_LOG, "ab") as log:
            log.write(f"=== {time.strftime('%Y-%m-%d %H:%M:%S')} {' '.join(command)}\n".encode())
            log.flush()
            self.process = subprocess.Popen(command, env=self.env, stdout=log,
                                            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                            start_new_session=True, preexec_fn=preexec)
        threading.Thread(target=self._reap, name=f"reap-{self.process.pid}", daemon=True).start()
        return self

    def _reap(self) -> None:
        assert self.process is not None
        code = self.process.wait()
        self._outcome = read_outcome(self.spec, code)

    @property
    def pid(self) -> int | None:
        """The worker's process id once started."""
        return None if self.process is None else self.process.pid

    def poll(self) -> Outcome | None:
        """The outcome once the worker has exited, else None."""
        return self._outcome

    def wait(self, timeout: float | None = None, poll_s: float = 0.2) -> Outcome | None:
        """The outcome once the worker exits; None if ``timeout`` seconds pass first."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while self._outcome is None:
            if deadline is not None and time.monotonic() >= deadline:
                return None
            time.sleep(poll_s)
        return self._outcome

    def terminate(self) -> None:
        """Ask the run to checkpoint and stop (SIGTERM); safe to call more than once or after it exited."""
        self.terminated = True
        self._send(signal.SIGTERM)

    def kill(self) -> None:
        """Stop the run at once (SIGKILL); it resumes from its last periodic checkpoint."""
        self._send(signal.SIGKILL)

    def _send(self, sig: signal.Signals) -> None:
        if self.process is not None and self._outcome is None and self.process.returncode is None:
            try:
                os.kill(self.process.pid, sig)
            except ProcessLookupError:
                pass

    def stop(self, grace_s: float) -> Outcome:
        """SIGTERM, wait up to ``grace_s`` for the checkpoint, then SIGKILL; returns the outcome."""
        self.terminate()
        outcome = self.wait(grace_s)
        if outcome is None:
            self.kill()
            outcome = self.wait()
        assert outcome is not None
        return outcome
