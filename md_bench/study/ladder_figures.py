"""The oracle ladder's figures: the paired ratios the tests use, and the evaluation curves they come from.

``ladder.png`` draws what the ladder's statistics compute: per arm and seed, DreamerV3's time over the arm's
(the ratio whose median and Wilcoxon test are in ``ladder.csv``), on a log scale around 1, with censored
pairs drawn as the bounds they are, and the return area as a per-seed difference. A seed keeps one
horizontal offset in every panel, so a reader can follow it. ``evaluation.png`` draws the curves the
metrics read: per evaluation (mode policy, fixed starts), the mean return and the fraction of episodes
that reach rings 2 and 3 within 500 steps, against the 80% threshold of reliable reach. Functions return
figures; saving is the caller's. Nothing here imports torch.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.ticker import FixedLocator, NullLocator  # noqa: E402

from md_bench.analysis.palette import GUIDE, method_colours  # noqa: E402
from md_bench.study.figures import label_of  # noqa: E402
from md_bench.study.ladder import HELD_STREAK, area_differences, metric_times, point_of  # noqa: E402
from md_bench.study.paired import paired_log_ratios  # noqa: E402
from md_bench.study.reach import eval_returns, ring_fractions  # noqa: E402

__all__ = ["PANELS", "evaluation_frame", "plot_evaluation", "plot_ladder", "tick_label"]

#: The ladder figure's ratio panels, (metric, title), in reading order; the return area comes third.
PANELS = (("reach2", "reliable reach, ring 2"), ("reach3", "reliable reach, ring 3"),
          ("held2", f"held reach, ring 2 ({HELD_STREAK} in a row)"),
          ("held3", f"held reach, ring 3 ({HELD_STREAK} in a row)"))
#: Marker per pair kind: a measured ratio, a lower bound (only the reference censored: the arm may be
#: faster still), an upper bound (only the arm censored), a tie at the budget (both censored).
_MARKERS = {"exact": "o", "ref_censored": "^", "arm_censored": "v", "both_censored": "o"}


def _offsets(seeds: Sequence[int]) -> dict[int, float]:
    """One horizontal offset per seed, the same in every panel (seed order), within +-0.28 of the arm."""
    seeds = sorted(set(seeds))
    if len(seeds) == 1:
        return {seeds[0]: 0.0}
    return {s: float(x) for s, x in zip(seeds, np.linspace(-0.28, 0.28, len(seeds)), strict=True)}


def _cell(table: pd.DataFrame, metric: str, arm: str, column: str) -> str:
    """The point part of one ladder.csv cell (before its interval or method), or '' if the row is absent."""
    rows = table[(table["metric"] == metric) & (table["arm"] == arm)] if not table.empty else table
    if rows.empty:
        return ""
    return point_of(rows.iloc[0][column])


def _ratio_panel(ax: plt.Axes, per_run: pd.DataFrame, table: pd.DataFrame, metric: str, reference: str,
                 arms: Sequence[str], offsets: Mapping[int, float]) -> float:
    """One metric's per-seed ratios t_reference / t_arm (log2 scale); returns the largest |log2| drawn."""
    ref_times = metric_times(per_run[per_run["algo"] == reference], metric)
    colours = method_colours([reference, *arms])  # the analysis palette, no two arms of the figure alike
    widest = 1.0
    for x, arm in enumerate(arms):
        arm_times = metric_times(per_run[per_run["algo"] == arm], metric)
        seeds, logs, kinds = paired_log_ratios(ref_times, arm_times)
        colour = colours[arm]
        for seed, log, kind in zip(seeds, logs, kinds, strict=True):
            y = log / math.log(2)
            widest = max(widest, abs(y))
            hollow = kind == "both_censored"
            ax.scatter(x + offsets[seed], y, s=22, marker=_MARKERS[kind], zorder=3, linewidths=0.9,
                       facecolor="none" if hollow else colour, edgecolor=GUIDE if hollow else colour,
                       gid=kind)  # the pair's kind, for readers of the figure object (tests)
        median, p = _cell(table, metric, arm, "median_ratio"), _cell(table, metric, arm, "wilcoxon_p")
        holm = _cell(table, metric, arm, "holm_p")
        p += f"\nHolm {holm}" if holm not in ("", "-", "nan") else ""  # primary rows: the corrected p too
        if logs:
            ax.hlines(float(np.median(logs)) / math.log(2), x - 0.36, x + 0.36, color="black", lw=1.4,
                      zorder=4)
        ax.text(x, 1.0, f"{median}\np {p}\n{len(seeds)} pairs" if median else f"{len(seeds)} pairs",
                transform=ax.get_xaxis_transform(), ha="center", va="bottom", fontsize=6.5)
    return widest


def _area_panel(ax: plt.Axes, per_run: pd.DataFrame, table: pd.DataFrame, reference: str,
                arms: Sequence[str], offsets: Mapping[int, float]) -> None:
    """Per seed: the arm's evaluation-return area minus the reference's; the bar is the mean over pairs."""
    colours = method_colours([reference, *arms])
    for x, arm in enumerate(arms):
        seeds, diff = area_differences(per_run, reference, arm)
        ax.scatter([x + offsets[s] for s in seeds], diff, s=22, color=colours[arm], zorder=3)
        if diff.size:
            ax.hlines(float(diff.mean()), x - 0.36, x + 0.36, color="black", lw=1.4, zorder=4)
        mean = _cell(table, "auc", arm, "median_ratio")
        ax.text(x, 1.0, f"{mean}\n{len(seeds)} pairs" if mean else f"{len(seeds)} pairs",
                transform=ax.get_xaxis_transform(), ha="center", va="bottom", fontsize=6.5)
    ax.axhline(0.0, color=GUIDE, lw=0.9, ls=":")
    ax.set_ylabel("return area, arm - reference", fontsize=7)


def tick_label(name: str, width: int = 12) -> str:
    """A name wrapped to lines of ``width`` at spaces or after underscores, so arms' ticks never collide."""
    return textwrap.fill(name.replace("_", "_ "), width, break_long_words=False).replace("_ ", "_")


def plot_ladder(per_run: pd.DataFrame, table: pd.DataFrame, reference: str, budget: int) -> Figure:
    """The ladder as paired ratios: per arm, one marker per seed of t_reference / t_arm (> 1: arm faster).

    ``per_run`` is ``ladder_runs.csv`` and ``table`` is ``ladder.csv`` (the text above each arm is its
    median ratio and Wilcoxon p, copied from the table so figure and table cannot disagree). A filled dot
    is a measured ratio; ^ a lower bound (the reference never held the ring: its time is the budget's
    bound), v an upper bound (the arm never did); an open grey dot a pair where neither did, a tie at 1 by
    convention. The black bar is the median of the pairs' values with bounds taken as values.
    """
    algos = list(dict.fromkeys(per_run["algo"]))
    arms = [a for a in algos if a != reference]
    fig, axes = plt.subplots(2, 3, figsize=(3 * max(3.4, 0.9 * len(arms)) + 1.0, 6.8))
    offsets = _offsets([int(s) for s in per_run["seed"]])
    ratio_axes = [axes[0, 0], axes[0, 1], axes[1, 0], axes[1, 1]]
    widest = 1.0
    for ax, (metric, title) in zip(ratio_axes, PANELS, strict=True):
        if arms and reference in algos:
            widest = max(widest, _ratio_panel(ax, per_run, table, metric, reference, arms, offsets))
        ax.set_title(title, fontsize=8.5, pad=38)
    top = math.ceil(widest + 0.25)
    ticks = list(range(-top, top + 1))
    for ax in ratio_axes:
        ax.axhline(0.0, color=GUIDE, lw=0.9, ls=":")
        ax.set_ylim(-top - 0.2, top + 0.2)
        ax.yaxis.set_major_locator(FixedLocator(ticks))
        ax.set_yticklabels([f"{2.0 ** t:g}x" if t >= 0 else f"1/{2 ** -t:g}x" for t in ticks], fontsize=7)
        ax.set_ylabel(f"t_{label_of(reference)} / t_arm (log scale)", fontsize=7)
    if reference in algos:
        _area_panel(axes[0, 2], per_run, table, reference, arms, offsets)
    axes[0, 2].set_title("evaluation-return area", fontsize=8.5, pad=38)
    for ax in [*ratio_axes, axes[0, 2]]:
        names = [tick_label(label_of(a)) for a in arms]
        ax.set_xticks(range(len(arms)), names, fontsize=7)
        ax.set_xlim(-0.5, max(len(arms), 1) - 0.5)
        ax.xaxis.set_minor_locator(NullLocator())
        ax.grid(axis="y", alpha=0.3, lw=0.5)
        ax.tick_params(axis="y", labelsize=7)
    legend = axes[1, 2]
    legend.axis("off")
    seeds = sorted(offsets)
    handles = [
        Line2D([], [], ls="", marker="o", color=GUIDE, markersize=4, label="one seed: measured ratio"),
        Line2D([], [], ls="", marker="^", color=GUIDE, markersize=4,
               label="lower bound (reference censored\nat the budget)"),
        Line2D([], [], ls="", marker="v", color=GUIDE, markersize=4,
               label="upper bound (arm censored)"),
        Line2D([], [], ls="", marker="o", markerfacecolor="none", markeredgecolor=GUIDE, markersize=4,
               label="both censored: a tie by convention"),
        Line2D([], [], color="black", lw=1.4, label="median over pairs (area: mean)"),
        Line2D([], [], color=GUIDE, ls=":", label="no difference"),
    ]
    legend.legend(handles=handles, loc="center", fontsize=7, frameon=False,
                  title=(f"seeds {seeds[0]}-{seeds[-1]}, left to right in each arm;\nbudget {budget:,} env "
                         "steps; text: ladder.csv;\np: Wilcoxon signed-rank; Holm: corrected within\nthe "
                         "arm's declared family (the primary metrics)" if seeds else "no seeds"),
                  title_fontsize=7)
    fig.suptitle(f"The oracle ladder, paired by seed against {label_of(reference)} (same env starts and "
                 "prefill).\nReliable reach: the first evaluation from which on >= 80% of the fixed-start "
                 "episodes (mode policy) reach the ring within 500 steps", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.93), h_pad=1.2)
    return fig


def evaluation_frame(evals: pd.DataFrame, within: int = 500) -> pd.DataFrame:
    """Per complete evaluation: ``step``, mean ``return``, fractions of episodes reaching rings 2 and 3.

    A ring counts when the episode got there within ``within`` steps, as reliable reach counts it.
    """
    returns = eval_returns(evals)
    if returns.empty:
        return pd.DataFrame(columns=["step", "return", "ring2", "ring3"])
    frame = pd.DataFrame({"step": returns.index.to_numpy(dtype=np.int64),
                          "return": returns.to_numpy(dtype=np.float64)})
    for ring in (2, 3):
        fractions, _ = ring_fractions(evals, ring, within)
        frame = frame.merge(fractions[["step", "fraction"]].rename(columns={"fraction": f"ring{ring}"}),
                            on="step", how="left")
    return frame


def plot_evaluation(curves: Mapping[str, Sequence[pd.DataFrame]], budget: int,
                    threshold: float = 0.8) -> Figure:
    """Evaluation return and the fraction of fixed starts reaching rings 2 and 3, per arm (thin: seeds).

    ``curves`` maps an algo to its runs' ``evaluation_frame`` tables. The thick line is the mean over the
    arm's seeds at each evaluation step that all of them have.
    """
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    columns = (("return", "evaluation return (mean of the fixed starts)"),
               ("ring2", "fraction of fixed starts reaching ring 2"),
               ("ring3", "fraction of fixed starts reaching ring 3"))
    colours = method_colours(curves)  # the analysis palette, no two arms of the figure alike
    for algo, frames in curves.items():
        colour = colours[algo]
        frames = [f for f in frames if not f.empty]
        if not frames:
            continue
        joined = pd.concat([f.set_index("step")[[c for c, _ in columns]] for f in frames], axis=1,
                           keys=range(len(frames)), join="inner")
        for ax, (column, _) in zip(axes, columns, strict=True):
            for f in frames:
                ax.plot(f["step"], f[column], color=colour, lw=0.5, alpha=0.35)
            mean = joined.xs(column, axis=1, level=1).mean(axis=1)
            ax.plot(mean.index, mean.to_numpy(), color=colour, lw=1.8,
                    label=f"{label_of(algo)} ({len(frames)} seed{'s' * (len(frames) != 1)})")
    for ax, (column, title) in zip(axes, columns, strict=True):
        ax.set_title(title, fontsize=8.5)
        ax.set_xlabel("env steps", fontsize=8)
        ax.set_xlim(0, budget)
        ax.grid(alpha=0.3, lw=0.5)
        ax.tick_params(labelsize=7)
        if column != "return":
            ax.set_ylim(-0.03, 1.03)
            ax.axhline(threshold, color=GUIDE, ls=":", lw=0.9)
            ax.text(budget, threshold, f"{threshold:.0%} (reliable reach) ", ha="right", va="bottom",
                    fontsize=6.5, color=GUIDE)
    if axes[0].get_legend_handles_labels()[0]:
        axes[0].legend(fontsize=6.5, loc="upper left", frameon=False)
    fig.suptitle("Evaluation curves: the mode policy every 1,000 env steps from the fixed start angles "
                 "(thin: one seed, thick: mean over seeds)", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    return fig
