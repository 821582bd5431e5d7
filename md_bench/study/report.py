"""The study's outputs from its run directories, per difficulty level and over the levels.

Per level, in ``<out>/<level>/``: hitting_times.csv, summary.csv/.md, diagnostics.csv, landscape.csv,
starts.png, curves.png, landscape.png. Over the levels, in ``<out>/``: summary.csv/.md (a row per level and
policy) and hitting_vs_difficulty.png.

Only runs whose run.json says ``done`` enter the tables and figures (a run cut short would be censored at
fewer steps than the budget); the others are listed under the table. A level without a done run writes
nothing, so an ``--analyse-only`` before its runs exist cannot replace committed tables. The expert and
random references are rolled out here, at the same level, for the same seeds and budget.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

import md_envs
from md_bench.atomic import atomic_path
from md_bench.errors import UserError
from md_bench.launch.plan import RunSpec
from md_bench.study.design_power import MAX_SIMS, design_power_markdown, ladder_design_power
from md_bench.study.diagnostics import DIAGNOSTIC_COLUMNS, mean_diagnostics, run_diagnostics
from md_bench.study.hitting import (
    RINGS,
    HittingTime,
    first_hits,
    hitting_frame,
    ratio_table,
    summary_table,
)
from md_bench.study.ladder import (
    LADDER_FILES,
    SECONDARY_COMPARISONS,
    headline_markdown,
    ladder_markdown,
    ladder_rows,
    ladder_tables,
    secondary_markdown,
)
from md_bench.study.landscape import GATEWAY_RADIUS, Landscape, landscape_of, landscape_rows
from md_bench.study.precondition_summary import precondition_line, precondition_markdown, precondition_of
from md_bench.study.references import POLICIES, ReferenceRollout, run_reference
from md_bench.study.rundata import RunData, read_eval_episodes, read_run
from md_bench.study.three_ring import ALGO_NAMES, LEVELS, REFERENCE_ALGO, StudyBudget
from md_bench.training.run_dir import atomic_write_text
from md_envs.three_ring.geometry import RingGeometry

__all__ = [
    "DIFFICULTY_COLUMNS",
    "DIFFICULTY_FILES",
    "LANDSCAPE_COLUMNS",
    "OUTPUT_FILES",
    "SUMMARY_CSV_COLUMNS",
    "Report",
    "pooled_snapshots",
    "study_prefill",
    "write_difficulty_summary",
    "write_report",
]

OUTPUT_FILES = ("hitting_times.csv", "summary.csv", "summary.md", "diagnostics.csv", "landscape.csv",
                "starts.png", "curves.png", "landscape.png")
DIFFICULTY_FILES = ("summary.csv", "summary.md", "hitting_vs_difficulty.png")
LANDSCAPE_COLUMNS = ("algo", "seed", "env_step", "map", "source", "ring_1", "ring_2", "ring_3", "between_var",
                     "ring_range", "peak_x", "peak_y", "peak_ring",
                     "peak_gateway_distance", "gateway_z", "min", "max")
_STAT = ("reached", "censored", "median", "median_ci_low", "median_ci_high", "mean", "mean_ci_low",
         "mean_ci_high")
_RATIO = ("median", "median_ci_low", "median_ci_high", "mean", "mean_ci_low", "mean_ci_high")
_RATIO_SOURCE = ("ratio_of_medians", "median_ratio_ci_low", "median_ratio_ci_high", "ratio_of_means",
                 "mean_ratio_ci_low", "mean_ratio_ci_high")  # the ratio_table columns of _RATIO
#: The summary over levels: a row per (difficulty, policy); ``ring<K>_*`` the hitting-time statistics,
#: ``ratio<K>_*`` DreamerV3's hitting time over this policy's (ratio of medians / means, 95% CIs), then the
#: mean over seeds of MD's diagnostics (diagnostics.csv), empty where a policy logs none.
DIFFICULTY_COLUMNS = (
    "difficulty", "algo", "runs", "budget", "random_episode_ring2_rate",
    *(f"ring{k}_{c}" for k in RINGS for c in _STAT), *(f"ratio{k}_{c}" for k in RINGS for c in _RATIO),
    *DIAGNOSTIC_COLUMNS[3:],
)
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
    """What ``write_report`` wrote for one level and from which runs, with its tables for the summary."""

    level: str
    out: Path
    files: tuple[Path, ...]
    used: tuple[str, ...]  # algo/seed_k of the done runs that entered the tables
    left_out: tuple[str, ...]  # algo/seed_k (state) of runs that did not
    hits: pd.DataFrame  # hitting_times.csv
    summary: pd.DataFrame  # per (policy, ring): hitting_time rows of summary.csv
    ratios: pd.DataFrame  # DreamerV3 over every other algo and both references, per ring
    diagnostics: pd.DataFrame  # diagnostics.csv
    ladder: pd.DataFrame  # ladder.csv (empty without fixed-start evaluations: the cpu budget)
    premise: str  # how many runs pass the precondition ("" where none was checked)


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


def _level_line(level: str) -> str:
    spec = LEVELS[level]
    settings = ", ".join(f"{k}={v}" for k, v in spec.kwargs) or "the env's defaults"
    return (f"Difficulty `{level}`: task `{spec.task}` ({settings}); uniformly random actions reach ring 2 "
            f"in {spec.ring2_rate:.1%} and ring 3 in {spec.ring3_rate:.2%} of 500-step episodes "
            "(docs/three_ring.md).")


def _markdown(budget: StudyBudget, level: str, steps: int, summary: pd.DataFrame, ratios: pd.DataFrame,
              runs: Sequence[RunData], refs: Sequence[ReferenceRollout], left_out: Sequence[str],
              command: str, n_boot: int, diagnostics: pd.DataFrame, landscape: pd.DataFrame,
              extra: Sequence[str] = (), headline: Sequence[str] = ()) -> str:
    """The summary.md of one level.

    With a ``headline`` (the ladder's result) the ladder comes first and the first hitting times follow as
    the secondary, luck-prone reading they are (issue 25).
    """
    title = "the oracle ladder" if headline else "first hitting times"
    lines = [
        f"# Three-Ring case study: {title} (budget `{budget.name}`, difficulty `{level}`)",
        "",
        f"{budget.description}; {budget.obs} observations, preset `{budget.preset}`, "
        f"{steps:,} env steps per run. {_level_line(level)} Made by `{command}`.",
        "",
    ]
    if headline:
        lines += [*headline, *extra,
                  "## Secondary: first hitting times of training episodes", "",
                  "Luck-prone (issue 25: an untrained actor and the shared seed decide most first hits); "
                  "the ladder above reads them on the post-prefill clock, paired.", ""]
    lines += [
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
    lines += [*([] if headline else extra), *_diagnostics_markdown(diagnostics),
              *_landscape_markdown(landscape)]
    if left_out:
        lines += ["Runs not in these tables (not done): " + ", ".join(left_out) + ".", ""]
    lines += ["Figures: `starts.png` (where imagination starts, decoded ball positions over the rings, "
              "generated vs replayed starts), `curves.png` (training return and ring reached), "
              "`landscape.png` (V, U, I and Psi over the rings, one checkpoint per algorithm).", ""]
    return "\n".join(lines)


def _headline_intro(budget: StudyBudget, ladders: Sequence[pd.DataFrame]) -> list[str]:
    """The result section's heading and how to read it; an interim look says so (fewer pairs than planned)."""
    fewest: dict[str, int] = {}  # arm -> its fewest pairs over the levels
    for table in ladders:
        for arm, pairs in zip(table["arm"], table["pairs"], strict=True):
            fewest[arm] = min(fewest.get(arm, int(pairs)), int(pairs))
    short = {arm: n for arm, n in fewest.items() if n < budget.seeds}
    if not short:
        look = ""
    elif len(short) == len(fewest) and len(set(short.values())) == 1:
        look = f"**Interim look: {next(iter(short.values()))} of the {budget.seeds} planned pairs**"
    else:
        look = "**Interim look for " + ", ".join(f"`{arm}` ({n} of the {budget.seeds} planned pairs)"
                                                 for arm, n in short.items()) + "**"
    interim = ("" if not short else
               f" {look} (the budget's seeds). The declared verdict is read once, at {budget.seeds} pairs; a "
               "verdict before that is a look at data still coming in, not the result (reading every look at "
               "0.05 would raise the false-positive rate).")
    return ["## Result: the oracle ladder (primary: reliable reach, paired by seed)", "",
            f"Each arm against {_name(REFERENCE_ALGO)} on the same seeds, from the evaluation curve (mode "
            "policy, fixed start angles): the median over seeds of the paired ratio (> 1: the arm is faster; "
            ">= / <= mark bounds a censored pair can move), Holm's p over the arm's declared family and the "
            "declared verdict; "
            "held reach and the return area are secondary. Details, per seed and the precondition follow."
            + interim, ""]


def _result_section(budget: StudyBudget, levels: Sequence[tuple[str, pd.DataFrame, str]],
                    name_levels: bool) -> list[str]:
    """The result at the head of a summary.md: heading, the ladder's rows, the precondition counts.

    ``levels`` holds (level, ladder.csv frame, precondition line); empty when no level has a ladder.
    ``name_levels`` prefixes each precondition line with its level (the summary over levels).
    """
    table = headline_markdown([(level, ladder) for level, ladder, _ in levels], REFERENCE_ALGO)
    if not table:
        return []
    premises = [f"`{level}`: {premise}" if name_levels else premise
                for level, ladder, premise in levels if premise and not ladder.empty]
    return [*_headline_intro(budget, [ladder for _, ladder, _ in levels]), *table,
            *([" ".join(premises), ""] if premises else [])]


def _num(value: float, digits: int = 3) -> str:
    return "-" if not np.isfinite(value) else f"{value:.{digits}f}"


def _share(value: float) -> str:
    return "-" if not np.isfinite(value) else f"{value:.0%}"


def _diagnostics_markdown(diagnostics: pd.DataFrame) -> list[str]:
    logged = diagnostics[np.isfinite(diagnostics["psi_generated"].to_numpy(float))]
    if logged.empty:
        return []
    lines = ["## Mind Dreamer's diagnostics", "",
             "Means over seeds; logged values are averaged over the second half of each run. "
             "Psi of generated states vs of replayed negatives for the same anchors (`md/psi_generated`, "
             "`md/psi_replay`); self-consistency error of generated vs imagined states "
             "(`md/cycle_err_*`); share of generated starts decoded off the field (all snapshots / the "
             f"last); share of the last snapshot's starts within {GATEWAY_RADIUS} m of a gateway, generated "
             "vs replayed, beside the share of the rings' area there (what uniform starts would give).",
             "",
             "| algo | seeds | Psi generated | Psi replay | cycle err generated | cycle err imagined | "
             "off field (all / last) | at a gateway: generated / replayed / area |",
             "|---|---|---|---|---|---|---|---|"]
    for algo, group in logged.groupby("algo", sort=False):
        m = mean_diagnostics(group.to_dict("records"))
        lines.append(
            f"| {_name(algo)} | {len(group)} | {_num(m['psi_generated'])} | {_num(m['psi_replay'])} | "
            f"{_num(m['cycle_err_generated'])} | {_num(m['cycle_err_imagined'])} | "
            f"{_share(m['generated_off_field'])} / {_share(m['generated_off_field_last'])} | "
            f"{_share(m['generated_at_gateway'])} / {_share(m['replayed_at_gateway'])} / "
            f"{_share(m['rings_at_gateway'])} |")
    return lines + [""]


def _landscape_markdown(landscape: pd.DataFrame) -> list[str]:
    if landscape.empty:
        return []
    sources = sorted(set(landscape["source"]))
    how = {"replay": "replay posteriors up to the run's final checkpoint, averaged per 0.1 m bin of the "
                     "ball's true position",
           "held": "a ball held at rest at each point of a grid of positions (runs without replay or "
                   "state observations)"}
    lines = ["## Relay landscape (landscape.csv, landscape.png)", "",
             "Each map at the run's final checkpoint, from " + "; ".join(f"*{s}*: {how.get(s, s)}"
                                                                          for s in sources) + ". "
             "First whether the map tells the rings apart: its ring means (median over seeds) and the "
             "between-ring range (max - min of a seed's ring means, median over seeds). Then *peak at a "
             f"gateway*: seeds whose highest point on the rings lies within {GATEWAY_RADIUS} m of a "
             "gateway's centre; *gateway z*: (mean within that distance - mean "
             "elsewhere on the rings) / std on the rings, median over seeds (> 0: higher at the gateways).",
             "",
             "| algo | map | source | seeds | ring 1 / 2 / 3 (median) | between-ring range (median) | "
             "peak at a gateway | gateway z (median) | peak ring (per seed) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for (algo, name, source), group in landscape.groupby(["algo", "map", "source"], sort=False):
        at_gate = int((group["peak_gateway_distance"] <= GATEWAY_RADIUS).sum())
        rings = ", ".join(str(r) for r in group["peak_ring"])
        means = " / ".join(_float(_median(group[f"ring_{k}"])) for k in (1, 2, 3))
        lines.append(f"| {_name(algo)} | {name} | {source} | {len(group)} | {means} | "
                     f"{_float(_median(group['ring_range']))} | {at_gate} of {len(group)} | "
                     f"{_median(group['gateway_z']):+.2f} | {rings} |")
    return lines + [""]


def _median(values: pd.Series) -> float:
    """Median of the finite values; NaN (no warning) where a ring had no rows in any seed."""
    finite = values.to_numpy(float)
    finite = finite[np.isfinite(finite)]
    return float(np.median(finite)) if finite.size else float("nan")


def _float(value: float) -> str:
    """A landscape figure with 4 significant digits; ``-`` where no bin of that ring had rows."""
    return "-" if not np.isfinite(value) else f"{value:.4g}"


def _curve(run: RunData, column: str) -> tuple[np.ndarray, np.ndarray]:
    return run.episodes["step"].to_numpy(float), run.episodes[column].to_numpy(float)


def _save_png(fig: object, path: Path) -> None:
    import matplotlib.pyplot as plt

    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=130)  # type: ignore[attr-defined]
    plt.close(fig)  # type: ignore[arg-type]


def _landscape_figure_rows(runs: Sequence[RunData], lands: dict[str, Landscape],
                           geometry: RingGeometry) -> list[tuple[str, Landscape, np.ndarray | None]]:
    """For landscape.png: the lowest seed of each algorithm that has a landscape, with its last starts."""
    from md_bench.study.figures import start_positions

    rows, seen = [], set()
    for run in sorted(runs, key=lambda r: r.seed):
        key = f"{run.algo}/seed_{run.seed}"
        if run.algo in seen or key not in lands:
            continue
        seen.add(run.algo)
        generated = None
        if run.snapshot_paths:
            snap = run.snapshot(len(run.snapshot_paths) - 1)
            generated = start_positions(snap.obs, geometry)[snap.generated]
        rows.append((f"{_name(run.algo)} seed {run.seed}", lands[key], generated))
    order = {algo: i for i, algo in enumerate(dict.fromkeys(run.algo for run in runs))}
    return sorted(rows, key=lambda row: order[row[1].algo])


def study_prefill(specs: Sequence[RunSpec]) -> int:
    """The random-action prefill of the study's runs, from their resolved configs (preset and budget alike).

    The post-prefill clock of the ladder's first hits starts there. The runs of one study share a budget, so
    they share it; runs that disagree cannot share one clock (a one-line error).
    """
    values = sorted({int(spec.config().run.prefill) for spec in specs})
    if len(values) != 1:
        raise UserError(f"the study's runs have different prefills ({', '.join(map(str, values))} env "
                        "steps); their first hits have no common post-prefill clock")
    return values[0]


def write_report(budget: StudyBudget, specs: Sequence[RunSpec], out: Path, command: str,
                 n_boot: int = 10_000, boot_seed: int = 0, level: str = "hard") -> Report | None:
    """Read the runs of one level, roll out its references, and write every per-level file into ``out``.

    None (nothing written) when none of the runs is done.
    """
    from md_bench.study.figures import plot_curves, plot_landscape, plot_starts
    from md_bench.study.ladder_figures import evaluation_frame, plot_evaluation, plot_ladder

    out = Path(out)
    task = LEVELS[level].task
    steps = max(spec.budget for spec in specs)
    runs_all = [read_run(spec.algo, spec.seed, spec.out, spec.budget) for spec in specs]
    runs = [run for run in runs_all if run.status == "done"]
    left_out = tuple(f"{run.algo}/seed_{run.seed} ({run.status})" for run in runs_all if run.status != "done")
    if not runs:
        return None
    out.mkdir(parents=True, exist_ok=True)
    geometry = md_envs.make(task, obs_type="state").unwrapped.geometry
    seeds = sorted({spec.seed for spec in specs})
    refs = [run_reference(policy, seed, steps, task) for policy in POLICIES for seed in seeds]
    times = [t for run in runs for t in run_hitting_times(run)]
    times += [t for ref in refs for t in ref.hitting_times()]
    hits = hitting_frame(times)
    summary = summary_table(hits, n_boot=n_boot, seed=boot_seed)
    algos = list(dict.fromkeys(run.algo for run in runs))
    others = [a for a in algos if a != REFERENCE_ALGO] if REFERENCE_ALGO in algos else []
    ratios = ratio_table(hits, REFERENCE_ALGO, others, n_boot=n_boot, seed=boot_seed)
    ref_ratios = ratio_table(hits, REFERENCE_ALGO, POLICIES if REFERENCE_ALGO in algos else [],
                             n_boot=n_boot, seed=boot_seed)
    diagnostics = pd.DataFrame([run_diagnostics(run, geometry) for run in runs],
                               columns=list(DIAGNOSTIC_COLUMNS))
    lands: dict[str, Landscape] = {}
    land_rows = []
    for run in runs:
        land = landscape_of(run.path, run.env_steps)
        if land is not None:
            lands[f"{run.algo}/seed_{run.seed}"] = land
            land_rows += [{"algo": run.algo, "seed": run.seed, "env_step": land.env_step, **row}
                          for row in landscape_rows(land, geometry)]
    landscape = pd.DataFrame(land_rows, columns=list(LANDSCAPE_COLUMNS))
    prefill = study_prefill(specs)
    per_run, ladder = ladder_tables(runs, prefill, steps, REFERENCE_ALGO, n_boot=n_boot, seed=boot_seed)
    against = [(c, ladder_rows(per_run[per_run["algo"] != REFERENCE_ALGO], prefill, steps, c.arm,
                               n_boot=n_boot, seed=boot_seed, verdicts=False)) for c in SECONDARY_COMPARISONS]
    design = ladder_design_power(per_run, REFERENCE_ALGO, steps, sims=min(MAX_SIMS, n_boot), seed=boot_seed)
    checks = [(run, precondition_of(run.path, run.env_steps)) for run in runs]
    checked = [(f"{run.algo}/seed_{run.seed}", c) for run, c in checks if c]
    extra = [*precondition_markdown(checked),
             *ladder_markdown(per_run, ladder, REFERENCE_ALGO, steps, prefill),
             *design_power_markdown(design, REFERENCE_ALGO, steps),
             *(line for c, table in against for line in secondary_markdown(table, c))]
    premise = precondition_line(checked)
    headline = _result_section(budget, [(level, ladder, premise)], name_levels=False)

    paths = {name: out / name for name in OUTPUT_FILES}
    atomic_write_text(paths["hitting_times.csv"], hits.to_csv(index=False))
    atomic_write_text(paths["summary.csv"], _summary_csv(summary, ratios, hits).to_csv(index=False))
    atomic_write_text(paths["diagnostics.csv"], diagnostics.to_csv(index=False))
    atomic_write_text(paths["landscape.csv"], landscape.to_csv(index=False))
    atomic_write_text(paths["summary.md"], _markdown(budget, level, steps, summary, ratios, runs, refs,
                                                     left_out, command, n_boot, diagnostics, landscape,
                                                     extra, headline))
    extra_files = []
    if not per_run.empty:  # runs with fixed-start evaluations (the mech budget): the ladder's files
        # the comparisons and ladder_power.csv are written even when empty (header only): none goes stale
        frames = (per_run, ladder, *(table for _, table in against), design)
        for name, frame in zip(LADDER_FILES, frames, strict=True):
            atomic_write_text(out / name, frame.to_csv(index=False))
            extra_files.append(out / name)
        _save_png(plot_ladder(per_run, ladder, REFERENCE_ALGO, steps), out / "ladder.png")
        evaluated = {algo: [evaluation_frame(read_eval_episodes(run.path / "eval_episodes.jsonl"))
                            for run in runs if run.algo == algo] for algo in dict.fromkeys(per_run["algo"])}
        _save_png(plot_evaluation(evaluated, steps), out / "evaluation.png")
        extra_files += [out / "ladder.png", out / "evaluation.png"]
    by_algo = {algo: [run for run in runs if run.algo == algo] for algo in algos}
    starts = {algo: pooled_snapshots(mine, budget.snapshots, geometry) for algo, mine in by_algo.items()}
    _save_png(plot_starts({a: s for a, s in starts.items() if s} or {"no snapshots": []}, geometry),
              paths["starts.png"])
    curve = {algo: [_curve(r, "return") for r in mine] for algo, mine in by_algo.items()}
    ring = {algo: [_curve(r, "ring_max") for r in mine] for algo, mine in by_algo.items()}
    ref_returns = {p: float(np.mean([x for ref in refs if ref.policy == p for x in ref.returns]))
                   for p in POLICIES}
    _save_png(plot_curves(curve, ring, ref_returns, steps), paths["curves.png"])
    files = [p for name, p in paths.items() if name != "landscape.png"] + extra_files
    figure_rows = _landscape_figure_rows(runs, lands, geometry)
    if figure_rows:
        _save_png(plot_landscape(figure_rows, geometry), paths["landscape.png"])
        files.append(paths["landscape.png"])
    used = tuple(f"{run.algo}/seed_{run.seed}" for run in runs)
    return Report(level, out, tuple(files), used, left_out, hits, summary,
                  pd.concat([ratios, ref_ratios], ignore_index=True), diagnostics, ladder,
                  premise)


def difficulty_frame(reports: Sequence[Report]) -> pd.DataFrame:
    """The summary over levels: a row per (difficulty, policy) in DIFFICULTY_COLUMNS."""
    rows = []
    for report in reports:
        for algo in dict.fromkeys(report.summary["algo"]):
            row: dict[str, object] = {"difficulty": report.level, "algo": algo,
                                      "random_episode_ring2_rate": LEVELS[report.level].ring2_rate}
            for ring in RINGS:
                stats = report.summary[(report.summary["algo"] == algo) & (report.summary["ring"] == ring)]
                record = stats.iloc[0]
                row.update(runs=int(record["runs"]), budget=int(record["budget"]))
                row.update({f"ring{ring}_{c}": record[c] for c in _STAT})
                ratios = report.ratios
                ratio = ratios[(ratios["denominator"] == algo) & (ratios["ring"] == ring)]
                for column, name in zip(_RATIO, _RATIO_SOURCE, strict=True):
                    row[f"ratio{ring}_{column}"] = float(ratio.iloc[0][name]) if len(ratio) else float("nan")
            mine = report.diagnostics[report.diagnostics["algo"] == algo].to_dict("records")
            row.update(mean_diagnostics(mine) if mine else {c: float("nan") for c in DIAGNOSTIC_COLUMNS[3:]})
            rows.append(row)
    return pd.DataFrame(rows, columns=list(DIFFICULTY_COLUMNS))


def _difficulty_markdown(budget: StudyBudget, frame: pd.DataFrame, reports: Sequence[Report],
                         command: str) -> str:
    lines = [
        f"# Three-Ring case study over difficulty levels (budget `{budget.name}`)", "",
        f"{budget.description}. Made by `{command}`. One row per level and policy; per-level tables, "
        "figures and the runs left out are in `<level>/summary.md`.", "",
    ]
    lines += [_level_line(report.level) for report in reports] + [""]
    result = _result_section(budget, [(r.level, r.ladder, r.premise) for r in reports], name_levels=True)
    if result:
        lines += [*result, "## Secondary: first hitting times of training episodes", ""]
    lines += [
        "First hitting time (env steps from the start of training) of each ring: median [95% bootstrap CI] "
        "over seeds, censored runs counted as the budget (>= marks a lower bound). Ratio: "
        f"{_name(REFERENCE_ALGO)}'s hitting time over the policy's, ratio of medians [95% CI] (> 1: the "
        f"policy is faster; the paper reports \"nearly {_PAPER_RATIO}x\" for MD); bounded, not measured, "
        "where a side is censored.", "",
        "| difficulty | policy | runs | ring 2: median [CI] | censored | ratio | ring 3: median [CI] | "
        "censored | ratio |", "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in frame.to_dict("records"):
        cells = [row["difficulty"], _name(row["algo"]), str(row["runs"])]
        for ring in RINGS:
            stat, ratio = f"ring{ring}_", f"ratio{ring}_"
            bound = ">= " if row[stat + "censored"] else ""
            cells.append(f"{bound}{_steps(row[stat + 'median'])} [{_steps(row[stat + 'median_ci_low'])}, "
                         f"{_steps(row[stat + 'median_ci_high'])}]")
            cells.append(str(row[stat + "censored"]))
            cells.append(f"{_ratio(row[ratio + 'median'])} [{_ratio(row[ratio + 'median_ci_low'])}, "
                         f"{_ratio(row[ratio + 'median_ci_high'])}]" if np.isfinite(row[ratio + "median"])
                         else "-")
        lines.append("| " + " | ".join(cells) + " |")
    diag = frame[np.isfinite(frame["psi_generated"].to_numpy(float))]
    if not diag.empty:
        lines += ["", "Mind Dreamer's diagnostics beside the hitting times (mean over seeds; "
                  "`<level>/summary.md` explains each):", "",
                  "| difficulty | algo | Psi generated / replay | cycle err generated / imagined | "
                  "generated off field (all / last) | last starts at a gateway: generated / replayed / "
                  "area |",
                  "|---|---|---|---|---|---|"]
        for row in diag.to_dict("records"):
            lines.append(
                f"| {row['difficulty']} | {_name(row['algo'])} | {_num(row['psi_generated'])} / "
                f"{_num(row['psi_replay'])} | {_num(row['cycle_err_generated'])} / "
                f"{_num(row['cycle_err_imagined'])} | {_share(row['generated_off_field'])} / "
                f"{_share(row['generated_off_field_last'])} | {_share(row['generated_at_gateway'])} / "
                f"{_share(row['replayed_at_gateway'])} / {_share(row['rings_at_gateway'])} |")
    lines += ["", "Figure: `hitting_vs_difficulty.png`.", ""]
    return "\n".join(lines)


def write_difficulty_summary(budget: StudyBudget, reports: Sequence[Report], out: Path,
                             command: str) -> tuple[Path, ...]:
    """Write summary.csv, summary.md and hitting_vs_difficulty.png over the levels' reports into ``out``."""
    from md_bench.study.figures import plot_hitting_vs_difficulty

    out = Path(out)
    frame = difficulty_frame(reports)
    paths = {name: out / name for name in DIFFICULTY_FILES}
    atomic_write_text(paths["summary.csv"], frame.to_csv(index=False))
    atomic_write_text(paths["summary.md"], _difficulty_markdown(budget, frame, reports, command))
    steps = int(frame["budget"].max())
    seeds = pd.concat([r.hits.assign(difficulty=r.level) for r in reports], ignore_index=True)
    _save_png(plot_hitting_vs_difficulty(frame, [r.level for r in reports], steps, hits=seeds),
              paths["hitting_vs_difficulty.png"])
    return tuple(paths.values())
