"""The statistics behind the tables, each defined once, with the paper's vague choices as switches.

The paper (Tables threshold-90..75) reports "environment steps required to reach X% of DreamerV3's maximum
return" as "Mean +- Std" but prints one number per cell. Here:

- threshold: tau_X = X/100 * M_task, with M_task = DreamerV3's maximum return on the task, either the maximum
  over the grid of its seed-mean curve (`ref_max="mean-curve"`, default) or the mean over seeds of each
  seed's own maximum (`ref_max="per-seed"`), after the optional smoothing;
- hitting step: the first grid point at which a curve is >= tau_X; of the method's seed-mean curve
  (`hit="mean-curve"`, default, one number as printed in the paper) or of each seed's curve, reported as
  mean +- std over the seeds that reach it (`hit="per-seed"`, the caption's "Mean +- Std");
- curves are aligned on a common grid (`align.py`) and smoothed with a trailing moving average of
  `smooth` grid points (1 = none) before both the maximum and the hitting step are read.

The final return of a seed (Table performance-comparison) is the mean of its logged returns in the last
`final_window` fraction of its own steps (0 = the last logged point).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from md_bench.analysis.align import Aligned
from md_bench.analysis.curves import seed_key
from md_bench.errors import UserError

__all__ = ["MODES", "ThresholdSpec", "final_returns", "first_hit", "hitting_steps", "reference_max"]

MODES: tuple[str, ...] = ("mean-curve", "per-seed")


@dataclass(frozen=True)
class ThresholdSpec:
    """How threshold steps are computed; `describe` prints the choice under every table."""

    reference: str = "dreamerv3"
    ref_max: str = "mean-curve"
    hit: str = "mean-curve"
    smooth: int = 1
    grid_step: float | None = None

    def __post_init__(self) -> None:
        for name in ("ref_max", "hit"):
            if getattr(self, name) not in MODES:
                raise UserError(f"{name} must be one of {', '.join(MODES)}, got {getattr(self, name)!r}")
        if self.smooth < 1:
            raise UserError(f"--smooth must be >= 1 grid points (1 = no smoothing), got {self.smooth}")
        if self.grid_step is not None and not self.grid_step > 0:
            raise UserError(f"--grid-step must be > 0 env steps, got {self.grid_step}")

    def describe(self) -> str:
        """One line stating every choice."""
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
        grid = f"{self.grid_step:g} env steps" if self.grid_step else "the median logged spacing of the task"
        smooth = f"trailing mean over {self.smooth} grid points" if self.smooth > 1 else "none"
        return (
            f"Threshold X% = X/100 x {self.reference}'s maximum return per task, {maximum}; "
            f"hitting step = {hit}; seeds interpolated onto a grid spaced by {grid}; smoothing: {smooth}."
        )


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
