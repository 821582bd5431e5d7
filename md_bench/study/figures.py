"""The case study's figures: where imagination starts, over the ring geometry, and the learning curves.

``starts.png`` is the paper's figure "Visualization of Sampling Dynamics on the Synthetic Three-Ring
Manifold": one row per algorithm, one column per training snapshot, the true field positions decoded from
the imagination start states drawn over the rings, walls and gateways of ``md_envs.three_ring.geometry``,
generated starts in one colour and replayed starts in another. Functions return figures; saving is the
caller's.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Wedge  # noqa: E402

from md_bench.study.landscape import Landscape, ring_mask  # noqa: E402
from md_bench.study.three_ring import ALGO_NAMES  # noqa: E402
from md_envs.three_ring.geometry import RingGeometry  # noqa: E402
from md_envs.three_ring.render import FLOOR_COLOURS  # noqa: E402

__all__ = [
    "PooledSnapshot",
    "draw_field",
    "plot_curves",
    "plot_hitting_vs_difficulty",
    "plot_landscape",
    "plot_starts",
    "start_positions",
]

_GENERATED, _REPLAYED = "#e8590c", "#1864ab"
_ALGO_COLOURS = {"md": "#d4a017", "dreamerv3": "#2b8a3e", "expert": "#495057", "random": "#adb5bd"}
#: Red minus max(green, blue) below this is floor or wall, not ball (the ball's is 184, the amber floor's 30).
_REDNESS_FLOOR = 60.0


@dataclass(frozen=True)
class PooledSnapshot:
    """Start positions of one algorithm at one training moment, pooled over seeds."""

    algo: str
    env_step: int  # the median env step of the pooled snapshots
    positions: np.ndarray  # [n, 2] metres
    generated: np.ndarray  # [n] bool
    seeds: int


def start_positions(obs: np.ndarray, geometry: RingGeometry) -> np.ndarray:
    """True field positions [n, 2] in metres of decoded observations.

    State vectors ``[n, D]``: the env's ``_observe`` stores x / half and y / half (half = the field's half
    size), so the position is ``obs[:, :2] * half``. Images ``[n, H, W, 3]``: the centroid of the ball's red,
    weighted by how much redder than the floors a pixel is, mapped back through ``geometry.to_pixel``'s
    inverse (NaN where a decoded image shows no ball).
    """
    obs = np.asarray(obs)
    half = geometry.field_half_size
    if obs.ndim == 2:
        return obs[:, :2].astype(np.float64) * half
    if obs.ndim != 4 or obs.shape[-1] != 3:
        raise ValueError(f"decoded starts must be [n, D] or [n, H, W, 3], got {obs.shape}")
    rgb = obs.astype(np.float64)
    redness = rgb[..., 0] - np.maximum(rgb[..., 1], rgb[..., 2])
    weight = np.clip(redness - _REDNESS_FLOOR, 0.0, None)  # [n, H, W]
    size = obs.shape[1]
    centres = np.arange(size) + 0.5
    total = weight.sum(axis=(1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        row = (weight.sum(axis=2) * centres).sum(axis=1) / total
        col = (weight.sum(axis=1) * centres).sum(axis=1) / total
    scale = 2.0 * half / size
    return np.stack([col * scale - half, half - row * scale], axis=-1)


def draw_field(ax: plt.Axes, geometry: RingGeometry) -> None:
    """Ring floors (the env's colours, pale), walls with their gateways, and gateway labels, in metres."""
    radii = geometry.wall_radii
    for k, colour in enumerate(FLOOR_COLOURS):
        face = tuple(0.25 * c / 255 + 0.75 for c in colour)
        ax.add_patch(Wedge((0, 0), radii[k + 1], 0, 360, width=radii[k + 1] - radii[k], facecolor=face,
                           edgecolor="none", zorder=0))
    for radius, start, extent in geometry.wall_arcs():
        theta = start + np.linspace(0.0, extent, max(8, int(128 * extent / (2 * math.pi))))
        ax.plot(radius * np.cos(theta), radius * np.sin(theta), color="#343a40", lw=1.2, zorder=1,
                solid_capstyle="round")
    for g, angle in enumerate(geometry.gateway_angles):
        r = geometry.wall_radii[g + 1]
        ax.annotate(f"{g + 1}\u2192{g + 2}", (r * math.cos(angle), r * math.sin(angle)),
                    xytext=((r + 0.13) * math.cos(angle), (r + 0.13) * math.sin(angle)), ha="center",
                    va="center", fontsize=7, color="#343a40", zorder=3)
    half = geometry.field_half_size
    ax.set_xlim(-half, half)
    ax.set_ylim(-half, half)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


_LABELS = {**ALGO_NAMES, "expert": "expert", "random": "random"}


def _label(algo: str) -> str:
    return _LABELS.get(algo, algo)


def plot_starts(rows: dict[str, Sequence[PooledSnapshot]], geometry: RingGeometry) -> Figure:
    """One row per algorithm, one column per snapshot: start positions over the field."""
    cols = max((len(s) for s in rows.values()), default=1) or 1
    fig, axes = plt.subplots(len(rows) or 1, cols, figsize=(2.6 * cols, 2.8 * max(1, len(rows))),
                             squeeze=False)
    for r, (algo, snaps) in enumerate(rows.items()):
        for c in range(cols):
            ax = axes[r][c]
            draw_field(ax, geometry)
            if c >= len(snaps):
                ax.set_axis_off()
                continue
            snap = snaps[c]
            half = geometry.field_half_size
            inside = np.all(np.abs(snap.positions) <= half, axis=1)  # False for NaN (no ball decoded)
            edge = 0.97 * half
            for mask, colour in ((~snap.generated, _REPLAYED), (snap.generated, _GENERATED)):
                p = snap.positions[mask & inside]
                ax.scatter(p[:, 0], p[:, 1], s=3, c=colour, alpha=0.45, lw=0, zorder=2)
                off = snap.positions[mask & ~inside & np.all(np.isfinite(snap.positions), axis=1)]
                if len(off):  # decoded off the field: drawn on the frame, in the direction they lie
                    ax.scatter(*np.clip(off, -edge, edge).T, s=9, c=colour, marker="x", lw=0.6, zorder=2)
            share = f", {snap.generated.mean():.0%} gen." if snap.generated.any() else ""
            off_count = int((~inside).sum())
            outside = f", {off_count} off field" if off_count else ""
            ax.set_title(f"{snap.env_step:,} env steps{share}{outside}", fontsize=8)
            if c == 0:
                seeds = f"{snap.seeds} seed{'s' if snap.seeds != 1 else ''}"
                ax.set_ylabel(f"{_label(algo)}\n({seeds})", fontsize=9)
    handles = [plt.Line2D([], [], ls="", marker="o", color=colour, label=name)
               for colour, name in ((_REPLAYED, "replayed start"), (_GENERATED, "generated start"))]
    handles.append(plt.Line2D([], [], ls="", marker="x", color="#495057",
                              label="decoded off the field (drawn at the frame)"))
    fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.suptitle("Where imagination starts (decoded ball positions)", fontsize=10)
    fig.tight_layout(rect=(0, 0.05, 1, 0.96))
    return fig


def _mean_curve(curves: Sequence[tuple[np.ndarray, np.ndarray]], grid: np.ndarray) -> np.ndarray:
    """Mean over seeds of each curve interpolated onto ``grid`` (NaN outside a seed's own range)."""
    values = []
    for x, y in curves:
        if len(x) == 0:
            continue
        v = np.interp(grid, x, y)
        v[(grid < x[0]) | (grid > x[-1])] = np.nan
        values.append(v)
    if not values:
        return np.full_like(grid, np.nan)
    stacked = np.stack(values)
    counts = np.sum(~np.isnan(stacked), axis=0)
    sums = np.nansum(stacked, axis=0)
    return np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)


def plot_curves(
    returns: dict[str, list[tuple[np.ndarray, np.ndarray]]],
    rings: dict[str, list[tuple[np.ndarray, np.ndarray]]],
    reference_returns: dict[str, float],
    budget: int,
) -> Figure:
    """Training-episode return and ring reached per episode against env steps (thin: seeds, thick: mean)."""
    fig, (ax_ret, ax_ring) = plt.subplots(1, 2, figsize=(10, 3.6))
    grid = np.linspace(0, budget, 101)
    for ax, data in ((ax_ret, returns), (ax_ring, rings)):
        for algo, curves in data.items():
            colour = _ALGO_COLOURS.get(algo)
            for x, y in curves:
                ax.plot(x, y, color=colour, lw=0.6, alpha=0.35)
            ax.plot(grid, _mean_curve(curves, grid), color=colour, lw=2,
                    label=f"{_label(algo)} ({len(curves)} seeds)")
        ax.set_xlabel("env steps")
        ax.set_xlim(0, budget)
    for policy, value in reference_returns.items():
        ax_ret.axhline(value, color=_ALGO_COLOURS.get(policy, "k"), ls="--", lw=1,
                       label=f"{_label(policy)} (mean return {value:.0f})")
    ax_ret.set_ylabel("training episode return")
    ax_ring.set_ylabel("highest ring reached in the episode")
    ax_ring.set_yticks([1, 2, 3])
    ax_ring.set_ylim(0.8, 3.2)
    for ax in (ax_ret, ax_ring):
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    return fig


def plot_landscape(rows: Sequence[tuple[str, Landscape, np.ndarray | None]],
                   geometry: RingGeometry) -> Figure:
    """One row per checkpoint: V, U, I and Psi(anchor, .) over the rings, each map on its own colour scale.

    ``rows`` holds (label, landscape, generated start positions [n, 2] of the run's last snapshot or None);
    generated starts are drawn on the Psi maps (small dots, those on the field), anchors as white stars.
    """
    names = list(dict.fromkeys(name for _, land, _ in rows for name in land.maps))
    fig, axes = plt.subplots(max(1, len(rows)), max(1, len(names)),
                             figsize=(2.4 * max(1, len(names)), 2.5 * max(1, len(rows))), squeeze=False)
    for r, (label, land, generated) in enumerate(rows):
        on_rings = ring_mask(land.positions(), geometry)
        step = (land.xs[1] - land.xs[0]) / 2 if len(land.xs) > 1 else 0.0
        extent = (land.xs[0] - step, land.xs[-1] + step, land.ys[0] - step, land.ys[-1] + step)
        for c, name in enumerate(names):
            ax = axes[r][c]
            if name not in land.maps:
                ax.set_axis_off()
                continue
            draw_field(ax, geometry)
            values = np.ma.masked_where(~on_rings, land.maps[name])
            image = ax.imshow(values, origin="lower", extent=extent, cmap="viridis", zorder=0.5,
                              interpolation="nearest")
            fig.colorbar(image, ax=ax, fraction=0.046, pad=0.02).ax.tick_params(labelsize=6)
            if name.startswith("Psi@"):
                k = list(n for n in land.maps if n.startswith("Psi@")).index(name)
                if generated is not None and len(generated):
                    inside = np.all(np.abs(generated) <= geometry.field_half_size, axis=1)
                    ax.scatter(*generated[inside].T, s=2, c=_GENERATED, alpha=0.5, lw=0, zorder=2)
                ax.plot(*land.anchors[k], marker="*", color="white", mec="black", ms=9, zorder=3)
            ax.set_title(name.replace("Psi@", "Psi, anchor at ") + ("°" if "@" in name else ""),
                         fontsize=8)
            if c == 0:
                ax.set_ylabel(f"{label}\n{land.env_step:,} env steps", fontsize=8)
    fig.suptitle("Relay landscape over the rings (state of a ball at rest at each position; orange: "
                 "generated starts, last snapshot)", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    return fig


def plot_hitting_vs_difficulty(summary: Any, levels: Sequence[str], budget: int) -> Figure:
    """First hitting time of rings 2 and 3 (median, 95% CI bars) against the level, one line per policy.

    ``summary`` is the difficulty summary frame (columns ``difficulty``, ``algo``, ``ring<K>_median``,
    ``ring<K>_median_ci_low/high``, ``ring<K>_censored``, ``runs``); censored medians are drawn hollow.
    """
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    x_of = {level: i for i, level in enumerate(levels)}
    algos = list(dict.fromkeys(summary["algo"]))
    for ax, ring in zip(axes, (2, 3), strict=True):
        for j, algo in enumerate(algos):
            rows = summary[summary["algo"] == algo]
            x = np.array([x_of[d] for d in rows["difficulty"]], dtype=float) + 0.06 * (j - len(algos) / 2)
            med = rows[f"ring{ring}_median"].to_numpy(float)
            low, high = rows[f"ring{ring}_median_ci_low"].to_numpy(float), rows[f"ring{ring}_median_ci_high"]
            colour = _ALGO_COLOURS.get(algo)
            ax.errorbar(x, med, yerr=[med - low, high.to_numpy(float) - med], color=colour, lw=1.2,
                        capsize=3, marker="", label=_label(algo))
            censored = (rows[f"ring{ring}_censored"] * 2 > rows["runs"]).to_numpy()  # median is the budget
            ax.scatter(x[~censored], med[~censored], color=colour, zorder=3, s=22)
            ax.scatter(x[censored], med[censored], facecolor="white", edgecolor=colour, zorder=3, s=22)
        ax.axhline(budget, color="#868e96", ls=":", lw=1)
        ax.set_xticks(range(len(levels)), levels)
        ax.set_xlim(-0.5, len(levels) - 0.5)
        ax.set_yscale("log")
        ax.set_title(f"first hitting time of ring {ring}", fontsize=9)
        ax.set_xlabel("difficulty")
    axes[0].set_ylabel("env steps (median over seeds, 95% CI)")
    axes[0].legend(fontsize=7, loc="lower right")
    fig.suptitle(f"Hitting time against difficulty (hollow: the median run is censored at the budget, "
                 f"{budget:,} env steps, dotted)", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    return fig
