"""The study's runs go through the sweep machinery of ``md-bench run`` (md_bench.launch).

One run directory per (algo, seed): resumable, skipped once done, never trained twice at once.
"""

from __future__ import annotations

import argparse
import dataclasses
import shlex
from pathlib import Path

from md_bench.config import overlay
from md_bench.launch.commands import add_sweep_arguments, plan_sweep, run_sweep
from md_bench.launch.plan import PlannedRun, RunSpec, expand
from md_bench.launch.plugins import load_plugins
from md_bench.study.three_ring import TASK, StudyBudget
from md_bench.training.run_dir import RunDir, check_same_config

__all__ = ["SweepRequest", "finished", "pending_requests", "plan", "run", "specs", "sweep_command"]


def _seeds_text(seeds: list[int]) -> str:
    """``--seeds`` text for exactly these seeds (a lone number would be a count: ``3,`` is seed 3)."""
    return ",".join(str(s) for s in seeds) + ("," if len(seeds) == 1 else "")


@dataclasses.dataclass
class SweepRequest:
    """What the study asks of the sweep: algos x seeds of a budget and a level's task, in ``runs_root``."""

    budget: StudyBudget
    algos: list[str]
    seeds: list[int]
    runs_root: Path
    extra: list[str] = dataclasses.field(default_factory=list)  # the user's --set, after the budget's
    jobs: int | None = None  # runs at a time (None: the budget's)
    launcher: str = "local"
    gpus_per_run: float | None = None
    cpus_per_run: int | None = None
    retry_failed: bool = False
    task: str = TASK  # the level's suite task

    def __post_init__(self) -> None:
        self.algos, self.seeds, self.extra = list(self.algos), list(self.seeds), list(self.extra or [])
        self.runs_root = Path(self.runs_root)
        if self.jobs is None:
            self.jobs = self.budget.jobs

    def overrides(self) -> list[str]:
        """The budget's overrides, then the user's ``--set`` (later wins)."""
        return [*self.budget.overrides(), *self.extra]

    def namespace(self, dry_run: bool = False) -> argparse.Namespace:
        """The arguments ``md-bench run`` would have parsed for this sweep (its defaults for the rest)."""
        parser = argparse.ArgumentParser(add_help=False)
        parser.add_argument("--env", default=self.task)
        add_sweep_arguments(parser)
        args = parser.parse_args([])
        args.algo = ",".join(self.algos)
        args.env = self.task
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
    return expand(request.algos, [request.task], request.seeds, request.budget.preset, request.overrides(),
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
    args = ["md-bench", "run", "--algo", ",".join(request.algos), "--env", request.task, "--preset",
            request.budget.preset, "--seeds", _seeds_text(request.seeds),
            "--results", str(request.runs_root), "--set", *request.overrides()]
    return shlex.join(args)


def finished(spec: RunSpec) -> bool:
    """Whether the run's run.json says done, e.g. a run whose small files were committed on another machine.

    A done run is never handed to the sweep again. Its config must agree with the study's on every key
    both have (a one-line UserError otherwise); keys a later version of md-bench added or removed do not
    count, so committed runs stay finished when the config grows a field.
    """
    run = RunDir(spec.out)
    if not run.exists():
        return False
    meta = run.read_meta()
    if meta.get("status") != "done":
        return False
    cfg = spec.config()
    saved = overlay(cfg.to_dict(), meta.get("config", {}), keep_extra=False)
    check_same_config(spec.out, saved, cfg, remedy="another --runs")
    return True


def pending_requests(request: SweepRequest) -> list[SweepRequest]:
    """What is left of ``request`` as a list of smaller sweeps, seeds interleaved across the algos.

    Seed k of every algo comes before seed k + 1 of any (in batches of as many seeds as ``jobs`` runs of all
    algos fill; every seed at once when ``jobs`` is None), so a study stopped part-way has paired seeds.
    Finished runs are left out (``finished``).
    """
    todo: dict[int, list[str]] = {}
    for spec in specs(request):
        if not finished(spec):
            todo.setdefault(spec.seed, []).append(spec.algo)
    seeds = [seed for seed in request.seeds if seed in todo]
    per_batch = len(seeds) if request.jobs is None else max(1, request.jobs // len(request.algos))
    out = []
    for start in range(0, len(seeds), max(1, per_batch)):
        groups: dict[tuple[str, ...], list[int]] = {}
        for seed in seeds[start:start + per_batch]:
            groups.setdefault(tuple(todo[seed]), []).append(seed)
        out += [dataclasses.replace(request, algos=list(algos), seeds=group)
                for algos, group in groups.items()]
    return out
