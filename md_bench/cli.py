"""The ``md-bench`` command: parses arguments and calls library functions, nothing more.

User mistakes and damaged files (``UserError``, unknown env names) print one line and exit with code 2; a
run that fails (e.g. on a non-finite loss) prints one line and exits with code 1; a run stopped by a signal
(SIGTERM, Ctrl-C) after writing its checkpoint exits with ``EXIT_STOPPED`` (75), as a sweep does.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from md_bench import __version__
from md_bench.errors import EXIT_DONE, EXIT_FAILED, EXIT_STOPPED, EXIT_USER_ERROR, UserError, first_line
from md_bench.paths import check_output_dir

__all__ = ["main"]


def _cmd_envs(args: argparse.Namespace) -> int:
    import md_envs
    from md_envs.catalog import describe_tasks

    specs = md_envs.suite_tasks(args.suite) if args.suite else md_envs.all_tasks()
    print(describe_tasks(specs))
    print(
        "\nsuites: "
        + ", ".join(
            f"{name} ({len(t)} task{'s' if len(t) != 1 else ''})" for name, t in md_envs.SUITES.items()
        )
    )
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from md_bench.startup_signals import StartupSignals

    with StartupSignals():  # a SIGTERM or Ctrl-C while torch loads is held for the run, not fatal
        return _start_run(args)


def _start_run(args: argparse.Namespace) -> int:
    from md_bench.launch import commands as launch
    from md_bench.launch.interrupts import interrupted_exit
    from md_bench.launch.lock import RunLock
    from md_bench.launch.plugins import load_plugins
    from md_bench.training import RunFailed, default_run_dir, train
    from md_bench.training.config import resolve_config, suite_preset
    from md_bench.training.loop import preflight
    from md_bench.training.memory import check_replay_fits

    load_plugins()
    flags = {"run.steps": args.steps, "run.device": args.device, "env.obs": args.obs}
    flags["run.wandb"] = "true" if args.wandb else None
    overrides = [f"{k}={v}" for k, v in flags.items() if v is not None] + list(args.set or [])
    if launch.is_sweep(args):
        if args.restart:
            raise UserError("--restart starts one run over (give --seed or --out, not a sweep); "
                            "the sweep's dry run prints each run's own command")
        args.preset = args.preset or suite_preset(args.suite)  # a CPU-sized suite has its own preset
        return launch.run_sweep(args, overrides)
    if args.seed is not None:
        overrides.append(f"run.seed={args.seed}")
    cfg = resolve_config(args.algo, args.preset or "tiny", args.env, overrides)
    if args.dry_run:  # as run.json would record it on this machine (precision auto resolved)
        print(json.dumps(cfg.with_resolved_precision().to_dict(), indent=2))
        return 0
    preflight(cfg)  # a bad value or a missing device fails here, before the run directory exists
    out = Path(args.out) if args.out else default_run_dir(cfg)
    check_output_dir(out, "--out" if args.out else "the run directory")
    check_replay_fits(cfg, out)
    try:
        with RunLock(out):  # a start that fails before run.json exists removes what the lock made
            result = train(cfg, out, restart=args.restart)
    except RunFailed as error:
        print(f"md-bench: run failed: {error}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt as error:  # a second Ctrl-C: the last periodic checkpoint is whole (renames)
        return interrupted_exit(out, error)
    last = "-" if result.last_eval is None else f"{result.last_eval:.1f}"
    note = f" ({result.message})" if result.message else ""
    word = "stopped" if result.status == "running" else result.status
    print(f"{word}: {result.path} at {result.env_steps} env steps, last eval return {last}{note}")
    for line in result.guard_notes:
        print(f"md-bench: guard: {line}")
    if result.status == "done" and not result.message:
        _print_references(cfg, result.env_steps, result.last_eval)
    return EXIT_DONE if result.status == "done" else EXIT_STOPPED


def _print_references(cfg, env_steps: int, last_eval: float | None) -> None:
    """What the run learned beside random actions, the scripted expert and committed runs (never fatal)."""
    from md_bench.training.reference import reference_lines

    try:
        lines = reference_lines(cfg, env_steps, last_eval)
    except Exception as error:  # noqa: BLE001 - the run is done; a missing reference must not fail it
        lines = [f"references not computed: {first_line(error)}"]
    for line in lines:
        print(line, flush=True)


def _cmd_eval(args: argparse.Namespace) -> int:
    from md_bench.launch.plugins import load_plugins
    from md_bench.training.eval_run import EVAL_LOG, evaluate_run

    _check_eval_args(args)  # before anything is loaded
    load_plugins()
    r = evaluate_run(Path(args.run_dir), args.episodes, args.checkpoint, args.video, args.sample, args.seed,
                     args.device)
    video = f"; video {r.video}" if r.video else ""
    print(f"{r.path} at {r.checkpoint_step} env steps: return {r.mean:.2f} ± {r.std:.2f} over "
          f"{len(r.returns)} episodes ({r.policy} policy, seed {r.seed}); appended to {EVAL_LOG}{video}")
    return 0


def _check_eval_args(args: argparse.Namespace) -> None:
    """``md-bench eval``'s values, checked before the run's checkpoint is loaded (that takes seconds)."""
    if args.seed is not None and not 0 <= args.seed < 2**32:
        raise UserError(f"--seed must be in 0..2**32-1, got {args.seed}")
    if args.episodes is not None and args.episodes < 1:
        raise UserError(f"--episodes must be >= 1, got {args.episodes}")
    device = args.device
    if not (device in ("auto", "cpu", "cuda") or device.startswith("cuda:")):
        raise UserError(f"unknown --device {device!r}; allowed: auto, cpu, cuda, cuda:N")
    from md_bench.training.loop import resolve_device

    resolve_device(device)  # cuda without one: refused here


def _env_steps(text: str) -> int:
    """``--steps``: env steps as ``100000``, ``1e5``, ``100k`` or ``0.1M`` (as ``--max-steps`` reads them)."""
    t = str(text).strip().lower()
    scale = {"k": 1_000, "m": 1_000_000}.get(t[-1:], 1)
    try:
        value = float(t[:-1] if scale != 1 else t) * scale
    except ValueError:
        value = float("nan")
    if not (math.isfinite(value) and value.is_integer() and value > 0):
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a positive whole number of env steps (examples: 20000, 2e4, 20k, 1M)")
    return int(value)


class _OneLineParser(argparse.ArgumentParser):
    """argparse, but a usage mistake is one line (and exit code 2), not a usage dump."""

    def error(self, message: str) -> None:  # type: ignore[override]
        root = self.prog.split()[0]  # every error line starts "md-bench: error:", a subcommand's too
        self.exit(2, f"{root}: error: {message} (see {self.prog} --help)\n")


def _parser() -> argparse.ArgumentParser:
    parser = _OneLineParser(
        prog="md-bench", description="md-bench: Mind Dreamer and its baselines on one RSSM backbone."
    )
    parser.add_argument("--version", action="version", version=f"md-bench {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    envs = sub.add_parser("envs", help="list registered environments and suites with their spaces")
    envs.add_argument("--suite", help="only this suite (dmc20, three-ring)")
    envs.set_defaults(func=_cmd_envs)

    run = sub.add_parser("run", help="train one run (resumes it if its directory exists)")
    run.add_argument("--algo", default="md", help="algorithm (default: md, Mind Dreamer)")
    run.add_argument(
        "--env", default="three_ring", help="suite task (walker_walk, three_ring, ...) or Gymnasium id"
    )
    run.add_argument("--preset", help="tiny (CPU), small, dmc (DreamerV3's DMC configuration), paper (the "
                     "MD paper's table), dmc-proprio-cpu (docs/dmc_proprio_cpu.md); default: tiny, for a "
                     "sweep over DMC tasks each algo's own, over --suite dmc-proprio-cpu that suite's")
    run.add_argument("--steps", type=_env_steps,
                     help="budget in env steps (frames after action repeat): 20000, 2e4, 20k or 1M")
    run.add_argument("--seed", type=int, help="run seed (default 0)")
    run.add_argument("--device", help="auto, cpu, cuda or cuda:N (default auto)")
    run.add_argument("--obs", help="observation type: pixels, proprio (DMC), state (Three-Ring)")
    run.add_argument("--out", help="run directory (default results/runs/<suite>/<algo>/<task>/seed_<k>)")
    run.add_argument(
        "--set",
        nargs="+",
        action="extend",
        metavar="KEY=VALUE",
        help="config overrides, e.g. --set agent.actor_critic.horizon=10 run.train_ratio=256 (--dry-run "
        "prints every key)",
    )
    run.add_argument("--dry-run", action="store_true", help="print the resolved config and exit")
    run.add_argument("--restart", action="store_true",
                     help="start the run over from step 0; its old files move to <out>/restarted-<time>/")
    run.add_argument("--wandb", action="store_true", help="also log to Weights & Biases (needs wandb)")
    run.set_defaults(func=_cmd_run)

    evaluate = sub.add_parser("eval", help="evaluate a run's checkpoint (mean and std of the return)")
    evaluate.add_argument("run_dir", help="run directory (the --out of md-bench run)")
    evaluate.add_argument("--episodes", type=int, help="episodes (default: the run's run.eval_episodes)")
    evaluate.add_argument("--checkpoint", default="latest", help="latest (default) or a checkpoint directory")
    evaluate.add_argument("--video", action="store_true", help="write a video of the first episode (videos/)")
    evaluate.add_argument("--sample", action="store_true", help="sample actions instead of the policy's mode")
    evaluate.add_argument("--seed", type=int, help="evaluation seed (default: the loop's seed at that step)")
    evaluate.add_argument("--device", default="auto", help="auto, cpu, cuda or cuda:N (default auto)")
    evaluate.set_defaults(func=_cmd_eval)

    from md_bench.analysis import commands as analysis_commands
    from md_bench.launch import commands as launch_commands

    launch_commands.add_sweep_arguments(run)
    launch_commands.register(sub)
    analysis_commands.register(sub)
    from md_bench.study import commands as study_commands

    study_commands.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    if argv is None:  # the console script: a stop signal while `md-bench run` starts is held (docs/runs.md)
        from md_bench.startup_signals import hold_while_starting

        hold_while_starting(sys.argv[1:])
    import md_envs

    parser = _parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (UserError, md_envs.UnknownEnvError) as error:
        print(f"md-bench: error: {error}", file=sys.stderr)
        return EXIT_USER_ERROR
    except OSError as error:  # a path that cannot be written or read (read-only, a file, missing)
        print(f"md-bench: error: {_os_error(error)}", file=sys.stderr)
        return EXIT_USER_ERROR


def _os_error(error: OSError) -> str:
    """``PATH: Permission denied`` (the path first, as for damaged files), or the error's first line."""
    reason = error.strerror or first_line(error)
    if error.filename is None:
        return reason
    return f"{error.filename}: {reason}" + (f" ({error.filename2})" if error.filename2 else "")


if __name__ == "__main__":
    sys.exit(main())
