"""Reliable reach of a ring, the area under the evaluation-return curve, and post-prefill first hitting times.

The first hitting time of a training episode measures luck as much as learning: issue 25 found most ring-2
hits within the first few hundred updates, while the actor was still near-random. *Reliable reach* asks
instead when the learned (mode) policy gets there from most starts, and keeps getting there: the earliest
evaluation step ``s`` such that at ``s`` and at every later evaluation at least ``threshold`` (80%) of the
evaluation episodes reach ring K within ``within`` (500) steps.

Why sustained rather than the first evaluation that passes: 8 episodes from fixed starts are one look at
one checkpoint, and a half-trained mode policy can pass one evaluation and fail the next; the issue's "the
first env step *after which*" asks for a property the policy keeps. Sustained, the step is the one after the
last failing evaluation, so a dip resets it and the value cannot move earlier with more evaluations, only
later (if a run went on past its budget and dipped). A run whose last evaluation fails is *censored*: its
reach is "> the last evaluated step", a one-sided bound (``paired.Time(last_step, censored=True)``).

*Held reach* (``streak=k``, a secondary metric): the earliest step that starts ``k`` passing evaluations in a
row. It was declared when the mech ladder's first 7 runs had finished and before any other had, because
sustained reach turns a run into a censored one when a policy that passed for many evaluations dips at the
very end (the oracle arm's seed 0: 8/8 from 16k to 22k, 5/8 at 28-30k). A later dip does not undo a
streak, and a passing tail counts however short, as it does for sustained reach: held reach is never later
than reliable reach, and is censored only where that is and no ``k`` passes in a row came earlier.

Evaluation episodes come from ``eval_episodes.jsonl`` rows: ``step`` (env step of the evaluation),
``episode``, ``return``, ``ring2_step``/``ring3_step`` (step within the episode, from 1, of the first arrival
in the ring; null or negative if never).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import pandas as pd

from md_bench.study.hitting import RINGS
from md_bench.study.paired import Bounded, Time, format_steps

__all__ = ["Reach", "eval_returns", "format_reach", "post_prefill_hits", "reliable_reach", "return_auc",
           "ring_fractions"]


@dataclass(frozen=True)
class Reach:
    """The reliable reach of one ring in one run, on the clock ``env step - offset``."""

    ring: int
    step: int | None  # the reliable-reach step; None when censored
    last_step: int  # the last complete evaluation: the bound when censored
    evaluations: int  # complete evaluations used
    incomplete: int  # evaluation steps left out for having fewer episodes than the others

    @property
    def censored(self) -> bool:
        """The condition does not hold at the last evaluation."""
        return self.step is None

    @property
    def time(self) -> Time:
        """The reach as a time for ``paired.compare`` (the last evaluated step as a bound if censored)."""
        return Time(float(self.last_step), True) if self.step is None else Time(float(self.step))


def _complete(evals: pd.DataFrame, episodes: int | None) -> tuple[pd.DataFrame, int]:
    """The rows of complete evaluations (one row per episode) and how many steps were incomplete."""
    if evals.empty or "step" not in evals:
        return pd.DataFrame(columns=["step", "return"]), 0
    if "episode" in evals:
        evals = evals.drop_duplicates(["step", "episode"], keep="last")
    counts = evals.groupby("step").size()
    expected = int(counts.max()) if episodes is None else int(episodes)
    full = counts.index[counts >= expected]
    return evals[evals["step"].isin(full)], int((counts < expected).sum())


def ring_fractions(
    evals: pd.DataFrame, ring: int, within: int = 500, episodes: int | None = None
) -> tuple[pd.DataFrame, int]:
    """Per complete evaluation step: episodes, how many reached ``ring`` within ``within`` steps, fraction.

    An evaluation counts as complete with ``episodes`` rows (default: as many as the fullest evaluation);
    the number of incomplete ones (a run killed mid-evaluation) is returned beside the table.
    """
    rows, incomplete = _complete(evals, episodes)
    if rows.empty:
        return pd.DataFrame(columns=["step", "episodes", "reached", "fraction"]), incomplete
    column = f"ring{ring}_step"
    first = pd.to_numeric(rows[column], errors="coerce") if column in rows else pd.Series(np.nan, rows.index)
    reached = (first >= 1) & (first <= within)
    table = (pd.DataFrame({"step": rows["step"].astype(np.int64), "reached": reached.astype(np.int64)})
             .groupby("step", sort=True)["reached"].agg(["size", "sum"])
             .rename(columns={"size": "episodes", "sum": "reached"}).reset_index())
    table["fraction"] = table["reached"] / table["episodes"]
    return table, incomplete


def reliable_reach(
    evals: pd.DataFrame, ring: int, threshold: float = 0.8, within: int = 500, offset: int = 0,
    episodes: int | None = None, streak: int | None = None,
) -> Reach:
    """The earliest evaluation step from which every evaluation has >= ``threshold`` reaching ``ring``.

    With ``streak=k``: the earliest step that starts ``k`` evaluations in a row with >= ``threshold``, or
    the sustained step if that is earlier (a passing tail shorter than ``k``).

    Steps are reported as ``step - offset`` (``offset`` = the prefill for the post-prefill clock; a reach
    at the first evaluation after the prefill is then 0, which a log-ratio cannot take). The fraction is
    compared with a tolerance of 1e-9, so exactly 80% (8 of 10) passes.
    """
    if not 0 < threshold <= 1:
        raise ValueError(f"threshold must be in (0, 1], got {threshold!r}")
    if streak is not None and streak < 1:
        raise ValueError(f"streak must be at least 1, got {streak!r}")
    table, incomplete = ring_fractions(evals, ring, within, episodes)
    if table.empty:
        raise ValueError(f"no complete evaluation to measure the reach of ring {ring} on")
    steps = table["step"].to_numpy(dtype=np.int64) - int(offset)
    passed = table["fraction"].to_numpy(dtype=np.float64) >= threshold - 1e-9
    failed = np.nonzero(~passed)[0]
    start = 0 if failed.size == 0 else int(failed[-1]) + 1  # the passing tail: sustained reach
    if streak is not None and passed.size >= streak:  # np.convolve would swap a shorter input
        runs = np.convolve(passed.astype(np.int64), np.ones(streak, dtype=np.int64), "valid")
        full = np.nonzero(runs == streak)[0]
        start = min(start, int(full[0])) if full.size else start
    step = int(steps[start]) if start < steps.size else None
    return Reach(int(ring), step, int(steps[-1]), int(steps.size), incomplete)


def eval_returns(evals: pd.DataFrame, episodes: int | None = None) -> pd.Series:
    """The mean return of each complete evaluation, indexed by its env step (sorted)."""
    rows, _ = _complete(evals, episodes)
    if rows.empty:
        return pd.Series(dtype=np.float64)
    return rows.groupby("step", sort=True)["return"].mean()


def return_auc(evals: pd.DataFrame, episodes: int | None = None) -> float:
    """Area under the mean evaluation return over env steps (trapezoid) over the step span: a mean return.

    One evaluation gives its mean return; none gives NaN. Incomplete evaluations are left out.
    """
    curve = eval_returns(evals, episodes)
    if curve.empty:
        return float("nan")
    x = curve.index.to_numpy(dtype=np.float64)
    y = curve.to_numpy(dtype=np.float64)
    if x.size == 1:
        return float(y[0])
    return float(np.sum((y[1:] + y[:-1]) / 2 * np.diff(x)) / (x[-1] - x[0]))


def post_prefill_hits(
    episodes: pd.DataFrame, prefill: int, budget: int, rings: Iterable[int] = RINGS
) -> dict[int, Time]:
    """First hitting time of each ring by the policy, on a clock that starts when the prefill ends.

    From training ``episodes.jsonl`` rows (``step``, ``length``, ``ring<K>_step``, -1 if none): a hit at env
    step ``step - length + ring<K>_step`` counts if it is past ``prefill`` and is reported minus
    ``prefill`` (so >= 1); never hit gives ``Time(budget - prefill, censored=True)``. An episode's log holds
    only its first arrival, so in an episode that straddles the prefill's end a later arrival by the policy
    is not seen; with the prefill a whole number of episodes (1,000 = 2 x 500 at ``cpu``) none does.
    """
    horizon = float(budget - prefill)
    out: dict[int, Time] = {}
    for ring in rings:
        column = f"ring{ring}_step"
        if episodes.empty or column not in episodes:
            out[ring] = Time(horizon, True)
            continue
        within = pd.to_numeric(episodes[column], errors="coerce").fillna(-1).to_numpy(dtype=np.int64)
        start = episodes["step"].to_numpy(dtype=np.int64) - episodes["length"].to_numpy(dtype=np.int64)
        hits = (start + within)[(within >= 1) & (start + within > prefill)] - prefill
        out[ring] = Time(float(hits.min())) if hits.size else Time(horizon, True)
    return out


def format_reach(reach: Reach) -> str:
    """``"12k"``, or ``"> 15k (censored)"`` where the condition fails at the last evaluation."""
    if reach.step is None:
        return f"> {format_steps(Bounded(float(reach.last_step)))} (censored)"
    return format_steps(Bounded(float(reach.step)))
