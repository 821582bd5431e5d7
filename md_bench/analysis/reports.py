"""The two commands' work: load SOURCE, build tables or figures, write them to --out, print a summary."""

from __future__ import annotations

import argparse
import csv
import io
from pathlib import Path

import numpy as np

from md_bench.analysis.aggregates import (
    METRICS,
    improvement_pairs,
    interval_estimates,
    performance_profiles,
    probability_of_improvement,
    read_norm_table,
    score_matrices,
)
from md_bench.analysis.claims import check_claims, format_claims
from md_bench.analysis.outputs import write_atomic
from md_bench.analysis.paper import PERCENTS, load_paper_tables, marker_mismatches
from md_bench.analysis.render import SUFFIX, render, to_markdown
from md_bench.analysis.sources import PAPER, load_curves, source_kind
from md_bench.analysis.speedup import speedup_table
from md_bench.analysis.stats import ThresholdSpec
from md_bench.analysis.tables import Table, mark_table, performance_table, reference_maxima, threshold_tables
from md_bench.errors import UserError

__all__ = ["plots_report", "tables_report"]

_MARK_RULE = (
    "Marks: bold = best, underline = second best, on the values as printed; ties share a mark "
    "(competition ranking 1, 1, 3); N/A is never marked."
)


def _csv_text(header: list[str], rows: list[list[object]]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    return buf.getvalue()


def _paper_tables(args: argparse.Namespace) -> tuple[Table, list[Table], dict[str, float], list[str], dict]:
    if args.reference != "dreamerv3":
        raise UserError(
            "paper: the paper's thresholds are relative to DreamerV3; --reference must be dreamerv3"
        )
    unknown = [p for p in args.thresholds if p not in PERCENTS]
    if unknown:
        raise UserError(
            f"paper: the paper has threshold tables for {', '.join(map(str, PERCENTS))}% only, "
            f"not {', '.join(f'{p:g}' for p in unknown)}"
        )
    paper = load_paper_tables(args.paper_dir)
    chosen = [paper.thresholds[int(p)] for p in args.thresholds]
    mismatches = [m for t in [paper.performance, *chosen] for m in marker_mismatches(t)]
    steps = [c.value for t in paper.thresholds.values() for c in t.cells.values() if c.ok]
    budget_k = args.budget / 1000.0 if args.budget else max(steps)
    lines = [m.line() for m in mismatches]
    notes = [
        "Source: the paper's reported numbers (results/paper/); the options for curves do not apply.",
        _MARK_RULE + f" {len(mismatches)} of the paper's marks differ (marker_mismatches.txt).",
    ]
    extra = {
        "mismatches": lines,
        "printed_avg": {m: c.value for m, c in paper.performance.summary[0][1].items()},
        "budget_k": budget_k,
    }
    return (
        mark_table(paper.performance),
        [mark_table(t) for t in chosen],
        {t: budget_k for t in paper.performance.tasks},
        notes,
        extra,
    )


def tables_report(args: argparse.Namespace) -> int:
    """`md-bench tables`: performance, threshold and speedup tables (and `--claims`)."""
    kind = source_kind(args.source)
    if kind == PAPER:
        perf, thresholds, budgets, notes, extra = _paper_tables(args)
        ref_max: dict[str, float] = {}
    else:
        spec = ThresholdSpec(
            reference=args.reference,
            ref_max=args.ref_max,
            hit=args.hit,
            smooth=args.smooth,
            grid_step=args.grid_step,
        )
        src = load_curves(args.source, args.include_partial, args.curve)
        perf = performance_table(src.curves, args.final_window, args.ddof)
        thresholds, ref_max = threshold_tables(src.curves, spec, tuple(args.thresholds))
        budgets = {t: (args.budget or b) / 1000.0 for t, b in src.budgets.items()}
        notes = src.notes + [_MARK_RULE]
        extra = {"mismatches": [], "printed_avg": None, "budget_k": max(budgets.values())}
    speedups = [speedup_table(t, args.reference, args.na, budgets) for t in thresholds]
    out: Path = args.out
    written = []
    for table in [perf, *thresholds, *speedups]:
        table.footer += notes
        written.append(write_atomic(out / f"{table.key}{SUFFIX[args.format]}", render(table, args.format)))
        print(to_markdown(table))
    if ref_max:
        rows = [[t, f"{m:.6g}"] for t, m in ref_max.items()]
        written.append(
            write_atomic(out / "reference_max.csv", _csv_text(["task", f"{args.reference}_max"], rows))
        )
    if extra["mismatches"]:
        text = "Paper marks that do not follow from its numbers:\n" + "\n".join(extra["mismatches"]) + "\n"
        written.append(write_atomic(out / "marker_mismatches.txt", text))
        print(text)
    if args.claims:
        thr90 = next((t for t in thresholds if t.key == "threshold_90"), None)
        if thr90 is None:
            raise UserError("--claims needs the 90% table: include 90 in --thresholds")
        text = format_claims(
            check_claims(perf, thr90, args.reference, extra["budget_k"], extra["printed_avg"])
        )
        written.append(write_atomic(out / "claims.txt", text))
        print(text)
    print(f"wrote {len(written)} files to {out}: {', '.join(p.name for p in written)}")
    return 0


def _aggregate_rows(points: dict, intervals: dict) -> list[list[object]]:
    return [
        [m, name, f"{points[m][j]:.4f}", f"{intervals[m][0, j]:.4f}", f"{intervals[m][1, j]:.4f}"]
        for m in points
        for j, name in enumerate(METRICS)
    ]


def plots_report(args: argparse.Namespace) -> int:
    """`md-bench plots`: learning curves, aggregates, performance profiles, probability of improvement."""
    from md_bench.analysis.plotting import (
        plot_aggregates,
        plot_improvement,
        plot_learning_curves,
        plot_profiles,
        save_figure,
    )

    if args.reps < 1:
        raise UserError(f"--reps must be >= 1, got {args.reps}")
    src = load_curves(args.source, args.include_partial, args.curve)
    spec = ThresholdSpec(
        reference=args.reference, ref_max=args.ref_max, smooth=args.smooth, grid_step=args.grid_step
    )
    if args.norm_table:
        minmax, ref_max = read_norm_table(args.norm_table), None
        xlabel = f"Min-max normalised score ({args.norm_table.name})"
    else:
        if args.reference not in set(src.curves["algo"]):
            raise UserError(
                f"reference method {args.reference!r} is not in {args.source}; choose one with "
                "--reference or give --norm-table"
            )
        minmax, ref_max = None, reference_maxima(src.curves, spec)
        xlabel = f"Score / {args.reference}'s maximum return per task"
    out: Path = args.out
    written = save_figure(
        plot_learning_curves(src.curves, spec.grid_step, spec.smooth, args.band, args.reps, args.seed),
        out,
        "curves",
    )
    matrices, tasks, agg_notes = score_matrices(src.curves, args.final_window, ref_max, minmax)
    points, intervals = interval_estimates(matrices, args.reps, args.seed)
    written += save_figure(plot_aggregates(points, intervals, xlabel), out, "aggregates")
    top = max(float(np.max(s)) for s in matrices.values())
    taus = np.linspace(0.0, max(1.0, top) * 1.02, 103)
    profiles, profile_cis = performance_profiles(matrices, taus, args.reps, args.seed)
    written += save_figure(plot_profiles(taus, profiles, profile_cis, xlabel), out, "profiles")
    written.append(
        write_atomic(
            out / "aggregates.csv",
            _csv_text(["method", "metric", "point", "ci_low", "ci_high"], _aggregate_rows(points, intervals)),
        )
    )
    written.append(
        write_atomic(
            out / "profiles.csv",
            _csv_text(
                ["method", "tau", "fraction", "ci_low", "ci_high"],
                [
                    [
                        m,
                        f"{tau:.4f}",
                        f"{profiles[m][i]:.4f}",
                        f"{profile_cis[m][0, i]:.4f}",
                        f"{profile_cis[m][1, i]:.4f}",
                    ]
                    for m in profiles
                    for i, tau in enumerate(taus)
                ],
            ),
        )
    )
    lines = [
        f"Aggregates over {len(tasks)} tasks ({xlabel}; final return over the last "
        f"{args.final_window:.0%} of steps; 95% stratified bootstrap CIs, {args.reps} resamples, seed "
        f"{args.seed}):",
        "",
        "| Method | " + " | ".join(METRICS) + " |",
        "|---|" + "---:|" * len(METRICS),
    ]
    for m in points:
        lines.append(
            f"| {m} | "
            + " | ".join(
                f"{points[m][j]:.3f} [{intervals[m][0, j]:.3f}, {intervals[m][1, j]:.3f}]"
                for j in range(len(METRICS))
            )
            + " |"
        )
    pairs = improvement_pairs(list(matrices))
    if pairs:
        poi, poi_ci = probability_of_improvement(matrices, pairs, args.reps, args.seed)
        written += save_figure(plot_improvement(poi, poi_ci), out, "improvement")
        rows = [
            [
                *k.split(","),
                f"{float(np.ravel(poi[k])[0]):.4f}",
                f"{np.ravel(poi_ci[k])[0]:.4f}",
                f"{np.ravel(poi_ci[k])[1]:.4f}",
            ]
            for k in poi
        ]
        written.append(
            write_atomic(out / "improvement.csv", _csv_text(["x", "y", "p", "ci_low", "ci_high"], rows))
        )
        lines += ["", "Probability of improvement P(X > Y):"] + [
            f"- {x} > {y}: {p} [{lo}, {hi}]" for x, y, p, lo, hi in rows
        ]
    else:
        lines += ["", "No probability of improvement: it needs an MD variant (md_*) and another method."]
    print("\n".join(src.notes + agg_notes + [""] + lines))
    print(f"wrote {len(written)} files to {out}: {', '.join(p.name for p in written)}")
    return 0
