"""`md-bench tables` and `md-bench plots`: argument parsing only; the work is in the library modules.

Heavy imports (pandas, matplotlib, rliable) happen inside the command functions so `md-bench --help` stays
fast.
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["parse_steps", "register", "run_plots", "run_tables"]

_CURVES_HELP = (
    "a results directory of runs (any depth), a tidy CSV algo,task,seed,step,return, or a DreamerV3 "
    "scores file (.json/.json.gz); several SOURCEs are read as one set of methods"
)
_SOURCE_HELP = "'paper' (the paper's reported tables), " + _CURVES_HELP


def parse_steps(text: str) -> float:
    """Env steps from `500000`, `5e5`, `500k` or `0.5M` (an argparse type: argparse reports the error)."""
    t = str(text).strip().lower()
    scale = {"k": 1e3, "m": 1e6}.get(t[-1:], 1.0)
    try:
        value = float(t[:-1] if scale != 1.0 else t) * scale
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a number of env steps (examples: 1000000, 1e6, 1000k, 1M)"
        ) from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"env steps must be > 0, got {text!r}")
    return value


def _tasks_arg(text: str) -> str:
    """--tasks: a suite or a comma list of known task names (a typo would silently keep every task)."""
    from md_envs.suites import SUITES, all_tasks

    known = {spec.task for spec in all_tasks()}
    names = [t.strip() for t in str(text).split(",") if t.strip()]
    unknown = [t for t in names if t not in known]
    if text not in SUITES and (unknown or not names):
        raise argparse.ArgumentTypeError(
            f"unknown task {unknown[0] if unknown else text!r}; give a suite ({', '.join(SUITES)}) or a "
            f"comma list of its tasks, e.g. cup_catch,finger_spin")
    return text


def _bin(text: str) -> float:
    """--bin: env steps per window, or 0 for none."""
    return 0.0 if str(text).strip() in ("0", "none") else parse_steps(text)


def _steps_list(text: str) -> tuple[float, ...]:
    """--at: comma-separated env steps (each as parse_steps reads it)."""
    values = tuple(parse_steps(t) for t in str(text).split(",") if t.strip())
    if not values:
        raise argparse.ArgumentTypeError(f"comma-separated env steps like 20k,50k expected, got {text!r}")
    return values


def _label(text: str) -> object:
    from md_bench.analysis.labels import Label

    try:
        return Label.parse(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _percents(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(p) for p in text.split(",") if p.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"comma-separated percentages like 90,85,80,75 expected, got {text!r}"
        ) from None
    if not values or not all(0 < p <= 100 for p in values):
        raise argparse.ArgumentTypeError(f"percentages in (0, 100] expected, got {text!r}")
    return values


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a whole number >= 1 expected, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"a whole number >= 1 expected, got {text!r}")
    return value


FIGSIZE_PRESETS = {"paper": 6.75, "column": 3.25}


def _figsize(text: str) -> tuple[float, float | None]:
    """--figsize: `W`, `W,H` (inches) or a preset name; (width, height or None = from the layout)."""
    t = str(text).strip().lower()
    if t in FIGSIZE_PRESETS:
        return FIGSIZE_PRESETS[t], None
    try:
        values = [float(v) for v in t.replace("x", ",").split(",")]
    except ValueError:
        values = []
    if len(values) not in (1, 2) or not all(0.5 <= v <= 50 for v in values):
        raise argparse.ArgumentTypeError(
            f"W or W,H in inches (0.5 to 50) or one of {', '.join(FIGSIZE_PRESETS)} expected, got {text!r}"
        )
    return values[0], values[1] if len(values) == 2 else None


def _ylim(text: str) -> tuple[str, float, float] | str:
    """--ylim: `full`, `auto` or `TASK=LO:HI`."""
    t = str(text).strip()
    if t in ("full", "auto"):
        return t
    task, sep, span = t.partition("=")
    lo, colon, hi = span.partition(":")
    try:
        low, high = float(lo), float(hi)
    except ValueError:
        low = high = float("nan")
    if not sep or not colon or not task.strip() or not low < high:
        raise argparse.ArgumentTypeError(f"full, auto or TASK=LO:HI with LO < HI expected, got {text!r}")
    return task.strip(), low, high


def _common(p: argparse.ArgumentParser, default_out: str, no_reps: str) -> None:
    from_curves = p.add_argument_group("curves (results directory, CSV or scores file)")
    p.add_argument(
        "--out", type=Path, default=Path(default_out), help=f"output directory (default {default_out})"
    )
    p.add_argument(
        "--label",
        type=_label,
        action="append",
        metavar="[N:]OLD=NEW",
        help="show method OLD as NEW (repeatable); N:OLD=NEW renames OLD of the N-th SOURCE only, which "
        "is how two methods of one name (your dreamerv3, the published one) go side by side",
    )
    p.add_argument(
        "--reps",
        type=int,
        default=2000,
        help=f"bootstrap resamples of every interval: tables' hitting steps, speedups and returns; plots' "
        f"bands, aggregates, profiles and probability of improvement (default 2000{no_reps})",
    )
    p.add_argument("--seed", type=int, default=0, help="random state of every bootstrap (default 0)")
    from_curves.add_argument(
        "--include-partial",
        action="store_true",
        help="include runs that are not done (status running/failed, or shorter seeds in "
        "files); by default they are excluded and listed",
    )
    from_curves.add_argument(
        "--curve",
        choices=("eval", "train"),
        default=None,
        help="run directories: eval.csv (evaluation, mode policy) or scores.csv (training episodes, sampled "
        "policy); default train when a DreamerV3 scores file (training episodes) is among the SOURCEs, "
        "else eval",
    )
    from_curves.add_argument(
        "--bin",
        type=_bin,
        default=None,
        metavar="STEPS",
        help="per-episode curves (scores files, scores.csv) are averaged over windows of this many env "
        "steps before anything else (default 10k; 0 = none)",
    )
    from_curves.add_argument(
        "--tasks",
        default=None,
        type=_tasks_arg,
        metavar="LIST|SUITE",
        help="keep only these tasks of every curve SOURCE: a comma list (cup_catch,finger_spin) or a suite "
        "name (dmc-proprio-cpu); default every task",
    )
    from_curves.add_argument(
        "--max-steps",
        type=parse_steps,
        default=None,
        metavar="STEPS",
        help="keep only points at or before this env step (e.g. 50k), so published curves that run longer "
        "are read at your budget; default all",
    )
    from_curves.add_argument(
        "--reference",
        default=None,
        help="method (id or --label name) the speedups compare against and, unless --max-of, whose maximum "
        "defines thresholds and normalised scores (default dreamerv3; beside paper, a curve SOURCE's "
        "dreamerv3 renamed with --label N:dreamerv3=NEW)",
    )
    from_curves.add_argument(
        "--max-of",
        default=None,
        metavar="METHOD|best|SCORE",
        help="what the X%% thresholds are of, instead of the reference's maximum return per task: another "
        "method's (id or --label name, e.g. the published DreamerV3), 'best' (the highest maximum of any "
        "method on the task) or a fixed score on every task (a number, e.g. 1000 for DMC); 'best' and a "
        "score favour no method; speedups still divide by --reference's steps; default the reference",
    )
    from_curves.add_argument(
        "--ref-max",
        choices=("mean-curve", "per-seed"),
        default="mean-curve",
        help="reference maximum: max of its seed-mean curve (default) or mean of per-seed maxima",
    )
    from_curves.add_argument(
        "--smooth",
        type=int,
        default=1,
        help="trailing moving average over this many grid points before maxima and hitting "
        "steps (default 1 = none)",
    )
    from_curves.add_argument(
        "--grid-step",
        type=parse_steps,
        default=None,
        help="spacing of the common step grid seeds are interpolated onto (default: median "
        "logged spacing of each task; at most 1000 grid points per task)",
    )
    from_curves.add_argument(
        "--final-window",
        type=float,
        default=0.1,
        help="final return = mean over the last FRAC of a seed's steps (default 0.1; 0 = last point)",
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `tables` and `plots` to the md-bench CLI."""
    t = subparsers.add_parser(
        "tables",
        help="the paper's tables (performance, thresholds, speedups) from SOURCE",
        description="Performance, threshold (90/85/80/75%%) and speedup tables.",
    )
    t.add_argument(
        "source", nargs="*", default=["results/runs"], help=_SOURCE_HELP + " (default results/runs)"
    )
    t.add_argument(
        "--format",
        choices=("latex", "markdown", "csv"),
        default="markdown",
        help="file format written to --out (the terminal always gets Markdown)",
    )
    t.add_argument(
        "--thresholds",
        type=_percents,
        default=(90.0, 85.0, 80.0, 75.0),
        help="percentages of the reference's maximum, or of what --max-of names (default 90,85,80,75)",
    )
    t.add_argument(
        "--hit",
        choices=("mean-curve", "per-seed"),
        default="mean-curve",
        help="hitting step of the seed-mean curve (default) or mean +- std of per-seed hitting steps",
    )
    t.add_argument(
        "--na",
        choices=("exclude", "budget"),
        default="exclude",
        help="speedups: leave out tasks with N/A (default) or count N/A at the budget",
    )
    t.add_argument(
        "--budget",
        type=parse_steps,
        default=None,
        help="budget in env steps for --na budget (default: run.json budget / the longest curve of "
        "each task; paper: 1M)",
    )
    t.add_argument(
        "--at",
        type=_steps_list,
        default=(),
        metavar="STEPS[,STEPS]",
        help="also a table of every method's return at these env steps (e.g. 20k,50k: return_at_20k ...), "
        "with a bootstrap CI of the seed mean; needs learning curves",
    )
    t.add_argument(
        "--at-hits",
        default=None,
        metavar="METHOD",
        help="also, per threshold, METHOD's return at the env step where each method reaches it (e.g. "
        "\"DreamerV3 (published)\": at_hits_90 ...), with a bootstrap CI of its seed mean; needs its curves",
    )
    t.add_argument("--ddof", type=int, choices=(0, 1), default=0, help="std over seeds: ddof (default 0)")
    t.add_argument("--claims", action="store_true", help="recompute the paper's headline claims")
    t.add_argument(
        "--paper-dir", type=Path, default=None, help="where the paper's CSVs are (default results/paper)"
    )
    t.add_argument(
        "--export", type=Path, default=None, metavar="FILE.csv", help="also write the merged tidy curves"
    )
    _common(t, "results/tables", "; 0 = no intervals")
    t.set_defaults(func=run_tables)

    g = subparsers.add_parser(
        "guards",
        help="the guard table of Mind Dreamer runs: cycle-error ratio, Psi generated / replay, return",
        description="Per Mind Dreamer run and per (task, algo): are generated starts on the model's "
        "manifold (docs/mind_dreamer.md, Guards)?",
    )
    g.add_argument("source", nargs="+", help="run-directory roots (any depth), e.g. results/dmc_proprio_cpu")
    g.add_argument("--tasks", type=_tasks_arg, default=None, help="a suite or comma list of tasks")
    g.add_argument("--reps", type=_positive_int, default=2000, help="bootstrap resamples (default 2000)")
    g.add_argument("--out", default="results/guards", help="output folder (default results/guards)")
    g.set_defaults(func=run_guards)

    p = subparsers.add_parser(
        "plots",
        help="learning curves and rliable aggregates (PNG and PDF) from SOURCE",
        description="Learning curves per task and rliable aggregates across tasks.",
    )
    p.add_argument(
        "source", nargs="*", default=["results/runs"], help=_CURVES_HELP + " (default results/runs)"
    )
    p.add_argument(
        "--threshold",
        type=float,
        default=90.0,
        help="learning curves: draw X%% of the reference's maximum (or of what --max-of names) and mark "
        "where each method reaches it (default 90; 0 = none)",
    )
    p.add_argument(
        "--band",
        choices=("ci", "std"),
        default="ci",
        help="learning-curve band: 95%% bootstrap CI of the seed mean (default) or +- std",
    )
    p.add_argument(
        "--norm-table",
        type=Path,
        default=None,
        help="CSV task,min,max: min-max normalisation (default: DMC tasks / 1000, their maximum return; "
        "other tasks / the --max-of or reference maximum)",
    )
    p.add_argument(
        "--figsize",
        type=_figsize,
        default=None,
        metavar="W[,H]|paper|column",
        help="figure width (and height) in inches, or a preset: paper (6.75 in, a two-column paper's text "
        "width; the default) or column (3.25 in); text is 7 pt at that size",
    )
    p.add_argument(
        "--columns",
        type=_positive_int,
        default=None,
        help="learning-curve panels per row (default 4, 5 for more than 12 tasks)",
    )
    p.add_argument(
        "--ylim",
        action="append",
        type=_ylim,
        default=None,
        metavar="full|auto|TASK=LO:HI",
        help="learning-curve y range: full (DMC panels 0-1000, the default), auto (each panel fits its "
        "curves) or TASK=LO:HI for one task (repeatable)",
    )
    p.add_argument(
        "--improvement-reps",
        type=_positive_int,
        default=None,
        metavar="N",
        help="bootstrap resamples of the probability of improvement alone (its slowest panel; default "
        "--reps)",
    )
    _common(p, "results/plots", "")
    p.set_defaults(func=run_plots)


def run_guards(args: argparse.Namespace) -> int:
    """Write and print the guard table of the Mind Dreamer runs under SOURCE (issue 26)."""
    from md_bench.analysis.guard_table import guard_markdown, guard_rows, guard_summary
    from md_bench.analysis.sources import parse_tasks
    from md_bench.atomic import write_atomic
    from md_bench.errors import UserError

    missing = [s for s in args.source if not Path(s).is_dir()]
    if missing:
        raise UserError(f"{missing[0]}: not a directory of run directories")
    rows = guard_rows([Path(s) for s in args.source], list(parse_tasks(args.tasks)) if args.tasks else None)
    if rows.empty:
        raise UserError(f"no finished Mind Dreamer runs (runs that log md/cycle_err_*) under "
                        f"{', '.join(args.source)}")
    summary = guard_summary(rows, n_boot=args.reps)
    text = guard_markdown(summary, rows, args.reps)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / "guards.md", text)
    write_atomic(out / "guards_runs.csv", rows.to_csv(index=False))
    write_atomic(out / "guards.csv", summary.to_csv(index=False))
    print(text, end="")
    print(f"wrote {out / 'guards.md'}, {out / 'guards.csv'}, {out / 'guards_runs.csv'}")
    return 0


def run_tables(args: argparse.Namespace) -> int:
    """Write the tables in --format to --out and print them as Markdown."""
    from md_bench.analysis.reports import tables_report

    return tables_report(args)


def run_plots(args: argparse.Namespace) -> int:
    """Write learning curves and aggregate figures (PNG, PDF) and their numbers (CSV) to --out."""
    from md_bench.analysis.reports import plots_report

    return plots_report(args)
