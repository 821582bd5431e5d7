"""Ctrl-C and SIGTERM to a sweep or a run, counted instead of raised, so runs stop in order.

``Interrupts``: the first makes every run of a sweep checkpoint and stop; a second kills them. Counting also
works when the sweep was started with SIGINT ignored (a background job of a non-interactive shell), where
Python raises no KeyboardInterrupt. It takes over a signal ``md_bench.startup_signals`` held while the
process started. ``interrupted_exit``: how ``md-bench run`` and the worker end on an interrupt they could
not finish a checkpoint after.
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path
from typing import Any

from md_bench.errors import EXIT_STOPPED
from md_bench.startup_signals import STOP_SIGNALS, StartupSignals, take_pending

__all__ = ["Interrupts", "StartupSignals", "interrupted_exit"]


class Interrupts:
    """While entered, SIGINT and SIGTERM only increase ``count`` (handlers exist only in the main thread)."""

    def __init__(self) -> None:
        self.count = 0
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> Interrupts:
        for sig in STOP_SIGNALS:
            try:
                self._previous[sig] = signal.signal(sig, self._handle)
            except ValueError:  # not the main thread
                pass
            else:
                self.count += len(take_pending(self._previous[sig]))
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        self.count += 1

    def __exit__(self, *exc: Any) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def interrupted_exit(out: Path, error: KeyboardInterrupt) -> int:
    """Say how a run stopped by a signal it could not finish its checkpoint after, and return the code.

    ``EXIT_STOPPED`` when ``out`` holds a whole checkpoint to resume from (checkpoints are swapped in by
    renames, so an interrupted write leaves the last one whole), else 128 + the signal, as a shell reports
    a process the signal ended.
    """
    from md_bench.training.run_dir import RunDir

    name = str(getattr(error, "signal", None) or "SIGINT")
    run = RunDir(out)
    if run.has_checkpoint():
        steps = run.checkpoint_steps()
        print(f"md-bench: stopped by {name}; {out} resumes from its checkpoint at {steps} env steps when "
              "rerun", file=sys.stderr, flush=True)
        return EXIT_STOPPED
    print(f"md-bench: stopped by {name} before a checkpoint was written; rerunning starts {out} from step 0",
          file=sys.stderr, flush=True)
    return 128 + int(getattr(signal.Signals, name, signal.SIGINT))
