"""The study's outputs from its run directories: hitting_times.csv, summary.csv/.md, starts.png, curves.png.

Only runs whose run.json says ``done`` enter the tables and figures (a run cut short would be censored at
fewer steps than the budget); the others are listed under the table. The expert and random references
are rolled out here, for the same seeds and budget.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from md_bench.atomic import atomic_path
from md_bench.launch.plan import RunSpec
from md_bench.study.hitting import (
    RINGS,
    HittingTime,
    first_hits,
    hitting_frame,
    ratio_table,
    summary_table,
)
from md_bench.study.references import POLICIES, ReferenceRollout, run_reference
from md_bench.study.rundata import RunData, read_run
from md_bench.study.three_ring import ALGO_NAMES, REFERENCE_ALGO, StudyBudget
from md_bench.training.run_dir import atomic_write_text
from md_envs.three_ring.geometry import RingGeometry

__all__ = ["OUTPUT_FILES", "SUMMARY_CSV_COLUMNS", "Report", "pooled_snapshots", "write_report"]

OUTPUT_FILES = ("hitting_times.csv", "summary.csv", "summary.md", "starts.png", "curves.png")
#: summary.csv: ``kind`` is ``hitting_time`` (per policy and ring) or ``ratio`` (``algo`` = "a/b": a's
#: hitting time over b's; median/mean are the ratio of medians/means, runs/reached/censored count both).
SUMMARY_CSV_COLUMNS = (
    "kind", "algo", "ring", "runs", "reached", "censored", "median", "median_ci_low", "median_ci_high",
    "mean", "mean_ci_low", "mean_ci_high", "budget",
)
_NAMES = {**ALGO_NAMES, "expert": "scripted expert", "random": "uniform random actions"}
#: "nearly a 4.2x acceleration for first hitting time over DreamerV3" (paper, Sec. Visualizing ACI).
_PAPER_RATIO = 4.2


@dataclass(frozen=True)
class Report:
    """What ``write_report`` wrote and from which runs."""

    out: Path
    files: tuple[Path, ...]
    used: tuple[str, ...]  # algo/seed_k of the done runs that entered the tables
    left_out: tuple[str, ...]  # algo/seed_k (state) of runs that did not


def _name(algo: str) -> str:
    return _NAMES.get(algo, algo)


def _steps(value: float) -> str:
    return "-" if not np.isfinite(value) else f"{value:,.0f}"


def _ratio(value: float) -> str:
    return "-" if not np.isfinite(value) else f"{value:.2f}x"


def run_hitting_times(run: RunData) -> list[HittingTime]:
    """First hitting times of rings 2 and 3 in one run, censored at its budget."""
    hits = first_hits(run.episodes)
    return [HittingTime(run.algo, run.seed, ring, hits[ring], run.budget) for ring in RINGS]


def pooled_snapshots(runs: Sequence[RunData], count: int, geometry: RingGeometry) -> list:
    """Up to ``count`` distinct training moments, evenly spaced over the snapshot steps of ``runs``.

    Each moment pools, for every run, the snapshot nearest to it (seeds snapshot at the same update counts,
    so these are the same moment in every seed unless a run is shorter).
    """
    from md_bench.study.figures import PooledSnapshot, start_positions

    steps = {id(run): run.snapshot_steps() for run in runs}
    every = sorted({s for v in steps.values() for s in v})
    if not every or count < 1:
        return []
    picks = np.unique(np.linspace(0, len(every) - 1, min(count, len(every))).round().astype(int))
    targets = [every[i] for i in picks]
    pooled = []
    for target in targets:
        positions, generated, at = [], [], []
        for run in runs:
            if not steps[id(run)]:
                continue
            index = int(np.argmin(np.abs(np.asarray(steps[id(run)]) - target)))
            snap = run.snapshot(index)
            positions.append(start_positions(snap.obs, geometry))
            generated.append(snap.generated)
            at.append(snap.env_step)
        if positions:
            pooled.append(PooledSnapshot(runs[0].algo, int(np.median(at)), np.concatenate(positions),
                                         np.concatenate(generated), len(positions)))
    return pooled


def _summary_csv(summary: pd.DataFrame, ratios: pd.DataFrame, hits: pd.DataFrame) -> pd.DataFrame:
    rows = [dict(kind="hitting_time", **row) for row in summary.to_dict("records")]
    for r in ratios.to_dict("records"):
        both = hits[hits["algo"].isin([r["numerator"], r["denominator"]]) & (hits["ring"] == r["ring"])]
        rows.append({
            "kind": "ratio", "algo": f"{r['numerator']}/{r['denominator']}", "ring": r["ring"],
            "runs": len(both), "reached": int((~both["censored"]).sum()),
            "censored": int(both["censored"].sum()),
            "median": r["ratio_of_medians"], "median_ci_low": r["median_ratio_ci_low"],
            "median_ci_high": r["median_ratio_ci_high"], "mean": r["ratio_of_means"],
            "mean_ci_low": r["mean_ratio_ci_low"], "mean_ci_high": r["mean_ratio_ci_high"],
            "budget": int(both["budget"].max()),
        })
    return pd.DataFrame(rows, columns=list(SUMMARY_CSV_COLUMNS))


def _markdown(budget: StudyBudget, steps: int, summary: pd.DataFrame, ratios: pd.DataFrame,
              runs: Sequence[RunData], refs: Sequence[ReferenceRollout], left_out: Sequence[str],
              command: str, n_boot: int) -> str:
    lines = [
        f"# Three-Ring case study: first hitting times (budget `{budget.name}`)",
        "",
        f"{budget.description}; {budget.obs} observations, preset `{budget.preset}`, "
        f"{steps:,} env steps per run. Made by `{command}`.",
        "",
        "First hitting time: the env step (counted from the start of training, the random-action prefill "
        "included, evaluation episodes not counted) at which a training episode first reached the ring. "
        f"**Runs that never reached a ring within the budget are censored and count as the budget "
        f"({steps:,} env steps)**, so a median or mean marked >= is a lower bound. 95% CIs: percentile "
        f"bootstrap over seeds ({n_boot:,} resamples).",
        "",
        "| policy | ring | runs | reached | censored (= budget) | median | median 95% CI | mean "
        "| mean 95% CI |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in summary.to_dict("records"):
        bound = ">= " if row["censored"] else ""
        median_ci = f"[{_steps(row['median_ci_low'])}, {_steps(row['median_ci_high'])}]"
        mean_ci = f"[{_steps(row['mean_ci_low'])}, {_steps(row['mean_ci_high'])}]"
        lines.append(
            f"| {_name(row['algo'])} | {row['ring']} | {row['runs']} | {row['reached']} | {row['censored']} "
            f"| {bound}{_steps(row['median'])} | {median_ci} | {bound}{_steps(row['mean'])} | {mean_ci} |"
        )
    lines += ["", f"## Speed-up: {_name(REFERENCE_ALGO)}'s hitting time over each other algorithm's", ""]
    if ratios.empty:
        lines.append(f"No ratio: it needs done runs of {_name(REFERENCE_ALGO)} and of another algorithm "
                     "(e.g. `--algos md,dreamerv3`).")
    else:
        lines += [
            f"The paper reports \"nearly a {_PAPER_RATIO}x acceleration for first hitting time\" of MD over "
            "DreamerV3 (ratio > 1: the other algorithm is faster). Where one side has censored runs the "
            f"ratio is bounded, not measured: censored {_name(REFERENCE_ALGO)} runs make it a lower bound, "
            "censored runs of the other algorithm an upper bound; with every run of both sides censored it "
            "is 1 by construction.",
            "",
            "| ratio | ring | ratio of medians | 95% CI | ratio of means | 95% CI | censored (numerator / "
            "denominator) |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in ratios.to_dict("records"):
            lines.append(
                f"| {_name(r['numerator'])} / {_name(r['denominator'])} | {r['ring']} | "
                f"{_ratio(r['ratio_of_medians'])} | [{_ratio(r['median_ratio_ci_low'])}, "
                f"{_ratio(r['median_ratio_ci_high'])}] | {_ratio(r['ratio_of_means'])} | "
                f"[{_ratio(r['mean_ratio_ci_low'])}, {_ratio(r['mean_ratio_ci_high'])}] | "
                f"{r['censored_numerator']} / {r['censored_denominator']} |"
            )
    lines += ["", "## Returns", "",
              "| policy | runs | training return, last 5 episodes (mean over seeds) | last eval return |",
              "|---|---|---|---|"]
    for algo in dict.fromkeys(run.algo for run in runs):
        mine = [run for run in runs if run.algo == algo]
        last = [run.episodes["return"].tail(5).mean() for run in mine if not run.episodes.empty]
        evals = [run.evals["return"].iloc[-1] for run in mine if not run.evals.empty]
        lines.append(f"| {_name(algo)} | {len(mine)} | {np.mean(last) if last else float('nan'):.1f} | "
                     f"{np.mean(evals) if evals else float('nan'):.1f} |")
    for policy in POLICIES:
        returns = [ret for ref in refs if ref.policy == policy for ret in ref.returns]
        lines.append(f"| {_name(policy)} | {sum(ref.policy == policy for ref in refs)} | "
                     f"{np.mean(returns):.1f} (every episode run) | - |")
    lines += ["", "The expert and the random policy run directly in the env (state observations; the "
              "dynamics do not depend on the observation), one rollout per seed over the same budget; the "
              "expert's rollout stops after the episode in which it reaches ring 3.", ""]
    if left_out:
        lines += ["Runs not in these tables (not done): " + ", ".join(left_out) + ".", ""]
    lines += ["Figures: `starts.png` (where imagination starts, decoded ball positions over the rings, "
              "generated vs replayed starts), `curves.png` (training return and ring reached).", ""]
    return "\n".join(lines)


def _curve(run: RunData, column: str) -> tuple[np.ndarray, np.ndarray]:
    return run.episodes["step"].to_numpy(float), run.episodes[column].to_numpy(float)


def _save_png(fig: object, path: Path) -> None:
    import matplotlib.pyplot as plt

    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=130)  # type: ignore[attr-defined]
    plt.close(fig)  # type: ignore[arg-type]


def write_report(budget: StudyBudget, specs: Sequence[RunSpec], out: Path, command: str,
                 n_boot: int = 10_000, boot_seed: int = 0) -> Report:
    """Read the runs of ``specs``, roll out the references, and write every output file into ``out``."""
    from md_bench.study.figures import plot_curves, plot_starts

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    geometry = RingGeometry()
    steps = max(spec.budget for spec in specs)
    runs_all = [read_run(spec.algo, spec.seed, spec.out, spec.budget) for spec in specs]
    runs = [run for run in runs_all if run.status == "done"]
    left_out = tuple(f"{run.algo}/seed_{run.seed} ({run.status})" for run in runs_all if run.status != "done")
    seeds = sorted({spec.seed for spec in specs})
    refs = [run_reference(policy, seed, steps) for policy in POLICIES for seed in seeds]
    times = [t for run in runs for t in run_hitting_times(run)]
    times += [t for ref in refs for t in ref.hitting_times()]
    hits = hitting_frame(times)
    summary = summary_table(hits, n_boot=n_boot, seed=boot_seed)
    algos = list(dict.fromkeys(run.algo for run in runs))
    others = [a for a in algos if a != REFERENCE_ALGO] if REFERENCE_ALGO in algos else []
    ratios = ratio_table(hits, REFERENCE_ALGO, others, n_boot=n_boot, seed=boot_seed)

    paths = {name: out / name for name in OUTPUT_FILES}
    atomic_write_text(paths["hitting_times.csv"], hits.to_csv(index=False))
    atomic_write_text(paths["summary.csv"], _summary_csv(summary, ratios, hits).to_csv(index=False))
    atomic_write_text(paths["summary.md"], _markdown(budget, steps, summary, ratios, runs, refs, left_out,
                                                     command, n_boot))
    by_algo = {algo: [run for run in runs if run.algo == algo] for algo in algos}
    starts = {algo: pooled_snapshots(mine, budget.snapshots, geometry) for algo, mine in by_algo.items()}
    _save_png(plot_starts({a: s for a, s in starts.items() if s} or {"no snapshots": []}, geometry),
              paths["starts.png"])
    curve = {algo: [_curve(r, "return") for r in mine] for algo, mine in by_algo.items()}
    ring = {algo: [_curve(r, "ring_max") for r in mine] for algo, mine in by_algo.items()}
    ref_returns = {p: float(np.mean([x for ref in refs if ref.policy == p for x in ref.returns]))
                   for p in POLICIES}
    _save_png(plot_curves(curve, ring, ref_returns, steps), paths["curves.png"])
    used = tuple(f"{run.algo}/seed_{run.seed}" for run in runs)
    return Report(out, tuple(paths.values()), used, left_out)
