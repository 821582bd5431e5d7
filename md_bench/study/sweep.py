"""The study's runs go through the sweep machinery of ``md-bench run`` (md_bench.launch).

One run directory per (algo, seed): resumable, skipped once done, never trained twice at once.
"""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

from md_bench.launch.commands import add_sweep_arguments, plan_sweep, run_sweep
from md_bench.launch.plan import PlannedRun, RunSpec, expand
from md_bench.launch.plugins import load_plugins
from md_bench.study.three_ring import TASK, StudyBudget

__all__ = ["SweepRequest", "plan", "run", "specs", "sweep_command"]


def _seeds_text(seeds: list[int]) -> str:
    """``--seeds`` text for exactly these seeds (a lone number would be a count: ``3,`` is seed 3)."""
    return ",".join(str(s) for s in seeds) + ("," if len(seeds) == 1 else "")


class SweepRequest:
    """What the study asks of the sweep: algos x seeds of one budget under ``runs_root``."""

    def __init__(self, budget: StudyBudget, algos: list[str], seeds: list[int], runs_root: Path,
                 extra: list[str] | None = None, jobs: int | None = None, launcher: str = "local",
                 gpus_per_run: float | None = None, cpus_per_run: int | None = None,
                 retry_failed: bool = False):
        self.budget, self.algos, self.seeds = budget, list(algos), list(seeds)
        self.runs_root, self.extra = Path(runs_root), list(extra or [])
        self.jobs = budget.jobs if jobs is None else jobs
        self.launcher, self.gpus_per_run, self.cpus_per_run = launcher, gpus_per_run, cpus_per_run
        self.retry_failed = retry_failed

    def overrides(self) -> list[str]:
        """The budget's overrides, then the user's ``--set`` (later wins)."""
        return [*self.budget.overrides(), *self.extra]

    def namespace(self, dry_run: bool = False) -> argparse.Namespace:
        """The arguments ``md-bench run`` would have parsed for this sweep (its defaults for the rest)."""
        parser = argparse.ArgumentParser(add_help=False)
        parser.add_argument("--env", default=TASK)
        add_sweep_arguments(parser)
        args = parser.parse_args([])
        args.algo = ",".join(self.algos)
        args.env = TASK
        args.preset = self.budget.preset
        args.seed = None
        args.seeds = _seeds_text(self.seeds)
        args.out = None
        args.results = str(self.runs_root)
        args.dry_run = dry_run
        args.jobs, args.launcher = self.jobs, self.launcher
        args.gpus_per_run, args.cpus_per_run = self.gpus_per_run, self.cpus_per_run
        args.retry_failed = self.retry_failed
        return args


def specs(request: SweepRequest) -> list[RunSpec]:
    """Every run of the study and its directory (checks every algo and override; reads no run directory)."""
    load_plugins()
    return expand(request.algos, [TASK], request.seeds, request.budget.preset, request.overrides(),
                  request.runs_root.absolute())


def plan(request: SweepRequest) -> list[PlannedRun]:
    """Every run of the study and its state (checks every algo name; writes nothing)."""
    _, planned = plan_sweep(request.namespace(dry_run=True), request.overrides())
    return planned


def run(request: SweepRequest, dry_run: bool = False) -> int:
    """Run (or with ``dry_run`` list) what is left of the sweep; its exit code (0: every run done)."""
    return run_sweep(request.namespace(dry_run=dry_run), request.overrides())


def sweep_command(request: SweepRequest) -> str:
    """The same sweep as an ``md-bench run`` command line (add --launcher slurm/ray options to it)."""
    args = ["md-bench", "run", "--algo", ",".join(request.algos), "--env", TASK, "--preset",
            request.budget.preset, "--seeds", _seeds_text(request.seeds),
            "--results", str(request.runs_root), "--set", *request.overrides()]
    return shlex.join(args)
