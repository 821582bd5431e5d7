"""Each method's seeds on its own uniform step grid, so seeds whose x values do not line up can be averaged.

Per-episode curves (DreamerV3 scores files, a run's `scores.csv`) are first binned into env-step windows
(`bin_points`): one point per training episode is noise, and the published file logs its episodes in
clusters two env steps apart, so a grid read off its spacing would be 2 env steps wide.

The grid belongs to one method on one task (never to the set of sources loaded): it starts at the earliest
step any seed of that method logged and has a spacing of `grid_step` env steps (by default the median
spacing between consecutive logged steps of that method's seeds), with at most `MAX_GRID` points (the
spacing widens to fit), so memory and time stay bounded for any input. Adding another source therefore
never moves a method's hitting steps: a curve logged every 20k sits beside one logged every 10k, each read
on its own points. Each seed is linearly interpolated onto the grid inside its own logged range and is NaN
outside it (no extrapolation, so no invented values before the first evaluation or after the last one).
Seeds logged on the same uniform steps land on the grid unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from md_bench.analysis.curves import seed_key
from md_bench.analysis.labels import NAMES, Names, order_methods, order_tasks

__all__ = [
    "MAX_GRID",
    "Aligned",
    "align_curves",
    "align_task",
    "bin_points",
    "describe_grids",
    "grids_of",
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
    """Uniform grid over the steps the given runs logged (one method's seeds), at most `max_points` long."""
    step = float(grid_step) if grid_step else median_spacing(task_df)
    lo, hi = float(task_df["step"].min()), float(task_df["step"].max())
    n = int(np.floor((hi - lo) / step + 1e-9)) + 1
    if n > max_points:
        return np.linspace(lo, hi, max_points)
    return lo + step * np.arange(n)


def describe_grids(
    grids: dict[tuple[str, str], np.ndarray], names: Names = NAMES, fixed: float | None = None
) -> str:
    """One line: the grid step of every method (grouped over the tasks that share it), and any widening.

    `grids` maps (method, task) to that method's grid on the task; `fixed` is `--grid-step` when given.
    """
    per_method: dict[str, dict[str, list[str]]] = {}
    capped: dict[str, list[str]] = {}
    for (algo, task), grid in grids.items():
        step = steps_text(float(grid[1] - grid[0])) if grid.size > 1 else "one point"
        per_method.setdefault(algo, {}).setdefault(step, []).append(task)
        if grid.size >= MAX_GRID:
            capped.setdefault(algo, []).append(task)
    parts = []
    for algo in order_methods(list(per_method)):
        by_step = per_method[algo]
        n = sum(len(t) for t in by_step.values())
        if len(by_step) == 1:
            step = next(iter(by_step))
            parts.append(f"{names(algo)} {step} on every task ({n})" if n > 1 else f"{names(algo)} {step}")
        else:
            parts.append(f"{names(algo)} " + ", ".join(f"{s} on {', '.join(t)}" for s, t in by_step.items()))
    how = (
        f"{steps_text(fixed)} env steps for every method (--grid-step)"
        if fixed
        else "each method's own median logged spacing (after binning), from its first logged step, "
        "whatever else is loaded (--grid-step sets one for all)"
    )
    hi = max(float(g[-1]) for g in grids.values())
    listing = "; ".join(f"{names(a)} on {', '.join(t)}" for a, t in capped.items())
    note = f"; widened to fit the {MAX_GRID}-point cap for {listing}" if capped else ""
    return f"Grid: {how}: {'; '.join(parts)}; up to {steps_text(hi)} env steps{note}."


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
    """Every method of one task, each on its own grid (`task_grid` of its own points), optionally smoothed."""
    out: dict[str, Aligned] = {}
    for algo, group in task_df.groupby("algo", sort=True):
        grid = task_grid(group, grid_step)
        by_seed = dict(tuple(group.groupby("seed", sort=False)))
        seeds = sorted(by_seed, key=seed_key)
        rows = []
        for seed in seeds:
            s = by_seed[seed].sort_values("step")
            rows.append(_interp_seed(grid, s["step"].to_numpy(float), s["return"].to_numpy(float)))
        out[str(algo)] = Aligned(grid=grid, values=smooth_rows(np.stack(rows), smooth), seeds=tuple(seeds))
    return out


def align_curves(
    curves: pd.DataFrame, grid_step: float | None = None, smooth: int = 1
) -> dict[str, dict[str, Aligned]]:
    """`align_task` of every task, in table order: task -> method -> Aligned."""
    return {
        task: align_task(curves[curves["task"] == task], grid_step, smooth)
        for task in order_tasks(curves["task"].unique())
    }


def grids_of(aligned: dict[str, dict[str, Aligned]]) -> dict[tuple[str, str], np.ndarray]:
    """(method, task) -> grid, for `describe_grids`."""
    return {(algo, task): run.grid for task, runs in aligned.items() for algo, run in runs.items()}
