"""What MD's generator did in each run, beside its hitting times: Psi, cycle errors, where its starts fell.

From files only: ``metrics.jsonl`` (the keys MD logs, docs/mind_dreamer.md "Diagnostics") and the start
snapshots. Logged values are averaged over the second half of the run (rows at env steps >= half the
budget), past the first updates where the slow relay targets are still near zero.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from md_bench.logfiles import read_jsonl
from md_bench.study.landscape import GATEWAY_RADIUS, gateway_distance, ring_mask
from md_bench.study.rundata import RunData
from md_envs.three_ring.geometry import RingGeometry

__all__ = ["DIAGNOSTIC_COLUMNS", "METRIC_KEYS", "mean_diagnostics", "run_diagnostics"]

#: metrics.jsonl key -> column: Psi of generated states and of replayed negatives for the same anchors,
#: and the self-consistency error ||p(z|s) - p(z|Enc(Dec(s)))|| of generated and of imagined states.
METRIC_KEYS = {
    "md/psi_generated": "psi_generated",
    "md/psi_replay": "psi_replay",
    "md/cycle_err_generated": "cycle_err_generated",
    "md/cycle_err_imagined": "cycle_err_imagined",
}
DIAGNOSTIC_COLUMNS = (
    "algo", "seed", "metric_rows", *METRIC_KEYS.values(), "generated_starts", "generated_off_field",
    "generated_off_field_last", "generated_at_gateway", "replayed_at_gateway", "rings_at_gateway",
)


def _second_half_means(run: RunData) -> tuple[int, dict[str, float]]:
    """Rows used and the mean of each METRIC_KEYS key over the rows of the run's second half."""
    path = run.path / "metrics.jsonl"
    values: dict[str, list[float]] = {key: [] for key in METRIC_KEYS}
    rows = 0
    for row in read_jsonl(path, done=run.status == "done"):  # a torn row: one line naming the file
        if int(row.get("step", 0)) * 2 < run.budget:
            continue
        rows += 1
        for key in METRIC_KEYS:
            if key in row and row[key] is not None:
                values[key].append(float(row[key]))
    return rows, {column: float(np.mean(values[key])) if values[key] else float("nan")
                  for key, column in METRIC_KEYS.items()}


def _area_at_gateway(geometry: RingGeometry, n: int = 201) -> float:
    """Share of the rings' area within GATEWAY_RADIUS of a gateway (what uniform starts would give)."""
    xs = np.linspace(-geometry.wall_radii[-1], geometry.wall_radii[-1], n)
    grid = np.stack(np.meshgrid(xs, xs), axis=-1)
    rings = ring_mask(grid, geometry)
    return float(np.mean(gateway_distance(grid[rings], geometry) <= GATEWAY_RADIUS))


def run_diagnostics(run: RunData, geometry: RingGeometry) -> dict[str, Any]:
    """One row of diagnostics.csv for a run (NaN where the algorithm logs no such thing, e.g. DreamerV3).

    ``generated_off_field``: share of generated starts over all snapshots decoded outside the 2 m x 2 m
    field (``_last``: in the last snapshot). ``*_at_gateway``: share of generated / replayed starts in the
    last snapshot that decode within GATEWAY_RADIUS of a gateway; ``rings_at_gateway`` is that share for
    points spread uniformly over the rings, the baseline to compare with.
    """
    from md_bench.study.figures import start_positions

    rows, means = _second_half_means(run)
    half = geometry.field_half_size
    generated: list[np.ndarray] = []
    last_pos = last_gen = None
    for index in range(len(run.snapshot_paths)):
        snap = run.snapshot(index)
        pos = start_positions(snap.obs, geometry)
        generated.append(pos[snap.generated])
        last_pos, last_gen = pos, snap.generated
    gen_all = np.concatenate(generated) if generated else np.zeros((0, 2))

    def off(p: np.ndarray) -> float:
        return float(np.mean(~np.all(np.abs(p) <= half, axis=1))) if len(p) else float("nan")

    def at_gate(p: np.ndarray) -> float:
        return float(np.mean(gateway_distance(p, geometry) <= GATEWAY_RADIUS)) if len(p) else float("nan")

    last_generated = last_pos[last_gen] if last_pos is not None else np.zeros((0, 2))
    last_replayed = last_pos[~last_gen] if last_pos is not None else np.zeros((0, 2))
    return {"algo": run.algo, "seed": run.seed, "metric_rows": rows, **means,
            "generated_starts": len(gen_all),
            "generated_off_field": off(gen_all), "generated_off_field_last": off(last_generated),
            "generated_at_gateway": at_gate(last_generated), "replayed_at_gateway": at_gate(last_replayed),
            "rings_at_gateway": _area_at_gateway(geometry)}


def mean_diagnostics(rows: Sequence[dict[str, Any]]) -> dict[str, float]:
    """The mean over seeds of each numeric diagnostic (NaN rows are skipped per column)."""
    out = {}
    for column in DIAGNOSTIC_COLUMNS[3:]:
        values = np.array([row[column] for row in rows], dtype=np.float64)
        out[column] = float(np.nanmean(values)) if np.isfinite(values).any() else float("nan")
    return out
