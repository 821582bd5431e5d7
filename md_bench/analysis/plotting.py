"""Figures: learning curves per task with a band over seeds, and rliable's aggregates across tasks.

Functions return matplotlib figures and leave saving to `save_figure` (PNG and PDF, written atomically).
Every figure takes its colours from `palette.method_colours` (one colour-blind-safe map, reserved colours for
DreamerV3 and Mind Dreamer, the same in every figure and command) and is laid out for a width in inches
(default 6.75 in, a two-column paper's text width) with 7-pt text, so it goes into a paper unscaled.
"""

from __future__ import annotations

import io
import textwrap
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.transforms as mtransforms  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import FuncFormatter, MaxNLocator, MultipleLocator  # noqa: E402

from md_bench.analysis.aggregates import METRICS  # noqa: E402
from md_bench.analysis.align import Aligned, align_task, steps_text  # noqa: E402
from md_bench.analysis.labels import NAMES, Names, is_dmc, order_methods, order_tasks, task_label  # noqa: E402
from md_bench.analysis.outputs import write_atomic  # noqa: E402
from md_bench.analysis.palette import GUIDE, method_colours, method_dash  # noqa: E402
from md_bench.analysis.stats import SMALL_N, first_hit, resampled_means  # noqa: E402

__all__ = [
    "BANDS",
    "PAPER_WIDTH",
    "plot_aggregates",
    "plot_improvement",
    "plot_learning_curves",
    "plot_profiles",
    "save_figure",
    "seed_band",
]

BANDS: tuple[str, ...] = ("ci", "std")
PAPER_WIDTH = 6.75  # inches: the text width of a two-column paper (ICML, NeurIPS-style full width)
FONT = 7.0  # pt at PAPER_WIDTH; scaled with the width, never below 6 pt
_STEPS = FuncFormatter(lambda x, _: steps_text(x) if x else "0")  # env-step ticks as 250k, 1M


@contextmanager
def _text(width: float) -> Iterator[float]:
    """7-pt text at paper width (scaled with the width, 6 to 10 pt), for every artist made inside."""
    size = float(np.clip(FONT * (width / PAPER_WIDTH) ** 0.5, 6.0, 10.0))
    with plt.rc_context({"font.size": size, "axes.titlesize": size, "axes.labelsize": size,
                         "xtick.labelsize": size - 1, "ytick.labelsize": size - 1,
                         "legend.fontsize": size, "legend.title_fontsize": size - 0.5}):
        yield size


def seed_band(
    run: Aligned, band: str, reps: int, seed: int, confidence: float = 0.95
) -> tuple[np.ndarray, ...]:
    """Grid, seed mean, lower and upper band over the steps every seed covers.

    `ci`: percentile bootstrap of the seed mean, resampling seeds with replacement (`reps` resamples, in
    chunks of bounded size); `std`: mean +- one standard deviation over seeds (the paper's shading).
    """
    ok = run.common()
    values = run.values[:, ok]
    mean = values.mean(axis=0)
    if band == "std":
        std = values.std(axis=0)
        return run.grid[ok], mean, mean - std, mean + std
    n = values.shape[0]
    idx = np.random.default_rng(seed).integers(0, n, size=(reps, n))
    boot = np.empty((reps, values.shape[1]))
    for start, means in resampled_means(values, idx):
        boot[start : start + len(means)] = means
    alpha = (1.0 - confidence) / 2.0
    return run.grid[ok], mean, np.quantile(boot, alpha, axis=0), np.quantile(boot, 1.0 - alpha, axis=0)


def _grid_shape(n: int, cols: int | None = None) -> tuple[int, int]:
    cols = min(cols or (5 if n > 12 else 4), n)
    return (n + cols - 1) // cols, cols


def _ylim_for(task: str, ylim: list | None) -> tuple[float, float] | str:
    """The y range of a task's panel: TASK=LO:HI if given, else `auto`, else `full` (DMC 0-1000)."""
    mode = "full"
    for item in ylim or []:
        if isinstance(item, tuple) and item[0] == task:
            return item[1], item[2]
        if isinstance(item, str):
            mode = item
    return mode


def plot_learning_curves(
    curves: pd.DataFrame,
    grid_step: float | None = None,
    smooth: int = 1,
    band: str = "ci",
    reps: int = 1000,
    seed: int = 0,
    names: Names = NAMES,
    thresholds: dict[str, float] | None = None,
    threshold_label: str = "",
    *,
    colours: dict[str, str] | None = None,
    width: float = PAPER_WIDTH,
    height: float | None = None,
    columns: int | None = None,
    ylim: list | None = None,
    shift: dict[str, float] | None = None,
) -> Figure:
    """One panel per task: each method's seed-mean return against env steps, with a band over seeds.

    DMC panels span returns 0 to 1000 unless `ylim` says `auto` (each panel fits its curves) or gives a
    task's own `(task, lo, hi)`. `thresholds` (task -> return) draws the threshold line and, in a row of its
    own per method along the panel's foot, a triangle at the step where the method's seed-mean curve first
    reaches it (the hitting step of the threshold tables), so no triangle hides another. `shift` (method ->
    env steps) moves a method's points left: binned curves are drawn at their windows' centres.
    """
    tasks, methods = order_tasks(curves["task"].unique()), order_methods(curves["algo"].unique())
    colours = colours or method_colours(methods)
    rows, cols = _grid_shape(len(tasks), columns)
    with _text(width):
        panel_h = height / rows if height else min(0.78 * width / cols, 2.2)
        fig, axes = plt.subplots(rows, cols, figsize=(width, panel_h * rows), squeeze=False)
        row_h = min(_ROW_MARK, 0.18 / max(1, len(methods)))
        marks = row_h * len(methods)
        for ax, task in zip(axes.flat, tasks, strict=False):
            aligned = align_task(curves[curves["task"] == task], grid_step, smooth)
            level = (thresholds or {}).get(task)
            for i, m in enumerate(methods):
                if m not in aligned:
                    continue
                x, mean, lo, hi = seed_band(aligned[m], band, reps, seed)
                x = x - (shift or {}).get(m, 0.0)
                colour = colours[m]
                ax.plot(x, mean, color=colour, linestyle=method_dash(m), linewidth=1.2, label=names(m))
                if len(aligned[m].seeds) > 1:
                    ax.fill_between(x, lo, hi, color=colour, alpha=0.18, linewidth=0)
                hit = first_hit(x, mean, level) if level is not None else float("nan")
                if not np.isnan(hit):
                    foot = mtransforms.blended_transform_factory(ax.transData, ax.transAxes)
                    ax.plot([hit], [row_h * (i + 0.5)], marker="^", color=colour, markersize=4.5,
                            markeredgecolor="black", markeredgewidth=0.4, linestyle="", transform=foot,
                            clip_on=False, zorder=5)
            if level is not None:
                ax.axhline(level, color=GUIDE, linestyle=":", linewidth=0.9, label=threshold_label)
            ax.set_title(task_label(task))
            ax.grid(alpha=0.3, linewidth=0.5)
            span = _ylim_for(task, ylim)
            if isinstance(span, tuple):
                ax.set_ylim(*span)
            elif span == "full" and is_dmc(task):
                ax.set_ylim(0, 1000)
                ax.yaxis.set_major_locator(MultipleLocator(250))
            if thresholds and ax.get_ylim()[0] >= 0:  # room at the foot for the triangles' rows
                lo_y, hi_y = ax.get_ylim()
                ax.set_ylim(lo_y - marks / (1 - marks) * (hi_y - lo_y), hi_y)
            ax.xaxis.set_major_formatter(_STEPS)
            ax.xaxis.set_major_locator(MaxNLocator(4))
        for ax in axes.flat[len(tasks) :]:
            ax.set_visible(False)
        for ax in axes[:, 0]:
            ax.set_ylabel("Return")
        for i, ax in enumerate(axes.flat[: len(tasks)]):
            if i + cols >= len(tasks):  # the lowest visible panel of its column
                ax.set_xlabel("Env steps")
        legend: dict[str, object] = {}
        for ax in axes.flat[: len(tasks)]:
            for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
                legend.setdefault(label, handle)
        labels = [names(m) for m in methods if names(m) in legend]
        if threshold_label in legend:
            labels.append(threshold_label)
        handles = [legend[label] for label in labels]
        fewest = int(curves.groupby(["algo", "task"])["seed"].nunique().min())
        what = (
            "95% percentile bootstrap of the seed mean"
            + (f" (under {SMALL_N} seeds: the seeds' spread, not a 95% interval)" if fewest < SMALL_N else "")
            if band == "ci"
            else "mean +- std over seeds"
        )
        notes = f"shaded: {what}"
        if thresholds:
            notes += (
                "; triangles at each panel's foot (one row per method): first step the seed mean reaches the "
                "line"
            )
        if shift:
            notes += "; binned curves drawn at their windows' centres"
        ncol = min(len(labels), 2 if width < 4 else 3 if width < 6 else 4)
        notes = textwrap.fill(notes, max(40, int(width * 19)))
        fig.legend(handles, labels, loc="lower center", ncol=ncol, frameon=False, title=notes)
        legend_rows = notes.count("\n") + 1 + (len(labels) + ncol - 1) // ncol
        legend_inches = 0.16 * legend_rows + 0.08
        fig.set_figheight(panel_h * rows + legend_inches)
        fig.tight_layout(rect=(0, legend_inches / fig.get_figheight(), 1, 1), h_pad=0.6, w_pad=0.4)
    return fig


_ROW_MARK = 0.045  # axes fraction per method row of hitting triangles (less with many methods)


def _padded(lo: float, hi: float, pad: float = 0.05) -> tuple[float, float]:
    """Limits with room on both sides, so a mark at the extreme is drawn whole."""
    span = max(hi - lo, 1e-6)
    return lo - pad * span, hi + pad * span


def plot_aggregates(
    points: dict[str, np.ndarray],
    intervals: dict[str, np.ndarray],
    xlabel: str,
    names: Names = NAMES,
    *,
    colours: dict[str, str] | None = None,
    width: float = PAPER_WIDTH,
    height: float | None = None,
) -> Figure:
    """Median, IQM, mean and optimality gap per method: point estimate and CI (rliable's interval plot).

    Each panel's limits cover every interval and point estimate with a margin, so no estimate sits on the
    panel edge, where half of its mark would be cut off.
    """
    methods = order_methods(list(points))
    colours = colours or method_colours(methods)
    with _text(width):
        fig, axes = plt.subplots(
            1, len(METRICS), figsize=(width, height or 0.28 * len(methods) + 0.9), sharey=True
        )
        for j, (ax, name) in enumerate(zip(axes, METRICS, strict=True)):
            for i, m in enumerate(methods):
                lo, hi = intervals[m][0, j], intervals[m][1, j]
                ax.barh(i, hi - lo, left=lo, height=0.6, color=colours[m], alpha=0.75)
                ax.vlines(points[m][j], i - 0.3, i + 0.3, color="black", linewidth=1.2, clip_on=False)
            values = [v for m in methods for v in (intervals[m][0, j], intervals[m][1, j], points[m][j])]
            ax.set_xlim(*_padded(float(min(values)), float(max(values))))
            ax.xaxis.set_major_locator(MaxNLocator(3))
            ax.set_title(name)
            ax.grid(axis="x", alpha=0.3, linewidth=0.5)
            ax.set_yticks(range(len(methods)), [names(m) for m in methods])
        axes[0].invert_yaxis()
        fig.supxlabel(xlabel, fontsize=plt.rcParams["font.size"])
        fig.tight_layout(w_pad=0.6)
    return fig


def plot_profiles(
    taus: np.ndarray,
    profiles: dict[str, np.ndarray],
    cis: dict[str, np.ndarray],
    xlabel: str,
    names: Names = NAMES,
    *,
    colours: dict[str, str] | None = None,
    width: float = PAPER_WIDTH / 2,
    height: float | None = None,
) -> Figure:
    """Performance profiles: fraction of runs whose normalised final return exceeds tau, with CI bands."""
    methods = order_methods(list(profiles))
    colours = colours or method_colours(methods)
    with _text(max(width, PAPER_WIDTH / 2)):
        fig, ax = plt.subplots(figsize=(width, height or 0.72 * width))
        for m in methods:
            ax.plot(taus, profiles[m], color=colours[m], linestyle=method_dash(m), linewidth=1.3,
                    label=names(m))
            ax.fill_between(taus, cis[m][0], cis[m][1], color=colours[m], alpha=0.15, linewidth=0)
        ax.set_xlabel(r"$\tau$: " + xlabel)
        ax.set_ylabel(r"Fraction of runs with final score $> \tau$")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3, linewidth=0.5)
        ax.legend(frameon=False)
        fig.tight_layout()
    return fig


def plot_improvement(
    points: dict[str, np.ndarray],
    intervals: dict[str, np.ndarray],
    names: Names = NAMES,
    *,
    colours: dict[str, str] | None = None,
    width: float = PAPER_WIDTH / 2,
    height: float | None = None,
) -> Figure:
    """P(X > Y) for each pair `X,Y` with its CI; 0.5 marks no difference. Bars never leave [0, 1]."""
    pairs = list(points)
    colours = colours or method_colours([k.split(",")[0] for k in pairs])
    with _text(max(width, PAPER_WIDTH / 2)):
        fig, ax = plt.subplots(figsize=(width, height or 0.3 * len(pairs) + 0.8))
        for i, key in enumerate(pairs):
            x = key.split(",")[0]
            lo, hi = np.clip(np.ravel(intervals[key])[:2], 0.0, 1.0)
            # A bar of at least 0.01 stays visible when the interval is a point (P = 1 on every task).
            lo, hi = (min(lo, 0.99), max(hi, min(lo, 0.99) + 0.01)) if hi - lo < 0.01 else (lo, hi)
            ax.barh(i, hi - lo, left=lo, height=0.55, color=colours.get(x, GUIDE), alpha=0.75)
            ax.plot(float(np.ravel(points[key])[0]), i, "o", color="black", markersize=3.5)
        pair_names = [f"{names(k.split(',')[0])} > {names(k.split(',')[1])}" for k in pairs]
        ax.set_yticks(range(len(pairs)), pair_names)
        ax.axvline(0.5, color=GUIDE, linestyle=":", linewidth=0.9)
        ax.set_xlim(0.0, 1.0)
        ax.set_ylim(len(pairs) - 0.5, -0.5)
        ax.set_xlabel("P(X > Y): probability of improvement of the final return, averaged over tasks")
        ax.grid(axis="x", alpha=0.3, linewidth=0.5)
        fig.tight_layout()
    return fig


def save_figure(fig: Figure, out_dir: Path, stem: str) -> list[Path]:
    """`stem.png` (150 dpi) and `stem.pdf` in `out_dir`, each written atomically; closes the figure."""
    paths = []
    for fmt in ("png", "pdf"):
        buf = io.BytesIO()
        fig.savefig(buf, format=fmt, dpi=150, bbox_inches="tight")
        paths.append(write_atomic(Path(out_dir) / f"{stem}.{fmt}", buf.getvalue()))
    plt.close(fig)
    return paths
