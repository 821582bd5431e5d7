"""A progress line for long runs: env steps, updates, steps/s, ETA and the last evaluation return."""

from __future__ import annotations

import sys

from tqdm import tqdm

__all__ = ["Progress", "note"]


def note(line: str) -> None:
    """Tell the user something on stderr (where the progress bar is), not on the result's stdout."""
    print(line, file=sys.stderr, flush=True)


class Progress:
    """A thin tqdm bar over env steps; silent when disabled (tests, pipes, sweeps)."""

    def __init__(self, total: int, initial: int, enabled: bool):
        self._bar = tqdm(
            total=total, initial=initial, unit="step", dynamic_ncols=True, disable=not enabled, smoothing=0.05
        )
        self._last = initial

    def update(self, env_steps: int, updates: int, last_eval: float | None) -> None:
        """Advance to ``env_steps`` and show the counters."""
        if self._bar.disable:
            return
        self._bar.update(env_steps - self._last)
        self._last = env_steps
        if updates % 10 == 0:
            ret = "-" if last_eval is None else f"{last_eval:.1f}"
            self._bar.set_postfix_str(f"updates={updates} eval={ret}", refresh=False)

    def close(self) -> None:
        """Finish the bar."""
        self._bar.close()
