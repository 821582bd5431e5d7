"""The case study's figures: where imagination starts, over the ring geometry, and the learning curves.

``starts.png`` is the paper's figure "Visualization of Sampling Dynamics on the Synthetic Three-Ring
Manifold": one row per algorithm, one column per training snapshot, the true field positions decoded from
the imagination start states drawn over the rings, walls and gateways of ``md_envs.three_ring.geometry``,
generated starts in one colour and replayed starts in another. Functions return figures; saving is the
caller's.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Wedge  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from md_bench.analysis.palette import method_colours  # noqa: E402
from md_bench.study.landscape import Landscape, ring_mask  # noqa: E402
from md_bench.study.three_ring import ALGO_NAMES  # noqa: E402
from md_envs.three_ring.geometry import RingGeometry  # noqa: E402
from md_envs.three_ring.render import FLOOR_COLOURS  # noqa: E402

__all__ = [
    "PooledSnapshot",
    "censored_flags",
    "draw_field",
    "label_of",
    "plot_curves",
    "plot_hitting_vs_difficulty",
    "plot_landscape",
    "plot_starts",
    "start_positions",
]

_GENERATED, _REPLAYED = "#E69F00", "#0072B2"  # Okabe-Ito orange and blue: apart for colour-blind readers
_GUIDE = "#595959"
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


def draw_field(ax: plt.Axes, geometry: RingGeometry, metres: tuple[bool, bool] = (False, False)) -> None:
    """Ring floors (the env's colours, pale), walls with their gateways, and gateway labels, in metres.

    Each gateway's label sits inside the ring it opens into, on a white box, so labels never sit on a wall
    or on each other. ``metres`` = (x ticks, y ticks) in metres on this panel (outer panels of a grid).
    """
    radii = geometry.wall_radii
    for k, colour in enumerate(FLOOR_COLOURS):
        face = tuple(0.25 * c / 255 + 0.75 for c in colour)
        ax.add_patch(Wedge((0, 0), radii[k + 1], 0, 360, width=radii[k + 1] - radii[k], facecolor=face,
                           edgecolor="none", zorder=0))
    for radius, start, extent in geometry.wall_arcs():
        theta = start + np.linspace(0.0, extent, max(8, int(128 * extent / (2 * math.pi))))
        ax.plot(radius * np.cos(theta), radius * np.sin(theta), color="#343a40", lw=1.0, zorder=1,
                solid_capstyle="round")
    for g, angle in enumerate(geometry.gateway_angles):
        r = 0.5 * (radii[g + 1] + radii[min(g + 2, len(radii) - 1)])  # inside the ring it opens into
        ax.text(r * math.cos(angle), r * math.sin(angle), f"{g + 1}\u2192{g + 2}", ha="center", va="center",
                fontsize=6, color="#343a40", zorder=4,
                bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.8})
    half = geometry.field_half_size
    ax.set_xlim(-half, half)
    ax.set_ylim(-half, half)
    ax.set_aspect("equal")
    ticks = [-half / 2, 0.0, half / 2]  # inside the frame, so neighbouring panels' labels never touch
    labels = [f"{-half / 2:g}", "0", f"{half / 2:g}"]
    ax.set_xticks(ticks, labels if metres[0] else [])
    ax.set_yticks(ticks, labels if metres[1] else [])
    ax.tick_params(labelsize=6, length=2)


_LABELS = {**ALGO_NAMES, "expert": "expert", "random": "random"}


def label_of(algo: str) -> str:
    """The name a figure shows for an algorithm or reference policy."""
    return _LABELS.get(algo, algo)


def censored_flags(values: Any) -> np.ndarray:
    """A censored column as bools, whether it holds bools or, read back from a CSV, the text True/False."""
    return values.astype(str).str.lower().isin(("true", "1")).to_numpy()


def plot_starts(rows: dict[str, Sequence[PooledSnapshot]], geometry: RingGeometry) -> Figure:
    """One row per algorithm, one column per snapshot: start positions over the field, in metres.

    Generated starts are drawn first and replayed ones over them (smaller), so neither kind hides the
    other wholesale; each panel's env step and shares sit inside it, so no title collides with the row above.
    """
    cols = max((len(s) for s in rows.values()), default=1) or 1
    n_rows = len(rows) or 1
    fig, axes = plt.subplots(n_rows, cols, figsize=(2.0 * cols + 0.4, 2.05 * n_rows + 0.6), squeeze=False)
    for r, (algo, snaps) in enumerate(rows.items()):
        for c in range(cols):
            ax = axes[r][c]
            draw_field(ax, geometry, metres=(r == n_rows - 1, c == 0))
            if c >= len(snaps):
                ax.set_axis_off()
                continue
            snap = snaps[c]
            half = geometry.field_half_size
            inside = np.all(np.abs(snap.positions) <= half, axis=1)  # False for NaN (no ball decoded)
            edge = 0.97 * half
            for mask, colour, size, alpha, z in ((snap.generated, _GENERATED, 4, 0.5, 2),
                                                 (~snap.generated, _REPLAYED, 2, 0.6, 3)):
                p = snap.positions[mask & inside]
                ax.scatter(p[:, 0], p[:, 1], s=size, c=colour, alpha=alpha, lw=0, zorder=z)
                off = snap.positions[mask & ~inside & np.all(np.isfinite(snap.positions), axis=1)]
                if len(off):  # decoded off the field: drawn on the frame, in the direction they lie
                    ax.scatter(*np.clip(off, -edge, edge).T, s=8, c=colour, marker="x", lw=0.5, zorder=z)
            lines = [f"{snap.env_step:,} env steps"]
            if snap.generated.any():
                lines.append(f"{snap.generated.mean():.0%} generated")
            off_count = int((~inside).sum())
            if off_count:
                lines.append(f"{off_count} off field")
            ax.text(0.02, 0.98, "\n".join(lines), transform=ax.transAxes, ha="left", va="top", fontsize=6,
                    zorder=5, bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "none", "alpha": 0.8})
            if c == 0:
                seeds = f"{snap.seeds} seed{'s' if snap.seeds != 1 else ''}"
                ax.set_ylabel(f"{label_of(algo)} ({seeds})\ny (m)", fontsize=8)
            if r == n_rows - 1:
                ax.set_xlabel("x (m)", fontsize=7)
    handles = [Line2D([], [], ls="", marker="o", color=colour, label=name)
               for colour, name in ((_REPLAYED, "replayed start"), (_GENERATED, "generated start"))]
    handles.append(Line2D([], [], ls="", marker="x", color="#495057",
                          label="decoded off the field (drawn at the frame)"))
    fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=7, frameon=False)
    fig.suptitle("Where imagination starts: decoded ball positions (metres), pooled over seeds", fontsize=9)
    fig.tight_layout(rect=(0, 0.05, 1, 0.96), h_pad=0.4, w_pad=0.2)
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


def reached_fraction(rings: Sequence[tuple[np.ndarray, np.ndarray]], ring: int,
                     grid: np.ndarray) -> np.ndarray:
    """Fraction of runs whose episodes have reached ``ring`` by each env step of ``grid``.

    A run that never does counts as not reached throughout: its hitting time is censored at its end.
    """
    if not rings:
        return np.full_like(grid, np.nan, dtype=float)
    first = []
    for x, y in rings:
        hit = np.flatnonzero(np.asarray(y) >= ring)
        first.append(float(np.asarray(x)[hit[0]]) if hit.size else math.inf)
    return (np.asarray(first)[:, None] <= grid[None, :]).mean(axis=0)


def plot_curves(
    returns: dict[str, list[tuple[np.ndarray, np.ndarray]]],
    rings: dict[str, list[tuple[np.ndarray, np.ndarray]]],
    reference_returns: dict[str, float],
    budget: int,
) -> Figure:
    """Training-episode return (thin: seeds, thick: mean) and the fraction of runs that reached rings 2 and 3.

    The right panel is what the hitting-time tables measure: the share of runs whose first episode in ring
    k ended by env step t (the empirical distribution of the first hitting time, censored at the budget).
    """
    fig, (ax_ret, ax_ring) = plt.subplots(1, 2, figsize=(9, 3.4))
    grid = np.linspace(0, budget, 201)
    # the analysis palette, no two methods of the figure alike
    colours = method_colours([*returns, *rings, *reference_returns])
    for algo, curves in returns.items():
        colour = colours[algo]
        for x, y in curves:
            ax_ret.plot(x, y, color=colour, lw=0.5, alpha=0.3)
        ax_ret.plot(grid, _mean_curve(curves, grid), color=colour, lw=1.8,
                    label=f"{label_of(algo)} ({len(curves)} seed{'s' if len(curves) != 1 else ''})")
    for policy, value in reference_returns.items():
        ax_ret.axhline(value, color=colours[policy], ls="--", lw=0.9,
                       label=f"{label_of(policy)} (mean return {value:.0f})")
    for algo, curves in rings.items():
        colour = colours[algo]
        for ring, dash in ((2, "-"), (3, "--")):
            ax_ring.step(grid, reached_fraction(curves, ring, grid), where="post", color=colour, ls=dash,
                         lw=1.5)
    algo_handles = [Line2D([], [], color=colours[a], lw=1.5,
                           label=f"{label_of(a)} ({len(c)} run{'s' * (len(c) != 1)})")
                    for a, c in rings.items()]
    ring_handles = [Line2D([], [], color=_GUIDE, ls=d, lw=1.5, label=f"ring {k}")
                    for k, d in ((2, "-"), (3, "--"))]
    for ax in (ax_ret, ax_ring):
        ax.set_xlabel("env steps")
        ax.set_xlim(0, budget)
        ax.grid(alpha=0.3, lw=0.5)
        ax.tick_params(labelsize=7)
    ax_ret.set_ylabel("training episode return", fontsize=8)
    ax_ring.set_ylabel("fraction of runs that reached the ring", fontsize=8)
    ax_ring.set_ylim(-0.02, 1.02)
    if ax_ret.get_legend_handles_labels()[0]:
        ax_ret.legend(fontsize=6.5, loc="upper left", frameon=False)
    if algo_handles:
        ax_ring.legend(handles=algo_handles + ring_handles, fontsize=6.5, loc="upper left", frameon=False)
    fig.tight_layout()
    return fig


def _quantity(name: str) -> str:
    """The colour-scale group of a map: every Psi anchor shares one scale (it is one quantity)."""
    return "Psi" if name.startswith("Psi@") else name


def plot_landscape(rows: Sequence[tuple[str, Landscape, np.ndarray | None]],
                   geometry: RingGeometry) -> Figure:
    """One row per checkpoint: V, U, I and Psi(anchor, .) over the rings, one colour scale per quantity.

    V, U, I and Psi each have a single scale over every panel that shows them (all rows, and all anchors of
    Psi), with its colour bar under the figure, so colours compare across seeds, algorithms and anchors.
    ``rows`` holds (label, landscape, generated start positions [n, 2] of the run's last snapshot or None);
    generated starts are drawn on the Psi maps (small dots, those on the field), anchors as white stars.
    """
    names = list(dict.fromkeys(name for _, land, _ in rows for name in land.maps))
    n_rows, n_cols = max(1, len(rows)), max(1, len(names))
    spans: dict[str, list[float]] = {}
    for _, land, _ in rows:
        on = ring_mask(land.positions(), geometry)
        for name, values in land.maps.items():
            v = np.asarray(values)[on]
            v = v[np.isfinite(v)]
            if v.size:
                lo, hi = spans.get(_quantity(name), [np.inf, -np.inf])
                spans[_quantity(name)] = [min(lo, float(v.min())), max(hi, float(v.max()))]
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(1.75 * n_cols + 0.3, 1.85 * n_rows + 1.0),
                             squeeze=False, layout="constrained")
    images: dict[str, tuple[object, list]] = {}
    for r, (label, land, generated) in enumerate(rows):
        on_rings = ring_mask(land.positions(), geometry)
        step = (land.xs[1] - land.xs[0]) / 2 if len(land.xs) > 1 else 0.0
        extent = (land.xs[0] - step, land.xs[-1] + step, land.ys[0] - step, land.ys[-1] + step)
        for c, name in enumerate(names):
            ax = axes[r][c]
            if name not in land.maps:
                ax.set_axis_off()
                continue
            draw_field(ax, geometry, metres=(r == n_rows - 1, c == 0))
            q = _quantity(name)
            lo, hi = spans.get(q, (0.0, 1.0))
            values = np.ma.masked_where(~on_rings, land.maps[name])
            image = ax.imshow(values, origin="lower", extent=extent, cmap="viridis", zorder=0.5,
                              interpolation="nearest", vmin=lo, vmax=hi if hi > lo else lo + 1e-9)
            images.setdefault(q, (image, []))[1].append(ax)
            if name.startswith("Psi@"):
                k = list(n for n in land.maps if n.startswith("Psi@")).index(name)
                if generated is not None and len(generated):
                    inside = np.all(np.abs(generated) <= geometry.field_half_size, axis=1)
                    ax.scatter(*generated[inside].T, s=2, c=_GENERATED, alpha=0.6, lw=0, zorder=2)
                ax.plot(*land.anchors[k], marker="*", color="white", mec="black", ms=8, zorder=3)
            ax.set_title(name.replace("Psi@", "Psi, anchor at ") + ("°" if "@" in name else ""), fontsize=7)
            if c == 0:
                ax.set_ylabel(f"{label}\n{land.env_step:,} env steps", fontsize=7)
    for q, (image, axs) in images.items():
        bar = fig.colorbar(image, ax=axs, location="bottom", shrink=0.8 if len(axs) > 1 else 0.9,
                           aspect=25 if len({id(a) for a in axs}) > n_rows else 12, pad=0.02)
        bar.set_label(f"{q} (one scale for every {q} panel)", fontsize=7)
        bar.ax.tick_params(labelsize=6)
        bar.ax.xaxis.set_major_locator(MaxNLocator(4))
    sources = {land.source for _, land, _ in rows}
    how = ("replay posteriors, mean per 0.1 m bin of true position" if sources == {"replay"} else
           "a ball at rest at each position" if sources == {"held"} else
           "replay posteriors per 0.1 m bin, or a ball at rest (see each run's source)")
    title = (f"Relay landscape over the rings ({how}; orange dots: generated starts of the last snapshot; "
             "white stars: Psi's anchors)")
    fig.suptitle(textwrap.fill(title, width=max(36, 30 * n_cols)), fontsize=8)  # one panel: several lines
    return fig


def plot_hitting_vs_difficulty(summary: Any, levels: Sequence[str], budget: int,
                               hits: Any = None) -> Figure:
    """First hitting time of rings 2 and 3 per level (categorical: no lines join the levels), per policy.

    ``summary`` is the difficulty summary frame (columns ``difficulty``, ``algo``, ``ring<K>_median``,
    ``ring<K>_median_ci_low/high``, ``ring<K>_censored``, ``runs``): a diamond is the median over seeds with
    its 95% CI bar. ``hits`` (optional: ``difficulty``, ``algo``, ``seed``, ``ring``, ``first_hit_step``,
    ``censored``, as in ``hitting_times.csv`` plus the level) adds one dot per seed. Censored values are
    lower bounds and look it: an open marker with an upward arrow at the budget (a seed that never reached
    the ring; a median whose middle run is censored), and a CI bar whose top is censored ends in an arrow.
    The legend sits under the panels, clear of every point.
    """
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), sharey=True)
    x_of = {level: i for i, level in enumerate(levels)}
    algos = list(dict.fromkeys(summary["algo"]))
    colours = method_colours(algos)  # the analysis palette, no two methods of the figure alike
    width = 0.7 / max(1, len(algos))
    rng = np.random.default_rng(0)  # jitter of the per-seed dots only
    for ax, ring in zip(axes, (2, 3), strict=True):
        for j, algo in enumerate(algos):
            colour = colours[algo]
            dodge = (j - (len(algos) - 1) / 2) * width
            rows = summary[summary["algo"] == algo]
            x = np.array([x_of[d] for d in rows["difficulty"]], dtype=float) + dodge
            med = rows[f"ring{ring}_median"].to_numpy(float)
            low = rows[f"ring{ring}_median_ci_low"].to_numpy(float)
            high = rows[f"ring{ring}_median_ci_high"].to_numpy(float)
            if hits is not None and len(hits):
                mine = hits[(hits["algo"] == algo) & (hits["ring"] == ring)]
                for level, group in mine.groupby("difficulty", sort=False):
                    if level not in x_of:
                        continue
                    cens = censored_flags(group["censored"])
                    steps = group["first_hit_step"].to_numpy(float)
                    xs = x_of[level] + dodge + rng.uniform(-0.3, 0.3, len(group)) * width
                    ax.scatter(xs[~cens], steps[~cens], s=9, color=colour, alpha=0.55, lw=0, zorder=2)
                    ax.scatter(xs[cens], np.full(cens.sum(), budget), s=14, marker="^", facecolor="none",
                               edgecolor=colour, lw=0.7, alpha=0.8, zorder=2)
            censored = (rows[f"ring{ring}_censored"] * 2 > rows["runs"]).to_numpy()  # median is the budget
            ax.vlines(x, low, high, color=colour, lw=1.3, zorder=3)
            top_censored = (high >= budget) & ~censored  # (a censored median carries its own arrow)
            ax.scatter(x[top_censored], high[top_censored], marker="^", s=22, color=colour, zorder=3)
            ax.scatter(x[~censored], med[~censored], marker="D", s=26, color=colour, edgecolor="black",
                       lw=0.5, zorder=4)
            ax.scatter(x[censored], med[censored], marker="D", s=26, facecolor="white", edgecolor=colour,
                       lw=1.2, zorder=4)
            for xi, mi in zip(x[censored], med[censored], strict=True):
                ax.annotate("", (xi, mi * 2.4), (xi, mi * 1.12), zorder=4,
                            arrowprops={"arrowstyle": "-|>", "color": colour, "lw": 1.2, "mutation_scale": 8})
        ax.axhline(budget, color=_GUIDE, ls=":", lw=0.9)
        ax.set_xticks(range(len(levels)), levels)
        ax.set_xlim(-0.5, len(levels) - 0.5)
        ax.set_yscale("log")
        ax.set_ylim(top=budget * 3)
        ax.set_title(f"first hitting time of ring {ring}", fontsize=9)
        ax.set_xlabel("difficulty (categorical)")
        ax.grid(axis="y", alpha=0.3, lw=0.5)
    axes[0].set_ylabel("env steps (log)")
    handles = [Line2D([], [], ls="", marker="D", color=colours[a],
                      markeredgecolor="black", markeredgewidth=0.5, label=label_of(a)) for a in algos]
    handles += [
        Line2D([], [], ls="", marker="D", markerfacecolor="white", markeredgecolor=_GUIDE,
               label="median censored (a lower bound)"),
        Line2D([], [], color=_GUIDE, lw=1.3, marker="^", markevery=[1],
               label="95% CI of the median (arrow: top censored)"),
        Line2D([], [], ls="", marker="o", color=_GUIDE, alpha=0.55, markersize=4, label="one seed"),
        Line2D([], [], ls="", marker="^", markerfacecolor="none", markeredgecolor=_GUIDE,
               label="seed that never reached it (at the budget)"),
        Line2D([], [], color=_GUIDE, ls=":", label=f"budget, {budget:,} env steps"),
    ]
    fig.legend(handles=handles, loc="lower center", ncol=5, fontsize=7, frameon=False)
    fig.suptitle("First hitting time against difficulty (median over seeds, 95% bootstrap CI; censored runs "
                 "count as the budget)", fontsize=9)
    fig.tight_layout(rect=(0, 0.14, 1, 0.95))
    return fig
