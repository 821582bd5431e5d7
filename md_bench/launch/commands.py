"""The sweep side of ``md-bench run`` and the ``md-bench status`` command (the CLI only calls these).

``md-bench run --suite dmc20 --algo md,dreamerv3 --seeds 5`` expands into one run per (algo, task, seed),
skips finished runs, resumes partial ones, reports failed ones (``--retry-failed`` reruns them) and hands
the rest to a launcher: local processes (default), a Slurm job array (submitit) or Ray tasks.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import md_envs
from md_bench.errors import EXIT_STOPPED, EXIT_USER_ERROR, UserError
from md_bench.launch.plan import (
    PlannedRun,
    RunSpec,
    classify,
    expand,
    parse_list,
    parse_seeds,
    resolve_tasks,
    write_manifest,
)
from md_bench.launch.plugins import load_plugins
from md_bench.paths import check_output_dir
from md_bench.training.config import describe_protocol

__all__ = ["add_sweep_arguments", "is_sweep", "plan_sweep", "register", "run_sweep"]

DEFAULT_RESULTS = "results/runs"
EXIT_INTERRUPTED = EXIT_STOPPED  # Ctrl-C or SIGTERM: runs checkpointed; rerun to resume (as md-bench run)


def add_sweep_arguments(run_parser: argparse.ArgumentParser) -> None:
    """Add the sweep options to ``md-bench run`` (``--algo`` and ``--env`` may then be comma lists)."""
    run_parser.set_defaults(sweep_env_default=run_parser.get_default("env"))
    sweep = run_parser.add_argument_group(
        "sweeps", "many runs at once: --suite, --tasks, --seeds, or comma lists in --algo/--env; "
        "each run goes to <results>/<suite>/<algo>/<task>/seed_<k>")
    add = sweep.add_argument
    add("--suite", metavar="NAME", help="every task of a suite (dmc20, three-ring); --tasks picks some")
    add("--tasks", metavar="A,B", help="comma list of tasks, e.g. walker_walk,cheetah_run")
    add("--seeds", metavar="N|A,B", help="a count (5 = seeds 0..4) or a comma list (0,3,4)")
    add("--results", metavar="DIR", default=DEFAULT_RESULTS,
        help=f"root of the run directories (default {DEFAULT_RESULTS})")
    add("--launcher", choices=("local", "slurm", "ray"), default="local",
        help="local processes (default), a Slurm job array via submitit, or Ray tasks")
    add("--retry-failed", action="store_true", help="rerun runs whose run.json says failed")
    add("--jobs", type=int, metavar="N", help="local: runs at a time (default: one per GPU slot or core)")
    add("--gpus-per-run", type=float, metavar="G",
        help="GPUs per run: 1 (default when GPUs are visible), 0.5 packs two runs per GPU, 0 = CPU only")
    add("--cpus-per-run", type=int, metavar="N",
        help="CPU cores per run (default: local an equal share, Slurm 4, Ray 1)")

    slurm = run_parser.add_argument_group("Slurm (--launcher slurm; pip install 'md-bench[slurm]')")
    add = slurm.add_argument
    add("--partition", metavar="NAME", help="Slurm partition")
    add("--time", type=float, metavar="MIN", default=24 * 60,
        help="time limit per array task in minutes (default 1440); a longer run is requeued and resumes")
    add("--slurm-array-parallelism", type=int, metavar="N", default=64,
        help="array tasks at once (default 64)")
    add("--mem-gb", type=float, metavar="GB", help="memory per array task in GB")
    add("--slurm-signal-delay", type=int, metavar="S", default=120,
        help="seconds between Slurm's warning signal and the time limit (default 120)")
    add("--slurm-max-requeues", type=int, metavar="N", default=30,
        help="requeues after timeouts per run (default 30)")
    add("--slurm-extra", nargs="+", action="extend", metavar="KEY=VALUE",
        help="more sbatch options, e.g. account=abc qos=high constraint=a100")
    add("--slurm-setup", nargs="+", action="extend", metavar="LINE",
        help="shell lines run before each task, e.g. 'module load cuda'")
    add("--submitit-cluster", choices=("slurm", "local"), default="slurm",
        help="local: the same job array through submitit's local executor on this machine (implies --wait)")
    add("--wait", action="store_true", help="block until the job array ends and report each run")

    ray = run_parser.add_argument_group("Ray (--launcher ray; pip install 'md-bench[ray]')")
    add = ray.add_argument
    add("--address", metavar="ADDR",
        help="an existing Ray cluster (auto, ray://host:10001); default: a local instance")
    add("--max-retries", type=int, metavar="N", default=3,
        help="retries of a task whose worker died (default 3)")


def is_sweep(args: argparse.Namespace) -> bool:
    """Whether ``md-bench run`` was asked for more than one run (or for sweep bookkeeping via --seeds)."""
    lists = "," in (getattr(args, "algo", None) or "") or "," in (getattr(args, "env", None) or "")
    return bool(getattr(args, "suite", None) or getattr(args, "tasks", None) or lists
                or getattr(args, "seeds", None) is not None)


def _tasks(args: argparse.Namespace) -> list[str]:
    tasks = parse_list(args.tasks)
    env_given = args.env is not None and args.env != getattr(args, "sweep_env_default", None)
    if args.suite and env_given:
        raise UserError("--env names a single run's task; with --suite pick tasks with --tasks a,b")
    if not args.suite and not tasks:
        tasks = parse_list(args.env)
    return resolve_tasks(args.suite, tasks)


def _seeds(args: argparse.Namespace) -> list[int]:
    if args.seeds is not None and args.seed is not None:
        raise UserError("give --seed for one run or --seeds for a sweep, not both")
    return parse_seeds(args.seeds) if args.seeds is not None else [args.seed or 0]


def _sweep_preset(args: argparse.Namespace, tasks: list[str]) -> str | None:
    """The --preset given; else, for DMC tasks, None: each algo's reference preset and schedule."""
    if args.preset:
        return str(args.preset)
    dmc = {spec.task for spec in md_envs.suite_tasks("dmc20")}
    return None if set(tasks) <= dmc else "tiny"


def plan_sweep(args: argparse.Namespace, overrides: list[str]) -> tuple[Path, list[PlannedRun]]:
    """Expand the sweep and classify each run by its directory (nothing is written)."""
    if getattr(args, "out", None):
        raise UserError("--out names one run's directory; a sweep puts its runs under --results DIR")
    load_plugins()
    check_output_dir(args.results, "--results")  # a file there is refused, a dry run's included
    root = Path(args.results).absolute()
    tasks = _tasks(args)
    specs = expand(parse_list(args.algo), tasks, _seeds(args), _sweep_preset(args, tasks), list(overrides),
                   root)
    return root, [classify(spec, args.retry_failed) for spec in specs]


def _summary(planned: list[PlannedRun]) -> str:
    counts = Counter(run.state for run in planned)
    words = {"new": "to start", "resume": "to resume", "retry": "to retry", "done": "done (skipped)",
             "failed": "failed (skipped; --retry-failed reruns them)",
             "running": "held by another process"}
    parts = [f"{counts[state]} {words[state]}" for state in words if counts[state]]
    return f"{len(planned)} runs: " + ", ".join(parts)


def _print_plan(root: Path, planned: list[PlannedRun]) -> None:
    print(f"sweep in {root}: {_summary(planned)}")
    width = max(len(run.spec.key) for run in planned)
    for run in planned:
        extra = ""
        if run.state in ("resume", "retry", "running", "failed") and run.env_steps:
            extra = f" at {run.env_steps}/{run.spec.budget} env steps"
        if run.holder is not None:
            extra += f" by {run.holder.describe()}"
        if run.error:
            extra += f": {run.error}"
        print(f"  {run.state:<8} {run.spec.key:<{width}}{extra}")
    first: dict[str, RunSpec] = {}
    for run in planned:
        first.setdefault(run.spec.algo, run.spec)
    for algo, spec in first.items():
        print(f"{algo}: {describe_protocol(spec.config())}")
    print(f"each run is: {planned[0].spec.command()}")


def _report_failed(planned: list[PlannedRun]) -> None:
    for run in planned:
        if run.state == "failed":
            print(f"failed earlier (not rerun; --retry-failed reruns it): {run.spec.key}: {run.error}")


def _finish(specs: list[RunSpec], retry_failed: bool, interrupted: bool) -> int:
    """Re-read every run's directory and say where the sweep stands; the exit code."""
    final = [classify(spec, retry_failed) for spec in specs]
    groups = {"done": "done", "failed": "failed", "retry": "failed"}
    counts = Counter(groups.get(run.state, "unfinished") for run in final)
    line = f"sweep: {counts['done']}/{len(final)} done"
    if counts["failed"]:
        line += f", {counts['failed']} failed (md-bench status shows why; --retry-failed reruns them)"
    if counts["unfinished"]:
        line += f", {counts['unfinished']} not finished (rerun the same command to resume them)"
    print(line)
    if interrupted:
        return EXIT_INTERRUPTED
    return 0 if counts["done"] == len(final) else 1


def _local_slots(args: argparse.Namespace, overrides: list[str],
                 say: Any = print) -> tuple[list[Any], float, list[str]]:
    """The local launcher's slots (a bad --jobs / --cpus-per-run / --gpus-per-run is a UserError)."""
    from md_bench.launch.local import make_slots, usable_cores, visible_gpus

    gpus_per_run = args.gpus_per_run
    cpu_asked = any(o.replace(" ", "") == "run.device=cpu" for o in overrides)
    gpus = [] if cpu_asked and gpus_per_run is None else visible_gpus()
    if gpus_per_run is None:
        gpus_per_run = 1.0 if gpus else 0.0
    return make_slots(gpus, gpus_per_run, args.jobs, usable_cores(), args.cpus_per_run, note=say), \
        gpus_per_run, gpus


def _preflight(args: argparse.Namespace, planned: list[PlannedRun], overrides: list[str]) -> None:
    """What the launch needs from this machine, checked before the sweep's manifest is written."""
    from md_bench.training.loop import resolve_device

    if planned:
        resolve_device(planned[0].spec.config().run.device)  # cuda asked for on a CPU machine
    if args.launcher == "local":
        _local_slots(args, overrides, say=lambda _line: None)
    elif args.launcher == "slurm":
        from md_bench.launch.slurm import check_slurm

        check_slurm(args.submitit_cluster)
        _slurm_options(args, Path(args.results).absolute())
    else:
        from md_bench.launch.optional import require

        require("ray")


def _run_local(args: argparse.Namespace, planned: list[PlannedRun], overrides: list[str]) -> bool:
    from md_bench.launch.child import thread_count
    from md_bench.launch.local import run_local

    slots, gpus_per_run, gpus = _local_slots(args, overrides)
    where = f"on GPUs {','.join(gpus)} ({gpus_per_run:g} per run)" if gpus_per_run else "on CPU"
    threads = thread_count(slots[0].threads)  # the user's OMP_NUM_THREADS wins
    print(f"local: {len(slots)} runs at a time {where}, {threads} thread{'s' if threads > 1 else ''} each; "
          "Ctrl-C makes every run checkpoint and stop")
    _, interrupted = run_local(planned, slots, args.retry_failed)
    return interrupted


def _slurm_options(args: argparse.Namespace, root: Path) -> Any:
    from md_bench.launch.slurm import SlurmOptions

    gpus = 1.0 if args.gpus_per_run is None else args.gpus_per_run
    if gpus != int(gpus):
        raise UserError(f"--gpus-per-run {gpus:g}: Slurm gives whole GPUs to a job; use 0, 1, 2, ...")
    extra = {}
    for item in args.slurm_extra or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise UserError(f"--slurm-extra {item!r} is not KEY=VALUE (e.g. account=abc)")
        extra[key.strip()] = value.strip()
    return SlurmOptions(
        folder=root / ".submitit" / "%j", cluster=args.submitit_cluster, partition=args.partition,
        time_min=args.time, gpus=int(gpus), cpus=args.cpus_per_run or 4, mem_gb=args.mem_gb,
        array_parallelism=args.slurm_array_parallelism, signal_delay_s=args.slurm_signal_delay,
        max_requeues=args.slurm_max_requeues, extra=extra, setup=tuple(args.slurm_setup or ()))


def _run_slurm(args: argparse.Namespace, root: Path, specs: list[RunSpec]) -> bool | None:
    """Submit the array; None when it was only queued (the sweep goes on without this process)."""
    from md_bench.launch.slurm import collect, submit

    options = _slurm_options(args, root)
    jobs = submit(specs, options)
    ids = sorted({str(job.job_id).split("_")[0] for job in jobs})
    print(f"submitit ({options.cluster}): {len(jobs)} array tasks as job {', '.join(ids)}, "
          f"{options.gpus} GPUs and {options.cpus} CPUs each, logs in {root / '.submitit'}")
    if not (args.wait or options.cluster == "local"):
        print(f"queued; follow it with: md-bench status {root}  (rerunning the same command later resumes "
              "anything left unfinished)")
        return None
    collect(jobs, specs)
    return False


def _run_ray(args: argparse.Namespace, specs: list[RunSpec]) -> bool:
    from md_bench.launch.ray_tasks import RayOptions, run_ray

    options = RayOptions(address=args.address, cpus=float(args.cpus_per_run or 1), gpus=args.gpus_per_run,
                         max_retries=args.max_retries)
    _, interrupted = run_ray(specs, options)
    return interrupted


def run_sweep(args: argparse.Namespace, overrides: list[str]) -> int:
    """Plan the sweep, print it, and (unless --dry-run) launch what is left; the exit code."""
    root, planned = plan_sweep(args, overrides)
    if args.dry_run:
        _print_plan(root, planned)
        return 0
    specs = [run.spec for run in planned]
    _preflight(args, planned, overrides)  # nothing is written before these pass
    write_manifest(root, specs, shlex.join(["md-bench", *sys.argv[1:]]))
    print(f"sweep in {root}: {_summary(planned)}")
    _report_failed(planned)
    launch = [run.spec for run in planned if run.to_launch]
    waiting = any(run.state == "running" for run in planned)
    if not launch and not (waiting and args.launcher == "local"):
        interrupted = False
    elif args.launcher == "local":
        interrupted = _run_local(args, planned, overrides)
    elif args.launcher == "slurm":
        queued = _run_slurm(args, root, launch)
        if queued is None:
            return 0
        interrupted = queued
    else:
        interrupted = _run_ray(args, launch)
    return _finish(specs, args.retry_failed, interrupted)


def _cmd_status(args: argparse.Namespace) -> int:
    from md_bench.launch.status import collect_status, format_status

    root = Path(args.results)
    rows = collect_status(root)
    print(format_status(rows, root))
    for row in rows:  # after the table, on stderr: what to restore (the exit code says something is wrong)
        if row.state == "corrupt":
            print(f"md-bench: error: {row.error}", file=sys.stderr)
    return EXIT_USER_ERROR if any(row.state == "corrupt" for row in rows) else 0


def register(subparsers: Any) -> None:
    """Add ``md-bench status [RESULTS_DIR]``."""
    status = subparsers.add_parser("status", help="the runs under a results directory and their states")
    status.add_argument("results", nargs="?", default=DEFAULT_RESULTS,
                        help=f"root of the run directories (default {DEFAULT_RESULTS})")
    status.set_defaults(func=_cmd_status)

