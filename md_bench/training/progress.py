"""Progress of a run: a tqdm bar on a terminal, else a plain line every N env steps or every minute.

Off a terminal (a log file, nohup, a cluster job, a sweep's launch.log) a bar prints nothing useful, so a
line is printed instead: env steps, env steps/s, updates, the last evaluation and an ETA. The rate and ETA
count only the time since updates began: the prefill (random actions, no updates) is many times faster
than training and would make the ETA far too short.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO

from tqdm import tqdm

__all__ = ["Progress", "format_duration", "note"]


def note(line: str) -> None:
    """Tell the user something on stderr (where the progress bar is), not on the result's stdout."""
    print(line, file=sys.stderr, flush=True)


def format_duration(seconds: float) -> str:
    """``45 s``, ``12 min``, ``3.4 h``: short enough for a progress line."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 90 * 60:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


class Progress:
    """A tqdm bar over env steps on a terminal (``bar``), else a line every ``every_steps`` or ``every_s``."""

    def __init__(self, total: int, initial: int, bar: bool, stream: TextIO | None = None,
                 every_steps: int | None = None, every_s: float = 60.0,
                 clock: Callable[[], float] = time.monotonic):
        self._stream = stream or sys.stderr
        self._lines = not self._stream.isatty()  # off a terminal: lines whatever ``bar`` says
        # tqdm's own ETA counts the prefill's fast steps; the postfix carries the ETA of ``eta`` instead
        self._bar = tqdm(total=total, initial=initial, unit="step", dynamic_ncols=True,
                         disable=self._lines or not bar, smoothing=0.05, file=self._stream,
                         bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}, {rate_fmt}{postfix}]")
        self.total, self._last = total, initial
        self.every_steps = every_steps or max(1000, total // 20)
        self.every_s, self._clock = every_s, clock
        self._next_step = (initial // self.every_steps + 1) * self.every_steps
        self._last_line = clock()
        self._start: tuple[float, int] | None = None  # (time, env steps) when updates began

    def update(self, env_steps: int, updates: int, last_eval: float | None,
               last_eval_step: int | None = None) -> None:
        """Advance to ``env_steps`` and show the counters (a line when one is due)."""
        now = self._clock()
        if updates > 0 and self._start is None:
            self._start = (now, env_steps)
        if self._lines:
            if env_steps >= self._next_step or now - self._last_line >= self.every_s:
                self._print_line(now, env_steps, updates, last_eval, last_eval_step)
            return
        if self._bar.disable:
            return
        self._bar.update(env_steps - self._last)
        self._last = env_steps
        if updates % 10 == 0:
            ret = "-" if last_eval is None else f"{last_eval:.1f}"
            self._bar.set_postfix_str(f"updates={updates} eval={ret} ETA={self.eta(now, env_steps)}",
                                      refresh=False)

    def rate(self, now: float, env_steps: int) -> float | None:
        """Env steps per second since updates began (None before they do, or too soon to tell)."""
        if self._start is None or now <= self._start[0] or env_steps <= self._start[1]:
            return None
        return (env_steps - self._start[1]) / (now - self._start[0])

    def eta(self, now: float, env_steps: int) -> str:
        """Time left at the rate since updates began; ``after the prefill`` before they do."""
        rate = self.rate(now, env_steps)
        if rate is None:
            return "after the prefill" if self._start is None else "-"
        return format_duration(max(0, self.total - env_steps) / rate)

    def _print_line(self, now: float, env_steps: int, updates: int, last_eval: float | None,
                    last_eval_step: int | None) -> None:
        rate = self.rate(now, env_steps)
        speed = "prefill (random actions)" if self._start is None else (
            "-" if rate is None else f"{rate:.1f} env steps/s")
        ret = "-" if last_eval is None else f"{last_eval:.1f}" + (
            f" at {last_eval_step}" if last_eval_step is not None and last_eval_step >= 0 else "")
        pct = 100 * env_steps / self.total if self.total else 100
        print(f"md-bench: {env_steps}/{self.total} env steps ({pct:.0f}%), {speed}, {updates} updates, "
              f"last eval {ret}, ETA {self.eta(now, env_steps)}", file=self._stream, flush=True)
        self._last_line = now
        while self._next_step <= env_steps:
            self._next_step += self.every_steps

    def close(self) -> None:
        """Finish the bar."""
        self._bar.close()

