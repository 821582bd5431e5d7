"""``md-bench study three-ring``: argument parsing only; the work is in md_bench.study's modules."""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path
from typing import Any

__all__ = ["register", "run_three_ring"]


def register(subparsers: Any) -> None:
    """Add ``md-bench study three-ring`` (the paper's Three-Ring case study)."""
    from md_bench.study.three_ring import BUDGETS, DEFAULT_ALGOS, DEFAULT_DIFFICULTY, LEVELS

    study = subparsers.add_parser("study", help="case studies of the paper (three-ring)")
    which = study.add_subparsers(dest="study", required=True, metavar="STUDY")
    p = which.add_parser(
        "three-ring",
        help="first hitting times of rings 2 and 3, and where imagination starts (paper, Visualizing ACI)",
        description="Train algos x seeds at each difficulty level on Three-Ring through the sweep machinery "
        "(resumable: rerun the same command to pick up where it stopped; finished runs, committed ones "
        "included, are skipped), then write per-level tables and figures into <out>/<level>/ and a summary "
        "over the levels into <out>/.",
    )
    p.add_argument("--budget", default="cpu", choices=tuple(BUDGETS),
                   help="smoke (seconds, tests), cpu (state obs, ~15 min per run on a shared core), "
                   "full (pixels, paper-like, GPUs); default cpu")
    p.add_argument("--algos", default=",".join(DEFAULT_ALGOS),
                   help=f"comma list of any registered algos, MD variants included (default "
                   f"{','.join(DEFAULT_ALGOS)})")
    p.add_argument("--difficulty", default=",".join(DEFAULT_DIFFICULTY), metavar="LEVELS",
                   help=f"comma list of levels to train, from {','.join(LEVELS)} (default "
                   f"{','.join(DEFAULT_DIFFICULTY)}, today's env); the tables cover every level with done "
                   "runs")
    p.add_argument("--seeds", metavar="N|A,B", help="a count (5 = seeds 0..4) or a comma list; default "
                   "the budget's (smoke 2, cpu 5, full 5)")
    p.add_argument("--runs", type=Path, metavar="DIR",
                   help="root of the run directories (default results/three_ring/<budget>/runs, where the "
                   "finished runs' small files are committed)")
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
    from md_bench.study.precondition_command import register_precondition

    register_precondition(which)
    from md_bench.study.frozen_command import register_frozen

    register_frozen(which)


def run_three_ring(args: argparse.Namespace) -> int:
    """Sweep each level (unless --analyse-only), then write the outputs; 0 when every run is done."""
    from md_bench.errors import UserError
    from md_bench.launch.commands import EXIT_INTERRUPTED
    from md_bench.launch.plan import parse_list, parse_seeds
    from md_bench.launch.status import collect_status, format_status
    from md_bench.paths import check_output_dir
    from md_bench.study import sweep
    from md_bench.study.report import write_difficulty_summary, write_report
    from md_bench.study.three_ring import LEVELS, get_budget, parse_difficulty

    budget = get_budget(args.budget)
    algos = parse_list(args.algos)
    if not algos:
        raise UserError("--algos needs at least one algo, e.g. --algos md,dreamerv3")
    levels = parse_difficulty(args.difficulty)
    seeds = parse_seeds(args.seeds) if args.seeds is not None else list(range(budget.seeds))
    if args.boot < 1:
        raise UserError(f"--boot must be at least 1, got {args.boot}")
    runs_root = args.runs or Path("results/three_ring") / budget.name / "runs"
    out = args.out or Path("results/three_ring") / budget.name
    check_output_dir(runs_root, "--runs")
    check_output_dir(out, "--out")
    if args.device:  # cuda on a machine without one: refused before any run starts
        from md_bench.training.loop import resolve_device

        if not (args.device in ("auto", "cpu", "cuda") or args.device.startswith("cuda:")):
            raise UserError(f"unknown --device {args.device!r}; allowed: auto, cpu, cuda, cuda:N")
        resolve_device(args.device)
    extra = ([f"run.device={args.device}"] if args.device else []) + list(args.set or [])
    requests = {level: sweep.SweepRequest(budget, algos, seeds, runs_root, extra, args.jobs,
                                          gpus_per_run=args.gpus_per_run, cpus_per_run=args.cpus_per_run,
                                          retry_failed=args.retry_failed, task=LEVELS[level].task)
                for level in LEVELS}
    specs = {level: sweep.specs(request) for level, request in requests.items()}  # checks every name first
    print(f"three-ring study, budget {budget.name}: {budget.description}")
    print(f"levels to train: {', '.join(levels)}")
    print(f"runs in {runs_root.absolute()}; outputs to {out.absolute()}")
    if args.dry_run:
        codes = [sweep.run(requests[level], dry_run=True) for level in levels]
        for level in levels:
            print(f"the same sweep by hand at {level} (e.g. with --launcher slurm ...): "
                  f"{sweep.sweep_command(requests[level])}")
        return max(codes)
    code = 0
    if not args.analyse_only:  # a run directory with a different config is refused here, before training
        for level in levels:
            for part in sweep.pending_requests(requests[level]):
                part_code = sweep.run(part)
                if part_code == EXIT_INTERRUPTED:  # Ctrl-C or SIGTERM: every run has checkpointed
                    return part_code
                code = max(code, part_code)
                write_report(budget, specs[level], out / level, _command(budget, level, algos, seeds),
                             n_boot=args.boot, level=level)  # tables and landscapes as runs finish
    if runs_root.is_dir():
        print(format_status(collect_status(runs_root), runs_root))
    else:
        print(f"no runs yet in {runs_root}")
    reports = []
    for level in LEVELS:
        if level not in levels and not any(sweep.finished(spec) for spec in specs[level]):
            continue
        report = write_report(budget, specs[level], out / level, _command(budget, level, algos, seeds),
                              n_boot=args.boot, level=level)
        if report is None:
            print(f"study: difficulty {level}: no done runs, so its tables are not written")
            continue
        reports.append(report)
        print(f"study: difficulty {level}: {len(report.used)} done runs in the tables" +
              (f"; left out (not done): {', '.join(report.left_out)}" if report.left_out else ""))
        for path in report.files:
            print(f"  wrote {path}")
    if reports:
        command = _command(budget, ",".join(r.level for r in reports), algos, seeds, analyse=True)
        for path in write_difficulty_summary(budget, reports, out, command):
            print(f"  wrote {path}")
    return code


def _command(budget: Any, levels: str, algos: list[str], seeds: list[int], analyse: bool = False) -> str:
    """The canonical command of a level's (or the summary's) tables, the same whichever call wrote them."""
    args = ["md-bench", "study", "three-ring", "--budget", budget.name, "--difficulty", levels,
            "--algos", ",".join(algos)]
    if seeds != list(range(budget.seeds)):
        args += ["--seeds", ",".join(str(s) for s in seeds) + ("," if len(seeds) == 1 else "")]
    return shlex.join(args + (["--analyse-only"] if analyse else []))
