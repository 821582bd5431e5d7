"""Seeds on a common step grid, so curves whose x values do not line up can be averaged and compared.

The grid of a task is uniform: it starts at the earliest step any run of the task logged and has a spacing
of `grid_step` env steps (by default the median spacing between consecutive logged steps of the task).
Each seed is linearly interpolated onto the grid inside its own logged range and is NaN outside it (no
extrapolation, so no invented values before the first evaluation or after the last one). Seeds logged on the
same uniform steps land on the grid unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from md_bench.analysis.curves import seed_key

__all__ = ["Aligned", "align_task", "median_spacing", "smooth_rows", "task_grid"]


@dataclass(frozen=True)
class Aligned:
    """One method on one task: seed s at grid point g is `values[s, g]` (S seeds x G grid points)."""

    grid: np.ndarray
    values: np.ndarray
    seeds: tuple[str, ...]

    def common(self) -> np.ndarray:
        """Grid points where every seed has a value (the range all seeds cover), bool [G]."""
        return ~np.isnan(self.values).any(axis=0)

    def mean_curve(self) -> np.ndarray:
        """Seed-mean curve [G]; NaN where some seed has no value, so the mean never mixes seed subsets."""
        out = np.full(self.grid.shape, np.nan)
        ok = self.common()
        out[ok] = self.values[:, ok].mean(axis=0)
        return out


def median_spacing(df: pd.DataFrame) -> float:
    """Median gap between consecutive logged steps within each seed (the default grid spacing)."""
    gaps = df.sort_values("step").groupby(["algo", "seed"])["step"].diff().dropna()
    gaps = gaps[gaps > 0]
    if gaps.empty:
        return float(max(df["step"].max(), 1.0))
    return float(gaps.median())


def task_grid(task_df: pd.DataFrame, grid_step: float | None = None) -> np.ndarray:
    """Uniform grid over the steps every run of one task logged."""
    step = float(grid_step) if grid_step else median_spacing(task_df)
    lo, hi = float(task_df["step"].min()), float(task_df["step"].max())
    n = int(np.floor((hi - lo) / step + 1e-9)) + 1
    return lo + step * np.arange(n)


def smooth_rows(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average over `window` grid points along the last axis, ignoring NaNs.

    Trailing (causal) so a smoothed curve at step t uses only returns logged up to t, and a hitting step
    read off it is never earlier than the data allow.
    """
    if window <= 1:
        return values
    frame = pd.DataFrame(np.atleast_2d(values).T)
    out = frame.rolling(window, min_periods=1).mean().to_numpy().T
    out[np.isnan(np.atleast_2d(values))] = np.nan
    return out.reshape(values.shape)


def _interp_seed(grid: np.ndarray, steps: np.ndarray, returns: np.ndarray) -> np.ndarray:
    eps = 1e-9 * max(1.0, float(np.abs(grid).max()))
    out = np.interp(grid, steps, returns)
    out[(grid < steps[0] - eps) | (grid > steps[-1] + eps)] = np.nan
    return out


def align_task(task_df: pd.DataFrame, grid_step: float | None = None, smooth: int = 1) -> dict[str, Aligned]:
    """Every method of one task on the task's grid, optionally smoothed per seed."""
    grid = task_grid(task_df, grid_step)
    out: dict[str, Aligned] = {}
    for algo, group in task_df.groupby("algo", sort=True):
        seeds = sorted(group["seed"].unique(), key=seed_key)
        rows = []
        for seed in seeds:
            s = group[group["seed"] == seed].sort_values("step")
            rows.append(_interp_seed(grid, s["step"].to_numpy(float), s["return"].to_numpy(float)))
        out[str(algo)] = Aligned(grid=grid, values=smooth_rows(np.stack(rows), smooth), seeds=tuple(seeds))
    return out
