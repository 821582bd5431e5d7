"""Files of ``md-bench study frozen``: one ``seed<k>.npz`` per finished seed, then frozen.csv/.md/.png/.pdf.

Each seed's measures and arrays are saved as soon as it finishes (a long run that stops later loses none),
and the tables and the figure are written from those files, so ``--analyse-only`` rebuilds them without
training. The CSV holds only what is deterministic given the seeds (no wall time); frozen.md adds the
command and the wall time.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from md_bench.atomic import atomic_path, save_npz_atomic, write_atomic
from md_bench.study.frozen import DISTINCT, ENRICHED, FLAT_TOLERANCE, LOSSES, SeedResult, where_sentence
from md_bench.study.landscape import GATEWAY_RADIUS
from md_envs.three_ring.geometry import RingGeometry

__all__ = ["read_seeds", "save_seed", "seed_path", "write_outputs"]


def seed_path(out: Path, seed: int) -> Path:
    """Where one seed's results are kept."""
    return Path(out) / f"seed{seed}.npz"


def save_seed(out: Path, result: SeedResult, wall_s: float) -> Path:
    """Save one seed's row (JSON), arrays and per-update losses."""
    path = seed_path(out, int(result.row["seed"]))
    losses = {f"loss_{k.split('/')[1]}": v for k, v in result.losses.items()}
    save_npz_atomic(path, row=np.array(json.dumps(result.row)), wall_s=np.array(wall_s),
                    decoded=result.decoded, anchor_xy=result.anchor_xy, psi_map=result.psi_map, xs=result.xs,
                    **losses)
    return path


def read_seeds(out: Path, seeds: list[int]) -> tuple[list[SeedResult], float]:
    """The saved results of ``seeds`` (in that order) and their summed wall time; missing ones skipped."""
    results, wall = [], 0.0
    for seed in seeds:
        path = seed_path(out, seed)
        if not path.is_file():
            continue
        with np.load(path) as data:
            losses = {f"loss/{k[5:]}": data[k] for k in data.files if k.startswith("loss_")}
            results.append(SeedResult(json.loads(str(data["row"])), data["decoded"], data["anchor_xy"],
                                      data["psi_map"], data["xs"], losses))
            wall += float(data["wall_s"])
    return results, wall


def _cell(value: Any) -> str:
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, float):
        return "nan" if not math.isfinite(value) else f"{value:.6g}"
    return str(value)


def _csv(rows: list[dict[str, Any]]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _cell(v) for k, v in row.items()})
    return buffer.getvalue()


def _markdown(rows: list[dict[str, Any]], command: str, wall_s: float) -> str:
    r0 = rows[0]
    losses = ", ".join(k.split("/")[1] for k in LOSSES)
    lines = [
        f"# The objective on a frozen model: Three-Ring {r0['level']}", "",
        "Written by `md-bench study frozen` (docs/study.md, \"The objective on a frozen model\").", "",
        f"Command: `{command}`", "",
        f"Wall time: {wall_s / 60:.1f} min for {len(rows)} seed(s) (one process).", "",
        "## Where the maximiser lies", "", where_sentence(rows), "",
        f"Rules: Psi's maximiser is *at the gateways* when the argmax bin lies within {GATEWAY_RADIUS} m "
        f"of a gateway and the gateway contrast z (landscape_rows) is at least {DISTINCT}; else *ring k* "
        f"when the range of the ring means reaches {DISTINCT} on-ring standard deviations of the binned "
        f"map; else *nowhere distinct*. G's outputs are *at the gateways* when on-ring outputs lie there "
        f"at least {ENRICHED:g}x as often as the region's area share; else the ring (or off the rings) "
        "holding most; over seeds, the label of a majority.", "",
        "## Per seed", "",
        "| seed | replay rows (ring 1/2/3) | losses flat | R² RVF online/slow | R² RUF online/slow "
        "| frozen | G: ring 1/2/3/off | G at gateway (area) | G median dist. | Psi ring 1/2/3 "
        "| between-ring var (range) | argmax bin (ring, gw dist.) | gateway z | Psi | G |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['seed']} | {r['replay_rows']} "
            f"({r['replay_ring_1']}/{r['replay_ring_2']}/{r['replay_ring_3']}) "
            f"| {r['losses_flattened']}/{len(LOSSES)} | {r['r2_rvf_online']:.2f}/{r['r2_rvf_slow']:.2f} "
            f"| {r['r2_ruf_online']:.2f}/{r['r2_ruf_slow']:.2f} | {r['frozen_ok']} "
            f"| {r['g_ring_1']:.0%}/{r['g_ring_2']:.0%}/{r['g_ring_3']:.0%}/{r['g_off_rings']:.0%} "
            f"| {r['g_gateway']:.0%} ({r['g_gateway_area']:.1%}) | {r['g_median_anchor_distance']:.2f} m "
            f"| {r['psi_ring_1']:.4g}/{r['psi_ring_2']:.4g}/{r['psi_ring_3']:.4g} "
            f"| {r['between_var']:.3g} ({r['ring_range']:.3g}) "
            f"| ({r['peak_x']:+.2f}, {r['peak_y']:+.2f}) m "
            f"(ring {r['peak_ring']}, {r['peak_gateway_distance']:.2f} m) "
            f"| {r['gateway_z']:+.2f} | {r['psi_class']} | {r['g_class']} |")
    lines += [
        "", "## Columns", "",
        f"- *losses flat*: of the training losses ({losses}), how many changed by at most "
        f"{FLAT_TOLERANCE:.0%} between the mean of the last 10% of updates and the 10% before "
        "(frozen.csv `flat_*` holds each relative change).",
        "- *R²*: 1 - SSE/SST of the relay networks (online, and the slow copies that score G by default) "
        "against their own k-horizon hindsight targets (as `_relay_step` forms them) over the valid pairs of "
        "8 replay batches, at the end of training.",
        "- *frozen*: every parameter and buffer outside G (and its pools) is unchanged after G's steps.",
        "- *G*: decoded (x, y) of G(anchor, eps), 8 noise draws per anchor: the share on each ring, off the "
        f"rings (inside the inner wall or past the outer one); at a gateway: the share of on-ring outputs "
        f"within {GATEWAY_RADIUS} m of a gateway centre, beside that region's share of the ring area; "
        "median distance from the output's anchor.",
        "- *Psi*: Psi(anchor, s') averaged over the anchors at every replay posterior, binned by true "
        "position (0.1 m bins, bins with rows); ring means over the bins whose centre lies on that ring; "
        "between-ring variance and range of those means; argmax bin and gateway z as `landscape_rows` "
        "defines them.", "",
    ]
    return "\n".join(lines)


def _figure(results: list[SeedResult], geometry: RingGeometry) -> Any:
    """Row 1: G's decoded outputs over the rings; row 2: binned Psi, one colour scale over every seed."""
    import matplotlib.pyplot as plt

    from md_bench.study.figures import draw_field
    from md_bench.study.landscape import ring_mask

    n = len(results)
    values = np.concatenate([r.psi_map[np.isfinite(r.psi_map)].ravel() for r in results])
    lo, hi = (float(values.min()), float(values.max())) if values.size else (0.0, 1.0)
    fig, axes = plt.subplots(2, n, figsize=(2.1 * n + 0.4, 4.9), squeeze=False, layout="constrained")
    gates = [(geometry.wall_radii[g + 1] * math.cos(a), geometry.wall_radii[g + 1] * math.sin(a))
             for g, a in enumerate(geometry.gateway_angles)]
    image = None
    for c, result in enumerate(results):
        r = result.row
        top, bottom = axes[0][c], axes[1][c]
        for ax, last in ((top, False), (bottom, True)):
            draw_field(ax, geometry, metres=(last, c == 0))
            for x, y in gates:
                ax.add_patch(plt.Circle((x, y), GATEWAY_RADIUS, fill=False, ls="--", lw=0.7, color="#d62728",
                                        zorder=3))
        inside = np.all(np.abs(result.decoded) <= geometry.field_half_size, axis=1)
        top.scatter(*result.decoded[inside].T, s=3, c="#E69F00", alpha=0.6, lw=0, zorder=2)
        top.scatter(*result.anchor_xy.T, s=4, c="#0072B2", marker="x", lw=0.6, zorder=2)
        top.set_title(f"seed {r['seed']}: G's outputs ({r['g_off_field']:.0%} off the field)", fontsize=7)
        step = (result.xs[1] - result.xs[0]) / 2 if len(result.xs) > 1 else 0.05
        extent = (result.xs[0] - step, result.xs[-1] + step, result.xs[0] - step, result.xs[-1] + step)
        x, y = np.meshgrid(result.xs, result.xs)
        shown = np.ma.masked_where(~(ring_mask(np.stack([x, y], -1), geometry) & np.isfinite(result.psi_map)),
                                   result.psi_map)
        image = bottom.imshow(shown, origin="lower", extent=extent, cmap="viridis", zorder=0.5,
                              interpolation="nearest", vmin=lo, vmax=hi if hi > lo else lo + 1e-9)
        bottom.plot(r["peak_x"], r["peak_y"], marker="*", color="white", mec="black", ms=8, zorder=4)
        bottom.set_title(f"Psi: argmax ring {r['peak_ring']}, gateway z {r['gateway_z']:+.2f}", fontsize=7)
        if c == 0:
            top.set_ylabel("y [m]", fontsize=7)
            bottom.set_ylabel("y [m]", fontsize=7)
        bottom.set_xlabel("x [m]", fontsize=7)
    if image is not None:
        bar = fig.colorbar(image, ax=list(axes[1]), location="bottom", shrink=0.8, aspect=30, pad=0.02)
        bar.set_label("Psi(anchor, s'), mean over anchors, 0.1 m bins\n(one scale for every seed)",
                      fontsize=7)
        bar.ax.tick_params(labelsize=6)
    fig.suptitle("The objective on a frozen model\norange dots: G's outputs; blue x: anchors; star: argmax "
                 f"bin;\ndashed circles: {GATEWAY_RADIUS} m round the gateways", fontsize=7)
    return fig


def write_outputs(out: Path, results: list[SeedResult], geometry: RingGeometry, command: str,
                  wall_s: float) -> list[Path]:
    """frozen.csv, frozen.md, frozen.png and frozen.pdf in ``out``; the paths written."""
    import matplotlib.pyplot as plt

    rows = [r.row for r in results]
    out = Path(out)
    paths = [write_atomic(out / "frozen.csv", _csv(rows)),
             write_atomic(out / "frozen.md", _markdown(rows, command, wall_s))]
    fig = _figure(results, geometry)
    try:
        for suffix in ("png", "pdf"):
            with atomic_path(out / f"frozen.{suffix}") as tmp:
                fig.savefig(tmp, format=suffix, dpi=160, metadata={"CreationDate": None} if suffix == "pdf"
                            else {"Software": None})
            paths.append(out / f"frozen.{suffix}")
    finally:
        plt.close(fig)
    return paths

