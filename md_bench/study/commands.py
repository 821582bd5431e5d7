"""``md-bench study three-ring``: argument parsing only; the work is in md_bench.study's modules."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import Any

__all__ = ["register", "run_three_ring"]


def register(subparsers: Any) -> None:
    """Add ``md-bench study three-ring`` (the paper's Three-Ring case study)."""
    from md_bench.study.three_ring import BUDGETS, DEFAULT_ALGOS

    study = subparsers.add_parser("study", help="case studies of the paper (three-ring)")
    which = study.add_subparsers(dest="study", required=True, metavar="STUDY")
    p = which.add_parser(
        "three-ring",
        help="first hitting times of rings 2 and 3, and where imagination starts (paper, Visualizing ACI)",
        description="Train algos x seeds on Three-Ring through the sweep machinery (resumable: rerun the "
        "same command to pick up where it stopped), then write hitting_times.csv, summary.csv, summary.md, "
        "starts.png and curves.png into the output folder.",
    )
    p.add_argument("--budget", default="cpu", choices=tuple(BUDGETS),
                   help="smoke (seconds, tests), cpu (state obs, ~20 min per run on one core), "
                   "full (pixels, paper-like, GPUs); default cpu")
    p.add_argument("--algos", default=",".join(DEFAULT_ALGOS),
                   help=f"comma list of algos (default {','.join(DEFAULT_ALGOS)})")
    p.add_argument("--seeds", metavar="N|A,B", help="a count (5 = seeds 0..4) or a comma list; default "
                   "the budget's (smoke 2, cpu 5, full 5)")
    p.add_argument("--runs", type=Path, metavar="DIR",
                   help="root of the run directories (default results/runs/three_ring_study/<budget>)")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="output folder for tables and figures (default results/three_ring/<budget>)")
    p.add_argument("--jobs", type=int, metavar="N",
                   help="runs at a time on this machine (default: the budget's, 2 for smoke and cpu; "
                   "one per GPU for full)")
    p.add_argument("--gpus-per-run", type=float, metavar="G",
                   help="as in md-bench run (0.5 packs two runs per GPU)")
    p.add_argument("--cpus-per-run", type=int, metavar="N", help="as in md-bench run")
    p.add_argument("--device", help="auto, cpu, cuda (default: cpu for smoke and cpu, auto for full)")
    p.add_argument("--set", nargs="+", action="extend", metavar="KEY=VALUE",
                   help="more run overrides for every run, e.g. run.train_ratio=32 (a new run directory root "
                   "is then wise: a changed config is refused where runs exist)")
    p.add_argument("--retry-failed", action="store_true", help="rerun runs whose run.json says failed")
    p.add_argument("--dry-run", action="store_true", help="list the runs and their states; train nothing")
    p.add_argument("--analyse-only", action="store_true",
                   help="train nothing; write the outputs from the runs already done")
    p.add_argument("--boot", type=int, default=10_000, metavar="N",
                   help="bootstrap resamples (default 10000)")
    p.set_defaults(func=run_three_ring)


def run_three_ring(args: argparse.Namespace) -> int:
    """Sweep (unless --analyse-only), then write the outputs; the sweep's exit code (0: every run done)."""
    from md_bench.errors import UserError
    from md_bench.launch.plan import parse_list, parse_seeds
    from md_bench.launch.status import collect_status, format_status
    from md_bench.study import sweep
    from md_bench.study.report import write_report
    from md_bench.study.three_ring import get_budget

    budget = get_budget(args.budget)
    algos = parse_list(args.algos)
    if not algos:
        raise UserError("--algos needs at least one algo, e.g. --algos md,dreamerv3")
    seeds = parse_seeds(args.seeds) if args.seeds is not None else list(range(budget.seeds))
    if args.boot < 1:
        raise UserError(f"--boot must be at least 1, got {args.boot}")
    runs_root = args.runs or Path("results/runs/three_ring_study") / budget.name
    out = args.out or Path("results/three_ring") / budget.name
    extra = ([f"run.device={args.device}"] if args.device else []) + list(args.set or [])
    request = sweep.SweepRequest(budget, algos, seeds, runs_root, extra, args.jobs,
                                 gpus_per_run=args.gpus_per_run, cpus_per_run=args.cpus_per_run,
                                 retry_failed=args.retry_failed)
    specs = sweep.specs(request)  # checks every algo and override before anything runs
    print(f"three-ring study, budget {budget.name}: {budget.description}")
    print(f"runs in {runs_root.absolute()}; outputs to {out.absolute()}")
    if args.dry_run:
        code = sweep.run(request, dry_run=True)
        print(f"the same sweep by hand (e.g. with --launcher slurm ...): {sweep.sweep_command(request)}")
        return code
    code = 0
    if not args.analyse_only:  # a run directory with a different config is refused here, before training
        code = sweep.run(request)
    if runs_root.is_dir():
        print(format_status(collect_status(runs_root), runs_root))
    else:
        print(f"no runs yet in {runs_root}")
    command = shlex.join(["md-bench", *sys.argv[1:]]) if sys.argv[1:2] == ["study"] else \
        f"md-bench study three-ring --budget {budget.name} --algos {','.join(algos)}"
    report = write_report(budget, specs, out, command, n_boot=args.boot)
    print(f"study: {len(report.used)} done runs in the tables" +
          (f"; left out (not done): {', '.join(report.left_out)}" if report.left_out else ""))
    for path in report.files:
        print(f"  wrote {path}")
    return code
