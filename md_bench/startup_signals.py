"""Stop signals held while a command starts: ``md-bench run`` spends seconds importing torch.

A SIGTERM or Ctrl-C in that time would otherwise kill the process (exit 143, or a KeyboardInterrupt
traceback) although a checkpoint may be there to resume. ``StartupSignals`` holds it instead; the handler
installed next (the training loop's, or a sweep's ``Interrupts``) finds it on the handler it replaces and
acts on it before the first step, so a run with a checkpoint still exits with 75. A second one while
starting ends the process at once, in one line (nothing has been trained by then).

Only ``signal`` and ``sys``: the console script installs it before importing anything else.
"""

from __future__ import annotations

import signal
import sys
from typing import Any

__all__ = ["STOP_SIGNALS", "StartupSignals", "hold_while_starting", "take_pending"]

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def take_pending(previous: Any) -> list[int]:
    """Signals a ``StartupSignals`` handler held before the caller's handler replaced it (then cleared)."""
    pending = getattr(previous, "pending", None)
    if not pending:
        return []
    taken = list(pending)
    pending.clear()
    return taken


class StartupSignals:
    """While entered, SIGINT and SIGTERM are held in ``pending`` for the handler that takes over later.

    The handler itself is this object (``signal.getsignal`` returns it), so whoever installs the next
    handler finds the held signals on what it replaced, without importing this module.
    """

    def __init__(self) -> None:
        self.pending: list[int] = []
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> StartupSignals:
        for sig in STOP_SIGNALS:
            try:
                self._previous[sig] = signal.signal(sig, self)
            except ValueError:  # not the main thread
                pass
            else:
                self.pending += [s for s in take_pending(self._previous[sig]) if s not in self.pending]
        return self

    def __call__(self, signum: int, frame: Any) -> None:
        """The handler: hold the first signal; a second one ends the process."""
        if self.pending:  # a second one: stop now (SystemExit prints no traceback)
            name = signal.Signals(signum).name
            print(f"md-bench: stopped by {name} while starting; nothing was trained", file=sys.stderr,
                  flush=True)
            raise SystemExit(128 + signum)
        self.pending.append(signum)

    def __exit__(self, *exc: Any) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def hold_while_starting(argv: list[str]) -> None:
    """For the console script's ``md-bench run``: hold stop signals from the first line of ``main`` on.

    Left installed (the process ends with ``main``); ``md-bench run``'s own ``StartupSignals`` takes over
    what it held. Not for in-process callers, whose handlers it would replace for good.
    """
    if argv[:1] == ["run"]:
        StartupSignals().__enter__()
