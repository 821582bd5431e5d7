"""Ctrl-C and SIGTERM to a sweep, counted instead of raised, so the sweep can stop its runs in order.

The first makes every run checkpoint and stop; a second kills them. Counting also works when the sweep was
started with SIGINT ignored (a background job of a non-interactive shell), where Python raises no
KeyboardInterrupt.
"""

from __future__ import annotations

import signal
from typing import Any

__all__ = ["Interrupts"]


class Interrupts:
    """While entered, SIGINT and SIGTERM only increase ``count`` (handlers exist only in the main thread)."""

    def __init__(self) -> None:
        self.count = 0
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> Interrupts:
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._previous[sig] = signal.signal(sig, self._handle)
            except ValueError:  # not the main thread
                pass
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        self.count += 1

    def __exit__(self, *exc: Any) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
