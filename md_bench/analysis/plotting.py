"""Figures: learning curves per task with a band over seeds, and rliable's aggregates across tasks.

Functions return matplotlib figures and leave saving to `save_figure` (PNG and PDF, written atomically).
Colours follow the paper's figures: Mind Dreamer 15/10/5 horizon gold/red/purple, DreamerV3 green dashed,
DreamerV2 blue dashed, Plan2Explore cyan dashed.
"""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import FuncFormatter, MultipleLocator  # noqa: E402

from md_bench.analysis.aggregates import METRICS  # noqa: E402
from md_bench.analysis.align import Aligned, align_task, steps_text  # noqa: E402
from md_bench.analysis.labels import NAMES, Names, is_dmc, order_methods, order_tasks, task_label  # noqa: E402
from md_bench.analysis.outputs import write_atomic  # noqa: E402
from md_bench.analysis.stats import first_hit, resampled_means  # noqa: E402

__all__ = [
    "BANDS",
    "plot_aggregates",
    "plot_improvement",
    "plot_learning_curves",
    "plot_profiles",
    "save_figure",
    "seed_band",
]

BANDS: tuple[str, ...] = ("ci", "std")
_STYLE: dict[str, tuple[str, str]] = {
    "md_h15": ("#d4a017", "-"),
    "md_h10": ("#d62728", "-"),
    "md_h5": ("#9467bd", "-"),
    "dreamerv3": ("#2ca02c", "--"),
    "dreamerv2": ("#1f77b4", "--"),
    "plan2explore": ("#17becf", "--"),
}
_OTHER = ("#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#ff7f0e")
_STEPS = FuncFormatter(lambda x, _: steps_text(x) if x else "0")  # env-step ticks as 250k, 1M


def _style(method: str, others: list[str]) -> tuple[str, str]:
    if method in _STYLE:
        return _STYLE[method]
    return _OTHER[others.index(method) % len(_OTHER)], "-"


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


def _grid_shape(n: int, cols: int = 4) -> tuple[int, int]:
    cols = min(cols, n)
    return (n + cols - 1) // cols, cols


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
) -> Figure:
    """One panel per task: each method's seed-mean return against env steps, with a band over seeds.

    DMC panels span returns 0 to 1000; `thresholds` (task -> return) draws the threshold line and marks the
    step where each seed-mean curve first reaches it (the hitting step of the threshold tables).
    """
    tasks, methods = order_tasks(curves["task"].unique()), order_methods(curves["algo"].unique())
    others = [m for m in methods if m not in _STYLE]
    rows, cols = _grid_shape(len(tasks))
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.7 * rows), squeeze=False)
    for ax, task in zip(axes.flat, tasks, strict=False):
        aligned = align_task(curves[curves["task"] == task], grid_step, smooth)
        level = (thresholds or {}).get(task)
        for m in methods:
            if m not in aligned:
                continue
            x, mean, lo, hi = seed_band(aligned[m], band, reps, seed)
            colour, dash = _style(m, others)
            ax.plot(x, mean, color=colour, linestyle=dash, linewidth=1.6, label=names(m))
            if len(aligned[m].seeds) > 1:
                ax.fill_between(x, lo, hi, color=colour, alpha=0.18, linewidth=0)
            hit = first_hit(x, mean, level) if level is not None else float("nan")
            if not np.isnan(hit):
                ax.plot(
                    [hit],
                    [level],
                    marker="v",
                    color=colour,
                    markersize=7,
                    markeredgecolor="black",
                    markeredgewidth=0.6,
                    clip_on=False,
                    zorder=5,
                )
        if level is not None:
            ax.axhline(level, color="grey", linestyle=":", linewidth=1.0, label=threshold_label)
        ax.set_title(task_label(task), fontsize=10)
        ax.grid(alpha=0.3)
        if is_dmc(task):
            ax.set_ylim(0, 1000)
            ax.yaxis.set_major_locator(MultipleLocator(250))
        ax.xaxis.set_major_formatter(_STEPS)
        ax.tick_params(labelsize=8)
    for ax in axes.flat[len(tasks) :]:
        ax.set_visible(False)
    for ax in axes[:, 0]:
        ax.set_ylabel("Return", fontsize=9)
    for i, ax in enumerate(axes.flat[: len(tasks)]):
        if i + cols >= len(tasks):  # the lowest visible panel of its column
            ax.set_xlabel("Env steps", fontsize=9)
    legend: dict[str, object] = {}
    for ax in axes.flat[: len(tasks)]:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            legend.setdefault(label, handle)
    labels = [names(m) for m in methods if names(m) in legend]
    if threshold_label in legend:
        labels.append(threshold_label)
    handles = [legend[label] for label in labels]
    what = "95% bootstrap CI of the seed mean" if band == "ci" else "mean +- std over seeds"
    marks = "; triangles: the step where the seed mean first reaches the threshold" if thresholds else ""
    fig.legend(
        handles,
        labels,
        loc="lower center",
        ncol=min(len(labels), 3),
        frameon=False,
        fontsize=9,
        title=f"shaded: {what}{marks}",
        title_fontsize=8,
    )
    legend_inches = 0.22 * (1 + (len(labels) + 2) // 3) + 0.1  # title and rows of three entries
    fig.set_figheight(2.7 * rows + legend_inches)
    fig.tight_layout(rect=(0, legend_inches / fig.get_figheight(), 1, 1))
    return fig


def _padded(lo: float, hi: float, pad: float = 0.05) -> tuple[float, float]:
    """Limits with room on both sides, so a mark at the extreme is drawn whole."""
    span = max(hi - lo, 1e-6)
    return lo - pad * span, hi + pad * span


def plot_aggregates(
    points: dict[str, np.ndarray], intervals: dict[str, np.ndarray], xlabel: str, names: Names = NAMES
) -> Figure:
    """Median, IQM, mean and optimality gap per method: point estimate and CI (rliable's interval plot).

    Each panel's limits cover every interval and point estimate with a margin, so no estimate sits on the
    panel edge, where half of its mark would be cut off.
    """
    methods = order_methods(list(points))
    others = [m for m in methods if m not in _STYLE]
    fig, axes = plt.subplots(
        1, len(METRICS), figsize=(3.2 * len(METRICS), 0.5 * len(methods) + 1.4), sharey=True
    )
    for j, (ax, name) in enumerate(zip(axes, METRICS, strict=True)):
        for i, m in enumerate(methods):
            colour, _ = _style(m, others)
            lo, hi = intervals[m][0, j], intervals[m][1, j]
            ax.barh(i, hi - lo, left=lo, height=0.6, color=colour, alpha=0.75)
            ax.vlines(points[m][j], i - 0.3, i + 0.3, color="black", linewidth=1.5, clip_on=False)
        values = [v for m in methods for v in (intervals[m][0, j], intervals[m][1, j], points[m][j])]
        ax.set_xlim(*_padded(float(min(values)), float(max(values))))
        ax.set_title(name, fontsize=11)
        ax.grid(axis="x", alpha=0.3)
        ax.set_yticks(range(len(methods)), [names(m) for m in methods])
    axes[0].invert_yaxis()
    fig.supxlabel(xlabel, fontsize=10)
    fig.tight_layout()
    return fig


def plot_profiles(
    taus: np.ndarray,
    profiles: dict[str, np.ndarray],
    cis: dict[str, np.ndarray],
    xlabel: str,
    names: Names = NAMES,
) -> Figure:
    """Performance profiles: fraction of runs whose normalised score exceeds tau, with CI bands."""
    methods = order_methods(list(profiles))
    others = [m for m in methods if m not in _STYLE]
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    for m in methods:
        colour, dash = _style(m, others)
        ax.plot(taus, profiles[m], color=colour, linestyle=dash, linewidth=1.8, label=names(m))
        ax.fill_between(taus, cis[m][0], cis[m][1], color=colour, alpha=0.15, linewidth=0)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(r"Fraction of runs with score $> \tau$")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, frameon=False)
    fig.tight_layout()
    return fig


def plot_improvement(
    points: dict[str, np.ndarray], intervals: dict[str, np.ndarray], names: Names = NAMES
) -> Figure:
    """P(X > Y) for each pair `X,Y` with its CI; 0.5 marks no difference."""
    pairs = list(points)
    fig, ax = plt.subplots(figsize=(6.0, 0.45 * len(pairs) + 1.3))
    for i, key in enumerate(pairs):
        x = key.split(",")[0]
        colour, _ = _style(x, [x])
        lo, hi = np.ravel(intervals[key])[:2]
        # A thick line with round caps stays visible when the interval is a point (P = 1 on every task).
        ax.hlines(i, lo, hi, color=colour, linewidth=10, alpha=0.75, capstyle="round")
        ax.plot(float(np.ravel(points[key])[0]), i, "o", color="black", markersize=5, clip_on=False)
    ax.set_yticks(
        range(len(pairs)),
        [f"{names(k.split(',')[0])} > {names(k.split(',')[1])}" for k in pairs],
        fontsize=8,
    )
    ax.axvline(0.5, color="grey", linestyle=":", linewidth=1)
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(len(pairs) - 0.5, -0.5)
    ax.set_xlabel("P(X > Y): probability of improvement, averaged over tasks")
    ax.grid(axis="x", alpha=0.3)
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
