"""Seeds on a common step grid, so curves whose x values do not line up can be averaged and compared.

Per-episode curves (DreamerV3 scores files, a run's `scores.csv`) are first binned into env-step windows
(`bin_points`): one point per training episode is noise, and the published file logs its episodes in
clusters two env steps apart, so a grid read off its spacing would be 2 env steps wide.

The grid of a task is uniform: it starts at the earliest step any run of the task logged and has a spacing
of `grid_step` env steps (by default the median spacing between consecutive logged steps of the task), with
at most `MAX_GRID` points (the spacing widens to fit), so memory and time stay bounded for any input.
Each seed is linearly interpolated onto the grid inside its own logged range and is NaN outside it (no
extrapolation, so no invented values before the first evaluation or after the last one). Seeds logged on the
same uniform steps land on the grid unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from md_bench.analysis.curves import seed_key

__all__ = [
    "MAX_GRID",
    "Aligned",
    "align_task",
    "bin_points",
    "describe_grids",
    "median_spacing",
    "smooth_rows",
    "steps_text",
    "task_grid",
]

MAX_GRID = 1000  # grid points per task at most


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


def steps_text(steps: float) -> str:
    """Env steps the way the tables print them: `2`, `10k`, `1.5k`, `1M`."""
    for unit, scale in (("M", 1e6), ("k", 1e3)):
        if abs(steps) >= scale:
            return f"{steps / scale:.4g}{unit}"
    return f"{steps:.4g}"


def bin_points(df: pd.DataFrame, width: float) -> pd.DataFrame:
    """One point per env-step window and seed: the mean return of the points in (t - width, t], at t.

    t is a multiple of `width`, so a value is only ever placed after every episode it averages has ended
    (a hitting step read off it is never early), and points already on multiples of `width` keep their step.
    """
    window = np.ceil(np.round(df["step"].to_numpy(float) / width, 9))
    binned = (
        df.assign(step=window * width)
        .groupby(["algo", "task", "seed", "step"], as_index=False, sort=False)["return"]
        .mean()
    )
    return binned.sort_values(["algo", "task", "seed", "step"], kind="stable").reset_index(drop=True)


def median_spacing(df: pd.DataFrame) -> float:
    """Median gap between consecutive logged steps within each seed (the default grid spacing)."""
    gaps = df.sort_values("step").groupby(["algo", "seed"])["step"].diff().dropna()
    gaps = gaps[gaps > 0]
    if gaps.empty:
        return float(max(df["step"].max(), 1.0))
    return float(gaps.median())


def task_grid(
    task_df: pd.DataFrame, grid_step: float | None = None, max_points: int = MAX_GRID
) -> np.ndarray:
    """Uniform grid over the steps every run of one task logged, at most `max_points` long."""
    step = float(grid_step) if grid_step else median_spacing(task_df)
    lo, hi = float(task_df["step"].min()), float(task_df["step"].max())
    n = int(np.floor((hi - lo) / step + 1e-9)) + 1
    if n > max_points:
        return np.linspace(lo, hi, max_points)
    return lo + step * np.arange(n)


def describe_grids(grids: dict[str, np.ndarray]) -> str:
    """One line: the grid step of every task (grouped when tasks share it), and where the cap widened it."""
    by_step: dict[str, list[str]] = {}
    capped = []
    for task, grid in grids.items():
        step = float(grid[1] - grid[0]) if grid.size > 1 else 0.0
        by_step.setdefault(steps_text(step) if grid.size > 1 else "one point", []).append(task)
        capped += [task] if grid.size >= MAX_GRID else []
    if len(by_step) == 1:
        step, tasks = next(iter(by_step.items()))
        text = f"{step} env steps on every task ({len(tasks)})"
    else:
        text = "; ".join(f"{step} env steps on {', '.join(tasks)}" for step, tasks in by_step.items())
    hi = max(float(g[-1]) for g in grids.values())
    note = f"; widened to fit the {MAX_GRID}-point cap on {', '.join(capped)}" if capped else ""
    return f"Grid step: {text}, up to {steps_text(hi)} env steps{note}."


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
        by_seed = dict(tuple(group.groupby("seed", sort=False)))
        seeds = sorted(by_seed, key=seed_key)
        rows = []
        for seed in seeds:
            s = by_seed[seed].sort_values("step")
            rows.append(_interp_seed(grid, s["step"].to_numpy(float), s["return"].to_numpy(float)))
        out[str(algo)] = Aligned(grid=grid, values=smooth_rows(np.stack(rows), smooth), seeds=tuple(seeds))
    return out
