"""The oracle ladder table: each arm against DreamerV3 on the same seeds, by reliable reach and more.

Issue 25's experiment compares arms that share env starts and prefill seed by seed (seed k of every algo
is paired), so every statistic here is paired (``paired.compare``): the median of per-seed log-ratios of
DreamerV3's time over the arm's (> 1: the arm is faster), a bootstrap over seeds that keeps pairs together,
a Wilcoxon signed-rank p-value, censoring counts and bounds, Kaplan-Meier medians and restricted means.

Metrics per run (docs/study.md, "Reliable reach and paired statistics"):

- **reliable reach** of ring 2 and ring 3 (primary): the first evaluation step from which every
  evaluation has at least 80% of its fixed-start episodes reaching the ring within 500 steps
  (``reach.reliable_reach``; env steps, prefill included, since no evaluation precedes the prefill's end);
- **held reach** of rings 2 and 3 (secondary, declared after the first 7 runs): the first evaluation
  step that starts ``HELD_STREAK`` (3) passing evaluations in a row (or the reliable reach, if earlier),
  which a dip at the budget's end does not censor (``reliable_reach(streak=3)``);
- the area under the evaluation-return curve (a mean return; paired difference to DreamerV3);
- first hitting time by the training policy, on the post-prefill clock (secondary; luck-prone).

The verdict (declared before seeds 4-9 of the mech ladder ran): on each primary metric, Holm's correction
over the arms of a declared family (``HOLM_FAMILIES``), and "arm faster"/"arm slower" only where the median
ratio's bounds cannot move it across 1 (``verdict``). Each arm is also compared with the oracle arm (the
upper bound), coverage starts, the identity generator and the placebo (``SECONDARY_COMPARISONS``;
secondary, no verdict).

Nothing here imports torch.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
import pandas as pd

from md_bench.study.paired import (
    Bounded,
    PairedResult,
    Time,
    compare,
    format_p,
    format_steps,
    holm_adjust,
    paired_cells,
)
from md_bench.study.power import informative_log_ratios, log_ratio_sd, power_rows
from md_bench.study.reach import post_prefill_hits, reliable_reach, return_auc
from md_bench.study.rundata import RunData, read_eval_episodes

__all__ = ["COVERAGE_ALGO", "HOLM_FAMILIES", "IDENTITY_ALGO", "LADDER_COLUMNS", "LADDER_FILES",
           "ORACLE_ALGO", "PLACEBO_ALGO", "RUN_COLUMNS", "SECONDARY_COMPARISONS", "TIME_METRICS",
           "SecondaryComparison", "area_differences", "headline_markdown", "holm_families",
           "ladder_markdown", "ladder_rows", "ladder_tables", "metric_times", "per_seed_markdown",
           "point_of", "run_metrics", "secondary_markdown", "verdict", "without_note"]

RUN_COLUMNS = ("algo", "seed", "reach2", "reach2_censored", "reach3", "reach3_censored", "held2",
               "held2_censored", "held3", "held3_censored", "auc",
               "hit2_post", "hit2_censored", "hit3_post", "hit3_censored", "evaluations")
LADDER_COLUMNS = ("metric", "arm", "runs", "pairs", "censored", "median_ratio", "wilcoxon_p", "holm_p",
                  "verdict", "holm_family", "km_median", "rmst", "rmst_difference", "sd_log_ratio",
                  "power_2x", "power_4.2x", "seeds_80_2x", "seeds_80_4.2x")
#: The metrics compared as times (smaller is better), with how a run's time is read.
TIME_METRICS = ("reach2", "reach3", "held2", "held3", "hit2", "hit3")
#: The upper-bound arm (oracle starts): the MD arms are also compared with it, as a secondary table.
ORACLE_ALGO = "dreamerv3_oracle"
#: Coverage without targeting: the other arms are also compared with it (targeting vs coverage; secondary).
COVERAGE_ALGO = "dreamerv3_coverage"
#: MD with an identity generator (s' = (h, z re-drawn)): the arms are also compared with it, so MD's row says
#: what the learned jump adds to re-drawing z at a scored start (secondary).
IDENTITY_ALGO = "md_identity_g"
#: The placebo: MD's learners without generated starts, DreamerV3's behaviour on another random stream.
PLACEBO_ALGO = "md_no_gen"
#: The primary metrics (issue 25): each corrected on its own, within each Holm family of arms; a verdict each.
PRIMARY_METRICS = ("reach2", "reach3")
#: The family-wise error rate of the verdicts (declared 2026-12-21, before seeds 4-9 of the mech ladder ran).
ALPHA = 0.05
#: The Holm families of the primary verdicts, each declared before its arms' results are in. In a family the
#: correction runs over every declared arm, run or not: an arm without pairs enters as p = 1, so a later
#: arm's runs can only lower the others' Holm p, and adding arms never moves a reading already declared. Arms
#: in no family (a user's own ladder) form one family of those present.
HOLM_FAMILIES = (
    ("dreamerv3_oracle", "md", "md_literal"),  # declared before seeds 4-9 of the mech ladder ran
    # declared before any of coverage seeds 0 and 2-9 had finished (0 and 3 were training; seed 1 had
    # finished: it never left ring 1, as DreamerV3's seed 1 did)
    ("dreamerv3_coverage", "md_identity_g", "md_online_psi", "md_guarded"),
    # declared 2026-12-24, before any of its runs: a family of one, so that the placebo's reading moves no
    # other arm's Holm p; "faster" here would say the paired design credits arms with luck
    (PLACEBO_ALGO,),
)
#: Passing evaluations in a row that make a held reach (every 1k env steps: the step and the next 2k).
HELD_STREAK = 3


def run_metrics(run: RunData, prefill: int) -> dict[str, Any] | None:
    """One run's reliable reaches, return area and post-prefill hits; None without evaluation episodes."""
    evals = read_eval_episodes(run.path / "eval_episodes.jsonl")
    if evals.empty:
        return None
    row: dict[str, Any] = {"algo": run.algo, "seed": run.seed}
    for name, streak in (("reach", None), ("held", HELD_STREAK)):
        for ring in (2, 3):
            reach = reliable_reach(evals, ring, streak=streak)
            row[f"{name}{ring}"] = reach.step if reach.step is not None else reach.last_step
            row[f"{name}{ring}_censored"] = reach.censored
    row["auc"] = return_auc(evals)
    hits = post_prefill_hits(run.episodes, prefill, run.budget)
    for ring in (2, 3):
        row[f"hit{ring}_post"], row[f"hit{ring}_censored"] = int(hits[ring].value), hits[ring].censored
    row["evaluations"] = int(evals["step"].nunique())
    return row


def metric_times(frame: pd.DataFrame, metric: str) -> dict[int, Time]:
    """Seed -> time of one metric in ``ladder_runs`` rows (``reach2`` ... ``hit3``), censoring kept."""
    value, censored = (f"{metric}_post", f"{metric}_censored") if metric.startswith("hit") else (
        metric, f"{metric}_censored")
    return {int(r["seed"]): Time(float(r[value]), bool(r[censored])) for _, r in frame.iterrows()}


def ladder_tables(runs: Sequence[RunData], prefill: int, budget: int, reference: str = "dreamerv3",
                  n_boot: int = 10_000, seed: int = 0) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(per-run metrics, ladder rows) over the done runs that have evaluation episodes.

    The ladder has a row per (metric, arm) for every arm other than ``reference`` with at least one seed
    paired with it; power is for the paired t-test on log-ratios at the spread of the pairs with both times
    observed (``power.log_ratio_sd``), stated for the pairs with at least one observed time
    (``power.informative_log_ratios``; NaN under 2 exact pairs or at zero spread), as ``power.power_rows``
    defines it.
    """
    rows = [m for m in (run_metrics(run, prefill) for run in runs) if m is not None]
    per_run = pd.DataFrame(rows, columns=list(RUN_COLUMNS))
    return per_run, ladder_rows(per_run, prefill, budget, reference, n_boot=n_boot, seed=seed)


def ladder_rows(per_run: pd.DataFrame, prefill: int, budget: int, reference: str, n_boot: int = 10_000,
                seed: int = 0, verdicts: bool = True) -> pd.DataFrame:
    """The ladder rows of ``per_run`` (``ladder_runs`` rows) against ``reference``; see ``ladder_tables``.

    ``verdicts=False`` leaves ``holm_p`` and ``verdict`` as "-" (a secondary comparison, e.g. against the
    oracle arm: the declared verdict is read against DreamerV3 only).
    """
    out = []
    if per_run.empty or reference not in set(per_run["algo"]):
        return pd.DataFrame(columns=list(LADDER_COLUMNS))
    ref = per_run[per_run["algo"] == reference]
    arms = [a for a in dict.fromkeys(per_run["algo"]) if a != reference]
    results: dict[tuple[str, str], PairedResult] = {}
    for metric in TIME_METRICS:
        horizon = float(budget - (prefill if metric.startswith("hit") else 0))
        for arm in arms:
            mine = per_run[per_run["algo"] == arm]
            result = compare(metric_times(ref, metric), metric_times(mine, metric), horizon, n_boot=n_boot,
                             seed=seed)
            if not result.seeds:
                continue
            sd, informative = log_ratio_sd(result), informative_log_ratios(result).size
            power = {r["ratio"]: r for r in power_rows(sd, informative)} if (
                math.isfinite(sd) and sd > 0 and informative >= 2) else {}

            def cell(ratio: float, key: str, power: dict = power) -> Any:
                return power[ratio][key] if ratio in power else float("nan")

            if metric in PRIMARY_METRICS:
                results[(metric, arm)] = result
            out.append({"metric": metric, "arm": arm, "runs": len(mine), **paired_cells(result),
                        "sd_log_ratio": sd, "power_2x": cell(2.0, "power_t"),
                        "power_4.2x": cell(4.2, "power_t"), "seeds_80_2x": cell(2.0, "seeds_for_target"),
                        "seeds_80_4.2x": cell(4.2, "seeds_for_target")})
    for arm in arms:  # the return area: a paired difference of means (arm - reference), no censoring
        seeds, diff = area_differences(per_run, reference, arm)
        if not seeds:
            continue
        mine = per_run[per_run["algo"] == arm]
        draws = np.random.default_rng(seed).integers(0, len(diff), (n_boot, len(diff)))
        boots = diff[draws].mean(1)
        lo, hi = np.percentile(boots, [2.5, 97.5])
        out.append({"metric": "auc", "arm": arm, "runs": len(mine), "pairs": str(len(seeds)),
                    "median_ratio": f"{diff.mean():+.1f} [{lo:+.1f}, {hi:+.1f}] (mean difference)",
                    "censored": "-", "wilcoxon_p": "-", "km_median": "-", "rmst": "-",
                    "rmst_difference": "-"})
    read = _verdicts(results) if verdicts else {}
    for row in out:
        row["holm_p"], row["verdict"], row["holm_family"] = read.get((row["metric"], row["arm"]),
                                                                     ("-", "-", "-"))
    return pd.DataFrame(out, columns=list(LADDER_COLUMNS))


def area_differences(per_run: pd.DataFrame, reference: str, arm: str) -> tuple[list[int], np.ndarray]:
    """(paired seeds, arm's return area minus the reference's per seed), over the seeds both have."""
    mine = per_run[per_run["algo"] == arm].set_index("seed")["auc"]
    base = per_run[per_run["algo"] == reference].set_index("seed")["auc"]
    seeds = sorted(int(s) for s in set(mine.index) & set(base.index))
    return seeds, np.array([float(mine[s]) - float(base[s]) for s in seeds], dtype=np.float64)


def verdict(result: PairedResult, holm_p: float, alpha: float = ALPHA) -> str:
    """The declared reading of one primary row: faster, slower, undetermined, or no detectable difference.

    Faster (slower) needs Holm's p under ``alpha`` and a median ratio above (below) 1 that its bounds
    cannot move across 1: an exact or ``>=`` median above 1 (an exact or ``<=`` one below).
    """
    pairs = len(result.seeds)
    if not (math.isfinite(holm_p) and holm_p < alpha):
        return f"no detectable difference at {pairs} pairs"
    median = result.median_ratio.value
    if median.value > 1 and median.side in ("exact", "lower"):
        return "arm faster"
    if median.value < 1 and median.side in ("exact", "upper"):
        return "arm slower"
    return "undetermined (the bounds allow either side of 1)"


def holm_families(arms: Sequence[str]) -> list[tuple[list[str], tuple[str, ...]]]:
    """(the arms present, the arms the correction counts) per Holm family of ``arms``, in ``arms``' order.

    A declared family (``HOLM_FAMILIES``) with an arm present counts all its declared arms; the arms in no
    declared family make one family of themselves.
    """
    out = []
    for family in HOLM_FAMILIES:
        present = [a for a in arms if a in family]
        if present:
            out.append((present, family))
    rest = [a for a in arms if not any(a in family for family in HOLM_FAMILIES)]
    return [*out, (rest, tuple(rest))] if rest else out


def _verdicts(results: dict[tuple[str, str], PairedResult]) -> dict[tuple[str, str], tuple[str, str, str]]:
    """(metric, arm) -> (Holm p within the arm's family, verdict, the family), for the primary metrics."""
    out = {}
    for metric in PRIMARY_METRICS:
        arms = [arm for m, arm in results if m == metric]
        for present, counted in holm_families(arms):
            unrun = [math.nan] * (len(counted) - len(present))  # declared arms without pairs: p = 1
            p = [results[(metric, a)].wilcoxon_p for a in present] + unrun
            adjusted = holm_adjust(np.array(p))[:len(present)]
            name = f"{len(counted)} arm{'s' if len(counted) > 1 else ''}: " + ", ".join(counted)
            for arm, q in zip(present, adjusted, strict=True):
                out[(metric, arm)] = (format_p(float(q)), verdict(results[(metric, arm)], float(q)), name)
    return out


_METRIC_NAMES = {"reach2": "reliable reach, ring 2", "reach3": "reliable reach, ring 3",
                 "held2": f"held reach, ring 2 (secondary: {HELD_STREAK} passing evaluations in a row)",
                 "held3": f"held reach, ring 3 (secondary: {HELD_STREAK} passing evaluations in a row)",
                 "hit2": "first hit of ring 2 after the prefill (training)",
                 "hit3": "first hit of ring 3 after the prefill (training)", "auc": "evaluation-return area"}


def without_note(cell: Any) -> str:
    """A ladder.csv text cell without its trailing note: "0.06 (exact, 5 pairs)" -> "0.06"."""
    return str(cell).split(" (")[0]


def point_of(cell: Any) -> str:
    """The point part of a ladder.csv text cell, before its interval and note: "1.2x [0.9x, 2x]" -> "1.2x"."""
    return without_note(str(cell).split(" [")[0])


def _families_text(table: pd.DataFrame) -> str:
    """The Holm families of a ladder table's primary rows, as "3 arms: a, b, c; 4 arms: ..."."""
    families = [f for f in dict.fromkeys(table["holm_family"]) if f != "-"]
    return "; ".join(families) if families else "none"


def _num(value: Any, digits: int = 2) -> str:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return str(value)
    return "n/a" if not math.isfinite(v) else f"{v:.{digits}f}"


def _reach_cell(row: Any, metric: str) -> str:
    steps = format_steps(Bounded(float(row[metric])))
    return f"> {steps}" if bool(row[f"{metric}_censored"]) else steps


def per_seed_markdown(per_run: pd.DataFrame, reference: str) -> list[str]:
    """A row per seed, a column per arm (``reference`` first): reliable and held reach, the return area.

    A censored reach reads "> 30k" (not sustained, or not held, by the last evaluation); "-": no run.
    """
    if per_run.empty:
        return []
    algos = list(dict.fromkeys(per_run["algo"]))
    arms = [reference, *[a for a in algos if a != reference]] if reference in algos else algos
    index = {(r["algo"], int(r["seed"])): r for r in per_run.to_dict("records")}
    lines = ["### per seed", "",
             "Reliable reach of ring 2 / ring 3; held reach of ring 2 / ring 3; the evaluation-return area "
             "(the mean evaluation return over the run). \"> 30k\": not reached by that definition within "
             "the budget.", "",
             "| seed | " + " | ".join(f"`{a}`" for a in arms) + " |", "|---|" + "---|" * len(arms)]
    for seed in sorted({int(s) for s in per_run["seed"]}):
        cells = []
        for arm in arms:
            r = index.get((arm, seed))
            cells.append("-" if r is None else (
                f"{_reach_cell(r, 'reach2')} / {_reach_cell(r, 'reach3')}; held {_reach_cell(r, 'held2')} / "
                f"{_reach_cell(r, 'held3')}; area {float(r['auc']):.1f}"))
        lines.append(f"| {seed} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def ladder_markdown(per_run: pd.DataFrame, table: pd.DataFrame, reference: str, budget: int,
                    prefill: int) -> list[str]:
    """The ladder as markdown lines: per metric, each arm's paired ratio to ``reference`` and power."""
    if table.empty:
        return []
    lines = ["## The oracle ladder (paired by seed)", "",
             f"Each arm against `{reference}` on the seeds both have: median over seeds of "
             f"t_{reference} / t_arm (> 1: the arm is faster) with a 95% bootstrap interval that keeps pairs "
             "together, the two-sided Wilcoxon signed-rank p, censoring (a censored time is a bound; >= / <= "
             "mark the cells a censored pair can move), Kaplan-Meier medians and restricted mean times up to "
             f"the budget ({budget:,} env steps; first hits: {budget - prefill:,} after the {prefill:,}-step "
             "prefill). Power: a paired t-test on the log-ratios, for the pairs with an observed time, at "
             "the sd of the pairs with both times observed (n/a under two: bounds at the budget are not "
             "values).", "",
             "The verdict (declared 2026-12-21, before seeds 4-9 of the mech ladder): reliable reach of "
             "ring 2 and, separately, ring 3 are the primary metrics; in each, Holm's correction runs over "
             "the arms of one family (" + _families_text(table) + "; a declared family counts its arms not "
             f"yet run as p = 1), and an arm is *faster* (*slower*) when its Holm p is under {ALPHA} and "
             "its median "
             "ratio is above (below) 1 in a way its bounds cannot move across 1. Otherwise there is no "
             "detectable difference at that many pairs. Held reach, first hits and the return area are "
             "secondary: reported, not corrected, not a verdict.", ""]
    for metric in (*TIME_METRICS, "auc"):
        rows = table[table["metric"] == metric]
        if rows.empty:
            continue
        lines += [f"### {_METRIC_NAMES[metric]}", ""]
        if metric == "auc":
            lines += ["| arm | pairs | arm - reference: mean [95% CI] |", "|---|---|---|"]
            lines += [f"| {r.arm} | {r.pairs} | {r.median_ratio} |" for r in rows.itertuples()]
        else:
            primary = metric in PRIMARY_METRICS
            extra = " Holm p | verdict |" if primary else ""
            lines += ["| arm | pairs | censored | median ratio [95% CI] | Wilcoxon p |" + extra
                      + " KM median | restricted mean | restricted difference | power 2x / 4.2x | "
                      "seeds for 80%: 2x / 4.2x |",
                      "|---|---|---|---|---|" + "---|---|" * primary + "---|---|---|---|---|"]
            for r in table[table["metric"] == metric].to_dict("records"):
                power = f"{_num(r['power_2x'])} / {_num(r['power_4.2x'])}"
                need = f"{_num(r['seeds_80_2x'], 0)} / {_num(r['seeds_80_4.2x'], 0)}"
                cells = f" {r['holm_p']} | {r['verdict']} |" if primary else ""
                lines.append(f"| {r['arm']} | {r['pairs']} | {r['censored']} | {r['median_ratio']} | "
                             f"{r['wilcoxon_p']} |{cells} {r['km_median']} | {r['rmst']} | "
                             f"{r['rmst_difference']} | {power} | {need} |")
        lines.append("")
    lines += per_seed_markdown(per_run, reference)
    lines += ["Figures: `ladder.png` (each pair's ratio t_reference / t_arm per seed on a log scale, "
              "censored pairs as the bounds they are, and each seed's return-area difference), "
              "`evaluation.png` (the evaluation curves these metrics read: mean return and the fraction of "
              "fixed starts reaching rings 2 and 3, against the 80% threshold).", ""]
    return lines



def headline_markdown(tables: Sequence[tuple[str, pd.DataFrame]], reference: str) -> list[str]:
    """The ladder's result in one table, a row per (level, arm): the primary verdicts first, then the rest.

    ``tables`` holds (level, ladder.csv frame) pairs; levels without a ladder are skipped, and nothing is
    written when none has one (the ``cpu`` budget, whose runs have no fixed-start evaluations).
    """
    tables = [(level, table) for level, table in tables if not table.empty]
    if not tables:
        return []
    lines = [f"| difficulty | arm | pairs | reliable reach ring 2: t_{reference} / t_arm [95% CI] | Holm p "
             "| verdict | reliable reach ring 3 [95% CI] | Holm p | verdict | held reach ring 2 / ring 3, "
             "Wilcoxon p (secondary) | return area, arm - reference [95% CI] (secondary) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for level, table in tables:
        for arm in dict.fromkeys(table["arm"]):
            mine = table[table["arm"] == arm].set_index("metric")

            def cell(metric: str, column: str, mine: pd.DataFrame = mine) -> str:
                return str(mine.loc[metric, column]) if metric in mine.index else "-"

            primary = [cell(m, c) for m in PRIMARY_METRICS for c in ("median_ratio", "holm_p", "verdict")]
            held = (" / ".join(point_of(cell(m, "median_ratio")) for m in ("held2", "held3")) + ", p "
                    + " / ".join(without_note(cell(m, "wilcoxon_p")) for m in ("held2", "held3")))
            lines.append(f"| {level} | {arm} | {mine.iloc[0]['pairs']} | " + " | ".join(primary)
                         + f" | {held} | {without_note(cell('auc', 'median_ratio'))} |")
    return [*lines, ""]


class SecondaryComparison(NamedTuple):
    """Each other arm paired with ``arm`` (uncorrected, no verdict), written to ``file``."""

    file: str
    arm: str
    name: str  # the section's title: "Against <name>"
    role: str  # what ``arm`` stands for in the ladder
    reading: str  # what a ratio > 1 / < 1 says of the other arm


#: The secondary comparisons, in the order summary.md shows them.
SECONDARY_COMPARISONS = (
    SecondaryComparison("ladder_oracle.csv", ORACLE_ALGO, "oracle starts", "the upper bound",
                        "faster than oracle starts; < 1: it falls short of them"),
    SecondaryComparison("ladder_coverage.csv", COVERAGE_ALGO, "coverage starts", "coverage without targeting",
                        "faster than coverage starts: targeting adds to coverage; < 1: it does worse"),
    SecondaryComparison("ladder_identity.csv", IDENTITY_ALGO, "an identity generator",
                        "re-drawn z at MD's scored starts", "faster than re-drawing z: the learned jump adds "
                        "to MD's scoring; < 1: it does worse"),
    SecondaryComparison("ladder_placebo.csv", PLACEBO_ALGO, "the placebo",
                        "MD's learners, no generated starts", "faster than DreamerV3 on MD's random stream: "
                        "more than luck; < 1: it does worse"),
)

#: Every ladder table a level with fixed-start evaluations writes (the mech budget), header only when empty.
LADDER_FILES = ("ladder_runs.csv", "ladder.csv", *(c.file for c in SECONDARY_COMPARISONS), "ladder_power.csv")


def secondary_markdown(table: pd.DataFrame, comparison: SecondaryComparison) -> list[str]:
    """Each arm of ``table`` against ``comparison.arm``, a ladder arm itself: reach and return area."""
    other, name, role, reading = comparison.arm, comparison.name, comparison.role, comparison.reading
    if table.empty:
        return []
    lines = [f"## Against {name} (`{other}`, {role}; secondary)", "",
             f"Each arm other than DreamerV3 against `{other}` on the seeds both have, as in the ladder: "
             f"t_{other} / t_arm (> 1: the arm is {reading}), the arm's return area minus `{other}`'s, "
             "uncorrected Wilcoxon p. No verdict is read here (docs/study.md).", "",
             "| arm | pairs | reliable reach ring 2: ratio [95% CI], p | ring 3: ratio [95% CI], p | "
             f"return area, arm - {other} [95% CI] |", "|---|---|---|---|---|"]
    for arm in dict.fromkeys(table["arm"]):
        mine = table[table["arm"] == arm].set_index("metric")
        cells = []
        for metric in PRIMARY_METRICS:
            if metric in mine.index:
                r = mine.loc[metric]
                cells.append(f"{r['median_ratio']}, p {without_note(r['wilcoxon_p'])}")
            else:
                cells.append("-")
        area = without_note(mine.loc["auc", "median_ratio"]) if "auc" in mine.index else "-"
        pairs = mine.iloc[0]["pairs"]
        lines.append(f"| {arm} | {pairs} | {cells[0]} | {cells[1]} | {area} |")
    return [*lines, ""]
