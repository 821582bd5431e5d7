"""The statistics behind the tables, each defined once, with the paper's vague choices as switches.

The paper (Tables threshold-90..75) reports "environment steps required to reach X% of DreamerV3's maximum
return" as "Mean +- Std" but prints one number per cell. Here:

- threshold: tau_X = X/100 * M_task, with M_task = DreamerV3's maximum return on the task (or `max_of`'s, or
  the highest maximum of any method, `max_of="best"`, or a fixed score, `score`), a method's maximum being
  either the maximum over the grid of its seed-mean curve (`ref_max="mean-curve"`, default) or the mean over
  seeds of each seed's own maximum (`ref_max="per-seed"`), after the optional smoothing. Only the fixed
  score and the best method's maximum treat every method alike: a method whose maximum is its last point
  reaches X% of its own maximum by construction;
- hitting step: the first grid point at which a curve is >= tau_X; of the method's seed-mean curve
  (`hit="mean-curve"`, default, one number as printed in the paper) or of each seed's curve, reported as
  mean +- std over the seeds that reach it (`hit="per-seed"`, the caption's "Mean +- Std");
- curves are aligned on a common grid (`align.py`) and smoothed with a trailing moving average of
  `smooth` grid points (1 = none) before both the maximum and the hitting step are read;
- uncertainty: a percentile bootstrap over seeds (`bootstrap_hits`): the seeds of each method are resampled
  with replacement, the same statistic is read off each resample with tau_X held at its point estimate, and
  a resample that never reaches tau_X counts as never (+inf), so an interval bound can be "never". Each
  (method, task, statistic) draws from its own generator, seeded by `--seed` and its name (`key_rng`), so a
  number gets the same interval in every table and whatever else is loaded. With few seeds (< 5) the
  percentile interval is no 95% interval: it lies within the range of the seeds, which holds the median
  with probability 1 - 2 / 2^n (75% at n = 3); the footers say so.

The final return of a seed (Table performance-comparison) is the mean of its logged returns in the last
`final_window` fraction of its own steps (0 = the last logged point).
"""

from __future__ import annotations

import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from md_bench.analysis.align import Aligned
from md_bench.analysis.curves import seed_key
from md_bench.analysis.labels import NAMES, Names
from md_bench.errors import UserError

__all__ = [
    "MODES",
    "Interval",
    "ThresholdSpec",
    "bootstrap_hits",
    "final_returns",
    "SMALL_N",
    "first_hit",
    "hitting_steps",
    "key_rng",
    "small_n_note",
    "percentile_interval",
    "reference_max",
    "resampled_means",
]

MODES: tuple[str, ...] = ("mean-curve", "per-seed")
BEST = "best"  # --max-of best: the highest maximum of any method, per task
SMALL_N = 5  # seeds below which a percentile interval is the seeds' spread, not a 95% interval
# Elements of one bootstrap chunk (resamples x seeds x grid points): 2M float64 = 16 MB, whatever the input.
_CHUNK = 2**21


@dataclass(frozen=True)
class ThresholdSpec:
    """How threshold steps are computed; `describe` prints the choice under every table."""

    reference: str = "dreamerv3"
    ref_max: str = "mean-curve"
    max_of: str | None = None  # whose maximum sets the thresholds: a method, BEST, or None = the reference
    score: float | None = None  # a fixed score per task instead of any method's maximum (--max-of SCORE)
    hit: str = "mean-curve"
    smooth: int = 1
    grid_step: float | None = None
    reps: int = 0  # bootstrap resamples for the intervals (0 = none)
    seed: int = 0
    confidence: float = 0.95

    def __post_init__(self) -> None:
        for name in ("ref_max", "hit"):
            if getattr(self, name) not in MODES:
                raise UserError(f"{name} must be one of {', '.join(MODES)}, got {getattr(self, name)!r}")
        if self.smooth < 1:
            raise UserError(f"--smooth must be >= 1 grid points (1 = no smoothing), got {self.smooth}")
        if self.grid_step is not None and not self.grid_step > 0:
            raise UserError(f"--grid-step must be > 0 env steps, got {self.grid_step}")
        if self.reps < 0:
            raise UserError(f"--reps must be >= 0 (0 = no intervals), got {self.reps}")
        if self.score is not None and not self.score > 0:
            raise UserError(f"--max-of SCORE must be > 0, got {self.score:g}")

    @property
    def base(self) -> str:
        """The method whose maximum return per task defines the X% thresholds (BEST: each task's best)."""
        return self.max_of or self.reference

    @property
    def base_option(self) -> str:
        """The CLI option that chose `base`, for error messages."""
        return "--max-of" if self.max_of else "--reference"

    @property
    def symmetric(self) -> bool:
        """Thresholds that favour no method: a fixed score, or the best method's maximum."""
        return self.score is not None or self.max_of == BEST

    def of_text(self, names: Names = NAMES) -> str:
        """What X% is taken of, for titles: `Dreamer V3's maximum`, `the best method's maximum`, `1000`."""
        if self.score is not None:
            return f"a fixed score of {self.score:g}"
        if self.max_of == BEST:
            return "the best method's maximum return"
        return f"{names(self.base)}'s maximum return"

    def level_base(self, aligned: dict[str, Aligned]) -> tuple[float, str] | None:
        """M_task and who set it (a method id, or '' for a fixed score); None if `base` has no curves here."""
        if self.score is not None:
            return self.score, ""
        if self.max_of == BEST:
            maxima = {m: reference_max(run, self.ref_max) for m, run in aligned.items()}
            best = max(maxima, key=lambda m: maxima[m])
            return maxima[best], best
        if self.base not in aligned:
            return None
        return reference_max(aligned[self.base], self.ref_max), self.base

    def describe(self, names: Names = NAMES) -> str:
        """One line stating every choice, the threshold's base named as the first thing."""
        maximum = (
            "the maximum of its seed-mean curve"
            if self.ref_max == "mean-curve"
            else "the mean over its seeds of each seed's maximum"
        )
        hit = (
            "first grid step where the method's seed-mean curve reaches it"
            if self.hit == "mean-curve"
            else "first grid step where each seed reaches it, mean +- std over the seeds that do "
            "(k/n = seeds that reach it)"
        )
        grid = (
            f"{self.grid_step:g} env steps (--grid-step)"
            if self.grid_step
            else "each method's own median logged spacing"
        )
        smooth = f"trailing mean over {self.smooth} grid points" if self.smooth > 1 else "none"
        if self.score is not None:
            base = f"a fixed score of {self.score:g} on every task (--max-of {self.score:g}; symmetric)"
        elif self.max_of == BEST:
            base = (
                f"the best method's maximum return per task (--max-of best; symmetric), a method's maximum "
                f"being {maximum}"
            )
        else:
            option = "--max-of" if self.max_of else "--reference"
            base = (
                f"{names(self.base)}'s maximum return per task ({option}; not symmetric: it favours "
                f"{names(self.base)}), {maximum}"
            )
        return (
            f"Threshold X% = X/100 x {base}; hitting step = {hit} (a hit at step 0 is a hit); seeds "
            f"interpolated onto a grid spaced by {grid}; smoothing: {smooth}."
        )

    def describe_intervals(self) -> str:
        """One line on the bootstrap intervals printed in brackets."""
        if not self.reps:
            return "No intervals (--reps 0)."
        return (
            f"[low, high] = {self.confidence:.0%} percentile bootstrap over the n seeds of the cell (n in "
            f"'Seeds per'; {self.reps} resamples of each method's seeds, seed {self.seed}, one generator "
            "per method and task; the threshold is held at its point estimate); N/A in an interval = those "
            "resamples never reach the threshold; '; k/n' = only k of n resamples reach it; no interval for "
            "a single seed."
        )


def key_rng(seed: int, *key: object) -> np.random.Generator:
    """A generator of its own for one (method, task, statistic): the same draws whatever else is computed."""
    return np.random.default_rng([seed, zlib.crc32("|".join(map(str, key)).encode())])


def small_n_note(seeds: dict[str, int], names: Names = NAMES) -> str | None:
    """The footer line for methods with fewer than SMALL_N seeds (their intervals are the seeds' spread)."""
    few = {m: n for m, n in seeds.items() if 1 < n < SMALL_N}
    if not few:
        return None
    listing = ", ".join(f"{names(m)} (n = {n})" for m, n in few.items())
    n = min(few.values())
    return (
        f"Few seeds: {listing}. With n < {SMALL_N} a percentile interval is not a 95% interval: it lies "
        f"within the range of the n seeds, which holds the median with probability 1 - 2/2^n "
        f"({1 - 2 / 2**n:.0%} at n = {n}); read it as the seeds' spread."
    )


@dataclass(frozen=True)
class Interval:
    """A bootstrap interval and how many of the resamples had a finite value (reached the threshold)."""

    low: float
    high: float
    hits: int
    reps: int


def percentile_interval(samples: np.ndarray, confidence: float, hits: int | None = None) -> Interval:
    """Percentile interval of bootstrap samples; +inf (never reached) sorts last, NaN (undefined) is dropped.

    The bounds are resampled values themselves (the lower and upper order statistics), so no arithmetic
    ever touches an infinite sample.
    """
    s = np.sort(samples[~np.isnan(samples)])
    finite = int(np.isfinite(samples).sum()) if hits is None else hits
    if s.size == 0:
        return Interval(float("nan"), float("nan"), finite, samples.size)
    alpha = (1.0 - confidence) / 2.0
    lo = s[int(np.floor(alpha * (s.size - 1)))]
    hi = s[int(np.ceil((1.0 - alpha) * (s.size - 1)))]
    return Interval(float(lo), float(hi), finite, samples.size)


def first_hit(grid: np.ndarray, curve: np.ndarray, level: float) -> float:
    """First grid step where `curve >= level` (NaN points never count); NaN if never reached."""
    hits = np.flatnonzero(np.nan_to_num(curve, nan=-np.inf) >= level)
    return float(grid[hits[0]]) if hits.size else float("nan")


def reference_max(ref: Aligned, how: str) -> float:
    """M_task: the reference method's maximum return on a task (see the module docstring)."""
    if how == "mean-curve":
        curve = ref.mean_curve()
        if np.isnan(curve).all():
            raise UserError("the reference method's seeds share no common steps; check the grid step")
        return float(np.nanmax(curve))
    return float(np.nanmean(np.nanmax(ref.values, axis=1)))


def hitting_steps(run: Aligned, level: float, how: str) -> np.ndarray:
    """Hitting steps: one value for the seed-mean curve, or one per seed (NaN = never reached)."""
    if how == "mean-curve":
        return np.array([first_hit(run.grid, run.mean_curve(), level)])
    return np.array([first_hit(run.grid, row, level) for row in run.values])


def resampled_means(values: np.ndarray, idx: np.ndarray) -> Iterator[tuple[int, np.ndarray]]:
    """Seed means of the resamples `idx` [R, S] of `values` [S, G]: (first resample, means [chunk, G]).

    Chunks hold at most `_CHUNK` elements (resamples x seeds x grid points), so memory stays bounded
    whatever the number of resamples, seeds or grid points.
    """
    chunk = max(1, _CHUNK // max(1, values.size))
    for start in range(0, len(idx), chunk):
        yield start, values[idx[start : start + chunk]].mean(axis=1)


def bootstrap_hits(
    run: Aligned, levels: Sequence[float], how: str, reps: int, rng: np.random.Generator
) -> np.ndarray:
    """The hitting-step statistic of `reps` resamples of the seeds, [len(levels), reps]; +inf = never.

    `mean-curve`: the first grid step where the resample's seed-mean curve reaches the level, over the grid
    points every seed covers (as the point estimate). `per-seed`: the mean hitting step over the resampled
    seeds that reach it.
    """
    n = len(run.seeds)
    idx = rng.integers(0, n, size=(reps, n))
    out = np.full((len(levels), reps), np.inf)
    if how == "per-seed":
        per_seed = np.array([[first_hit(run.grid, row, lv) for row in run.values] for lv in levels])
        for i in range(len(levels)):
            drawn = per_seed[i][idx]  # [reps, n]
            count = (~np.isnan(drawn)).sum(axis=1)
            total = np.nansum(drawn, axis=1)
            out[i] = np.where(count > 0, total / np.maximum(count, 1), np.inf)
        return out
    ok = run.common()
    grid, values = run.grid[ok], run.values[:, ok]
    if grid.size == 0:
        return out
    for start, means in resampled_means(values, idx):
        for i, level in enumerate(levels):
            above = means >= level
            out[i, start : start + len(means)] = np.where(
                above.any(axis=1), grid[above.argmax(axis=1)], np.inf
            )
    return out


def final_returns(group: pd.DataFrame, window: float) -> pd.Series:
    """Final return per seed: mean of the returns logged in the last `window` fraction of its steps."""
    if not 0.0 <= window < 1.0:
        raise UserError(f"--final-window must be in [0, 1), got {window}")
    out = {}
    for seed, s in group.groupby("seed"):
        last = s["step"].max()
        lo = last * (1.0 - window)
        out[str(seed)] = float(s.loc[s["step"] >= lo, "return"].mean())
    return pd.Series(out).loc[sorted(out, key=seed_key)]
