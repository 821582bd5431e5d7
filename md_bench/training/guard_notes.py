"""What a run's ``guard/*`` metrics say at its end, as lines for its summary (issue 26).

Mind Dreamer logs guards (docs/mind_dreamer.md, "Guards") into metrics.jsonl; a run whose generated starts
left the model's manifold should say so where a user looks, not only in a log. Each rule reads the median
of the last ``WINDOW`` logged rows that carry its metric (one noisy row decides nothing) and returns a line
only when the guard is out of its range; agents without guards get no lines.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from md_bench.errors import DamagedFile
from md_bench.logfiles import read_jsonl

__all__ = ["WINDOW", "guard_notes", "guard_notes_of_file", "metric_rows", "number", "recent_median"]

#: Logged rows (``run.log_every`` updates each) whose median a rule reads.
WINDOW = 10
#: The paper's claim for the cycle-error ratio, generated / imagined states: 43.5x lower.
PAPER_CYCLE_RATIO = 1 / 43.5
#: Above this share of its target's variance explained by the gap j, the RUF learns "how far", not "where".
GAP_SHARE_LIMIT = 0.5


def number(row: dict[str, Any], key: str) -> float:
    """``row[key]`` as a float; NaN where it is missing, not a number or not finite."""
    value = row.get(key)
    return float(value) if isinstance(value, int | float) and math.isfinite(value) else math.nan


def recent_median(values: Iterable[float]) -> tuple[float, int]:
    """(median, count) of the last ``WINDOW`` finite ``values``; (NaN, 0) when none is finite."""
    finite = [v for v in values if math.isfinite(v)][-WINDOW:]
    return (statistics.median(finite), len(finite)) if finite else (math.nan, 0)


def _recent(rows: list[dict[str, Any]], key: str) -> tuple[float, int] | None:
    median, count = recent_median(number(r, key) for r in rows)
    return (median, count) if count else None


def guard_notes(rows: Iterable[dict[str, Any]]) -> list[str]:
    """One line per guard out of range over the last logged rows of ``rows`` (metrics.jsonl objects)."""
    rows = list(rows)
    notes = []
    cycle = _recent(rows, "guard/cycle_err_ratio")
    if cycle is not None and cycle[0] > 1.0:
        notes.append(f"generated starts are off the model's manifold: their cycle error is {cycle[0]:.2f}x "
                     f"imagined states' (guard/cycle_err_ratio, median of the last {cycle[1]} logged rows; "
                     f"the paper claims {PAPER_CYCLE_RATIO:.3f}, 43.5x lower)")
    gap = _recent(rows, "guard/ruf_gap_share")
    if gap is not None and gap[0] > GAP_SHARE_LIMIT:
        notes.append(f"the RUF target is mostly the temporal gap: j explains {gap[0]:.0%} of its variance "
                     f"(guard/ruf_gap_share, median of the last {gap[1]} logged rows; above "
                     f"{GAP_SHARE_LIMIT:.0%} V_RUF rewards 'far away', not 'where'; see agent.md.ruf_boot)")
    return notes


def metric_rows(path: Path) -> list[dict[str, Any]]:
    """The rows of a metrics.jsonl file as a run being written reads them (a torn last row left out).

    For the notes at a run's end and in ``md-bench status``: a missing or damaged file gives no rows, so no
    note, never a failed run. Analyses of finished runs read with ``read_jsonl(path, done=True)``.
    """
    try:
        return read_jsonl(path, done=False)
    except DamagedFile:
        return []


def guard_notes_of_file(path: Path) -> list[str]:
    """:func:`guard_notes` of a metrics.jsonl file (:func:`metric_rows`: what reads of it)."""
    return guard_notes(metric_rows(path))
