"""The two commands' work: load the SOURCEs, build tables or figures, write them to --out, print a summary."""

from __future__ import annotations

import argparse
import csv
import io
from dataclasses import replace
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
from md_bench.analysis.claims import check_claims, format_claims, paper_findings
from md_bench.analysis.curves import COLUMNS
from md_bench.analysis.labels import Names, is_dmc, order_methods
from md_bench.analysis.outputs import write_atomic
from md_bench.analysis.paper import (
    PAPER_BUDGET_K,
    PERCENTS,
    PaperTables,
    load_paper_tables,
    marker_mismatches,
)
from md_bench.analysis.render import SUFFIX, render, to_markdown
from md_bench.analysis.sources import DEFAULT_BIN, SourceSet, load_sources, parse_tasks, resolve_method
from md_bench.analysis.speedup import speedup_table
from md_bench.analysis.stats import BEST, ThresholdSpec, small_n_note
from md_bench.analysis.tables import (
    Table,
    mark_table,
    merge_tables,
    performance_table,
    reference_maxima,
    rename_methods,
    return_at_hits_tables,
    return_at_tables,
    threshold_tables,
)
from md_bench.errors import UserError

__all__ = ["plots_report", "tables_report"]

_MARK_RULE = (
    "Marks: bold = best, underline = second best, on the values as printed; ties share a mark "
    "(competition ranking 1, 1, 3); N/A is never marked."
)
PRINTED_AVG = "AVG. Score (paper, as printed)"


def _csv_text(header: list[str], rows: list[list[object]]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    return buf.getvalue()


def _out_dir(path: Path) -> Path:
    """--out must be a directory (made if missing), not an existing file."""
    if path.exists() and not path.is_dir():
        raise UserError(f"{path}: --out is an existing file; give a directory (it is created if missing)")
    return path


def _sources(args: argparse.Namespace) -> SourceSet:
    return load_sources(
        list(args.source) or ["results/runs"],
        args.label or [],
        args.include_partial,
        args.curve,
        DEFAULT_BIN if args.bin is None else args.bin,
        None if args.tasks is None else parse_tasks(args.tasks),
        args.max_steps,
    )


def _reference(args: argparse.Namespace, src: SourceSet) -> str:
    """--reference as a method id.

    By default dreamerv3, preferring one with curves: beside `paper`, a `--label N:dreamerv3=NEW` of a curve
    SOURCE (the published DreamerV3, say) is the reference.
    """
    if args.reference is not None:
        return resolve_method(args.reference, src.methods(), src.names)
    with_curves = set() if src.curves is None else set(src.curves["algo"])
    renamed = [lab.new for lab in args.label or [] if lab.source is not None and lab.old == "dreamerv3"]
    if "dreamerv3" not in with_curves and len([r for r in renamed if r in with_curves]) == 1:
        return next(r for r in renamed if r in with_curves)
    if "dreamerv3" not in src.origin and len(renamed) == 1:
        return renamed[0]
    if "dreamerv3" not in src.origin:
        raise UserError(
            f"no dreamerv3 among the methods ({', '.join(src.methods())}) to define the thresholds and the "
            "normalised scores; give --reference METHOD, or add DreamerV3 curves as another SOURCE "
            "(results/published/dmc_vision-dreamerv3.json.gz)"
        )
    return "dreamerv3"


def _max_of(args: argparse.Namespace, src: SourceSet) -> tuple[str | None, float | None]:
    """--max-of as (method id or BEST, None), (None, a fixed score), or (None, None) = the reference's."""
    if args.max_of is None:
        return None, None
    if src.has_paper:
        raise UserError(
            "--max-of: the paper's thresholds are relative to its DreamerV3 and cannot be changed; "
            "leave out --max-of or the paper SOURCE"
        )
    text = str(args.max_of).strip()
    if text.lower() == BEST:
        return BEST, None
    try:
        score = float(text)
    except ValueError:
        return resolve_method(text, src.methods(), src.names, "--max-of"), None
    if not (np.isfinite(score) and score > 0):
        raise UserError(f"--max-of SCORE must be a finite number > 0, got {text!r}")
    return None, score


def _base_column(spec: ThresholdSpec) -> str:
    """reference_max.csv's value column: `<method>_max`, `best_max` or `score`."""
    if spec.score is not None:
        return "score"
    return f"{spec.base}_max"


def _paper(args: argparse.Namespace, src: SourceSet) -> tuple[PaperTables, list[str]]:
    """The paper's tables with `--label N:...` renames and display names, and the mismatched marks."""
    unknown = [p for p in args.thresholds if p not in PERCENTS]
    if unknown:
        raise UserError(
            f"paper: the paper has threshold tables for {', '.join(map(str, PERCENTS))}% only, "
            f"not {', '.join(f'{p:g}' for p in unknown)}"
        )
    paper = load_paper_tables(args.paper_dir)
    chosen = [paper.thresholds[int(p)] for p in args.thresholds]
    mismatches = [m.line() for t in [paper.performance, *chosen] for m in marker_mismatches(t)]
    renamed = PaperTables(
        performance=rename_methods(paper.performance, src.paper_renames, src.names),
        thresholds={p: rename_methods(t, src.paper_renames, src.names) for p, t in paper.thresholds.items()},
    )
    return renamed, mismatches


def tables_report(args: argparse.Namespace) -> int:
    """`md-bench tables`: performance, threshold and speedup tables (and `--claims`, `--export`)."""
    out = _out_dir(args.out)
    if args.export and args.export.is_dir():
        raise UserError(f"{args.export}: --export is a directory; give a file name such as merged.csv")
    src = _sources(args)
    names = src.names
    reference = _reference(args, src)
    max_of, score = _max_of(args, src)
    notes = list(src.notes)
    mismatches: list[str] = []
    paper = None
    budget = (args.budget / 1000.0) if args.budget else None
    if src.has_paper:
        paper, mismatches = _paper(args, src)
        if src.curves is None and reference != src.paper_renames.get("dreamerv3", "dreamerv3"):
            raise UserError(
                "paper: the paper's thresholds are relative to DreamerV3; --reference must be dreamerv3"
            )
        notes.append(_MARK_RULE + f" {len(mismatches)} of the paper's marks differ (marker_mismatches.txt).")
    else:
        notes.append(_MARK_RULE)
    ref_max: dict[str, float] = {}
    budgets_k: dict[str, float] = {}
    perf_parts: list[Table] = []
    thr_parts: list[list[Table]] = []
    if src.curves is not None:
        if reference not in set(src.curves["algo"]):
            raise UserError(
                f"--reference {reference!r} comes from {src.origin[reference]}, which has no learning "
                "curves: the thresholds of the curves need its maximum return; choose a method with curves "
                "(e.g. add results/published/dmc_vision-dreamerv3.json.gz)"
            )
        spec = ThresholdSpec(
            reference=reference,
            max_of=max_of,
            score=score,
            ref_max=args.ref_max,
            hit=args.hit,
            smooth=args.smooth,
            grid_step=args.grid_step,
            reps=args.reps,
            seed=args.seed,
        )
        perf_parts.append(performance_table(src.curves, args.final_window, args.ddof, names))
        thresholds, ref_max = threshold_tables(src.curves, spec, tuple(args.thresholds), names)
        thr_parts.append(thresholds)
        budgets_k = {t: budget or b / 1000.0 for t, b in src.budgets.items()}
    if paper is not None:
        perf = paper.performance
        if src.curves is not None:  # beside curves, the printed average is one labelled row among others
            perf = replace(perf, summary=[(PRINTED_AVG, perf.summary[0][1])])
        perf_parts.append(mark_table(perf))
        thr_parts.append([mark_table(paper.thresholds[int(p)]) for p in args.thresholds])
        budgets_k = {t: max(budgets_k.get(t, 0.0), budget or PAPER_BUDGET_K) for t in paper.performance.tasks}
    if len(perf_parts) == 1:
        perf, thresholds = perf_parts[0], thr_parts[0]
    else:
        both = "Columns from curves beside the paper's printed columns; marks over all of them."

        def footer(parts: list[Table]) -> list[str]:  # each part's notes, less its own average rule
            return [line for part in parts for line in part.footer if not line.startswith("AVG.")] + [both]

        perf = merge_tables(perf_parts, footer(perf_parts))
        perf.footer.append(f"{PRINTED_AVG} = the paper's printed row, which is not the mean of its rows.")
        thresholds = [
            merge_tables(list(parts), footer(list(parts))) for parts in zip(*thr_parts, strict=True)
        ]
    returns_at: list[Table] = []
    if args.at:
        if src.curves is None:
            raise UserError("--at reads learning curves: give a results directory, CSV or scores file "
                            "(the paper's tables have no curves)")
        returns_at = return_at_tables(src.curves, tuple(args.at), spec, names)
    if args.at_hits:
        if src.curves is None:
            raise UserError("--at-hits reads learning curves: give a results directory, CSV or scores file "
                            "(the paper's tables have no curves)")
        of = resolve_method(args.at_hits, src.methods(), names, "--at-hits")
        returns_at += return_at_hits_tables(src.curves, thresholds, of, spec, names)
    speedups = [speedup_table(t, reference, args.na, budgets_k) for t in thresholds if len(t.methods) > 1]
    if not speedups:
        notes.append(f"No speedup tables: {names(reference)} is the only method.")
    written = []
    for table in [perf, *thresholds, *speedups, *returns_at]:
        table.footer += notes
        written.append(write_atomic(out / f"{table.key}{SUFFIX[args.format]}", render(table, args.format)))
        print(to_markdown(table))
    if ref_max:
        rows = [[t, f"{m:.6g}"] for t, m in ref_max.items()]
        written.append(write_atomic(out / "reference_max.csv", _csv_text(["task", _base_column(spec)], rows)))
    if mismatches:
        text = "Paper marks that do not follow from its numbers:\n" + "\n".join(mismatches) + "\n"
        written.append(write_atomic(out / "marker_mismatches.txt", text))
        print(text)
    if args.claims:
        written.append(_claims(args, out, paper, perf, thresholds, reference, budgets_k))
    if args.export:
        written.append(_export(args.export, src))
    print(
        f"wrote {len(written)} files to {out}: "
        + ", ".join(p.name if p.parent == out else str(p) for p in written)
    )
    return 0


def _claims(
    args,
    out: Path,
    paper: PaperTables | None,
    perf: Table,
    thresholds: list[Table],
    reference: str,
    budgets_k: dict[str, float],
) -> Path:
    """claims.txt: the claims on the paper's own tables when `paper` is a source, else on the curves."""
    if 90 not in args.thresholds:
        raise UserError("--claims needs the 90% table: include 90 in --thresholds")
    if paper is not None:
        printed = {m: c.value for m, c in paper.performance.summary[0][1].items()}
        budget = args.budget / 1000.0 if args.budget else PAPER_BUDGET_K
        checks = check_claims(paper.performance, paper.thresholds[90], "dreamerv3", budget, printed)
        findings = paper_findings(paper.performance, paper.thresholds, printed, budget)
    else:
        thr90 = next(t for t in thresholds if t.key == "threshold_90")
        checks = check_claims(perf, thr90, reference, max(budgets_k.values()), None)
        findings = None
    text = format_claims(checks, findings)
    print(text)
    return write_atomic(out / "claims.txt", text)


def _export(path: Path, src: SourceSet) -> Path:
    """--export: the merged tidy curves, as analysed (binned, partial seeds left out, renamed)."""
    if src.curves is None:
        raise UserError("--export writes learning curves, and paper has none; give a curve SOURCE too")
    data = src.curves[list(COLUMNS)]
    return write_atomic(path, data.to_csv(index=False, float_format="%.6g"))


def _aggregate_rows(points: dict, intervals: dict) -> list[list[object]]:
    return [
        [m, name, f"{points[m][j]:.4f}", f"{intervals[m][0, j]:.4f}", f"{intervals[m][1, j]:.4f}"]
        for m in points
        for j, name in enumerate(METRICS)
    ]


def _legend_names(src: SourceSet) -> Names:
    """Display names with their seed counts (`8-10 seeds` where they vary by task), for every legend."""
    assert src.curves is not None
    seeds = src.curves.groupby(["algo", "task"])["seed"].nunique().groupby(level="algo").agg(["min", "max"])
    out = {}
    for m in src.curves["algo"].unique():
        lo, hi = int(seeds.loc[m, "min"]), int(seeds.loc[m, "max"])
        count = f"{lo}" if lo == hi else f"{lo}-{hi}"
        out[str(m)] = f"{src.names(m)} ({count} seed{'s' if hi > 1 else ''})"
    return Names(out)


def _normalisers(
    curves, spec: ThresholdSpec, has_base: bool, names: Names, norm_table: Path | None
) -> tuple[dict[str, tuple[float, float]], str]:
    """(task -> (min, max)) of the aggregates and the axis label: --norm-table, DMC / 1000, else M_task."""
    if norm_table:
        return read_norm_table(norm_table), f"min-max normalised final return ({norm_table.name})"
    tasks = sorted(set(curves["task"]))
    scale = {t: (0.0, 1000.0) for t in tasks if is_dmc(t)}
    others = [t for t in tasks if not is_dmc(t)]
    if others and not has_base:
        option = spec.base_option
        raise UserError(
            f"{option} method {names(spec.base)!r} has no learning curves to normalise the non-DMC tasks "
            f"({', '.join(others)}); choose one with {option} or give --norm-table"
        )
    if others:
        maxima = reference_maxima(curves[curves["task"].isin(others)], spec)
        scale.update({t: (0.0, m) for t, m in maxima.items() if m > 0})
    if not others:
        return scale, "final return / 1000 (the DMC maximum)"
    of = spec.of_text(names)
    if len(others) == len(tasks):
        return scale, f"final return / {of}"
    return scale, f"final return / 1000 on DMC tasks, / {of} on the others"


def plots_report(args: argparse.Namespace) -> int:
    """`md-bench plots`: learning curves, aggregates, performance profiles, probability of improvement."""
    from md_bench.analysis.palette import method_colours
    from md_bench.analysis.plotting import (
        PAPER_WIDTH,
        plot_aggregates,
        plot_improvement,
        plot_learning_curves,
        plot_profiles,
        save_figure,
    )

    if args.reps < 1:
        raise UserError(f"--reps must be >= 1, got {args.reps}")
    out = _out_dir(args.out)
    src = _sources(args)
    if src.curves is None:
        raise UserError(
            "paper: the paper ships tables, not learning curves; give a results directory, "
            "a .csv or a .json/.json.gz scores file"
        )
    names = src.names
    notes = list(src.notes)
    if src.has_paper:
        notes.append("paper: tables only, so it is not in the figures.")
    curves = src.curves
    max_of, score = _max_of(args, src)
    try:
        reference = _reference(args, src)
    except UserError:  # no dreamerv3: fine where nothing needs a reference
        if args.reference is not None or (max_of is None and score is None and not args.norm_table
                                           and not all(is_dmc(t) for t in set(curves["task"]))):
            raise
        reference = None
    spec = ThresholdSpec(
        reference=reference or "",
        max_of=max_of,
        score=score,
        ref_max=args.ref_max,
        smooth=args.smooth,
        grid_step=args.grid_step,
    )
    has_base = spec.symmetric or spec.base in set(curves["algo"])
    if spec.base and not spec.symmetric and not has_base and max_of is not None:
        raise UserError(
            f"--max-of method {names(spec.base)!r} has no learning curves; choose one with --max-of"
        )
    minmax, xlabel = _normalisers(curves, spec, has_base, names, args.norm_table)
    ref_max = reference_maxima(curves, spec) if has_base and args.threshold else {}
    level = args.threshold / 100.0 if args.threshold and ref_max else None
    if args.threshold and not ref_max:
        notes.append(
            "No threshold line: no method to take it from (give --reference, or --max-of best|SCORE)."
        )
    width, height = args.figsize or (PAPER_WIDTH, None)
    methods = order_methods(list(curves["algo"].unique()))
    colours = method_colours(methods)
    legend_names = _legend_names(src)
    look = {"colours": colours, "width": width, "height": height}
    written = save_figure(
        plot_learning_curves(
            curves,
            spec.grid_step,
            spec.smooth,
            args.band,
            args.reps,
            args.seed,
            names=legend_names,
            thresholds={t: level * m for t, m in ref_max.items()} if level else None,
            threshold_label=f"{args.threshold:g}% of {spec.of_text(names)}" if level else "",
            columns=args.columns,
            ylim=args.ylim,
            shift={m: w / 2 for m, w in src.binned.items()},
            **look,
        ),
        out,
        "curves",
    )
    matrices, tasks, agg_notes = score_matrices(curves, args.final_window, None, minmax, names)
    points, intervals = interval_estimates(matrices, args.reps, args.seed)
    written += save_figure(
        plot_aggregates(points, intervals, xlabel, legend_names, **look), out, "aggregates"
    )
    top = max(float(np.max(s)) for s in matrices.values())
    taus = np.linspace(0.0, max(1.0, top) * 1.02, 103)
    profiles, profile_cis = performance_profiles(matrices, taus, args.reps, args.seed)
    written += save_figure(
        plot_profiles(taus, profiles, profile_cis, xlabel, legend_names, colours=colours,
                      width=width if args.figsize else PAPER_WIDTH / 2),
        out,
        "profiles",
    )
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
    runs = ", ".join(f"{names(m)} {matrices[m].shape[0]}" for m in matrices)
    few = small_n_note({m: matrices[m].shape[0] for m in matrices}, names)
    lines = [
        f"Aggregates over {len(tasks)} tasks ({xlabel}; final return over the last "
        f"{args.final_window:.0%} of steps; [low, high] = 95% stratified percentile bootstrap over runs "
        f"within each task, {args.reps} resamples, seed {args.seed}; runs per task: {runs}):",
        *([few] if few else []),
        "",
        "| Method | " + " | ".join(METRICS) + " |",
        "|---|" + "---:|" * len(METRICS),
    ]
    for m in points:
        lines.append(
            f"| {names(m)} | "
            + " | ".join(
                f"{points[m][j]:.3f} [{intervals[m][0, j]:.3f}, {intervals[m][1, j]:.3f}]"
                for j in range(len(METRICS))
            )
            + " |"
        )
    pairs = improvement_pairs(list(matrices))
    if pairs:
        poi_reps = args.improvement_reps or args.reps
        poi, poi_ci = probability_of_improvement(matrices, pairs, poi_reps, args.seed)
        written += save_figure(
            plot_improvement(
                poi, poi_ci, names, colours=colours, width=width if args.figsize else PAPER_WIDTH / 2
            ),
            out,
            "improvement",
        )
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
        head = f"Probability of improvement P(X > Y) [95% stratified bootstrap, {poi_reps} resamples]:"
        lines += ["", head] + [
            f"- {names(x)} > {names(y)}: {p} [{lo}, {hi}]" for x, y, p, lo, hi in rows
        ]
    else:
        lines += [
            "",
            "No probability of improvement: it needs a Mind Dreamer variant (md*) and another method.",
        ]
    print("\n".join(notes + agg_notes + [""] + lines))
    print(f"wrote {len(written)} files to {out}: {', '.join(p.name for p in written)}")
    return 0
