"""A sweep's plan: one run per (algo, task, seed), each in the directory its identity names.

Run directories are ``<results>/<suite>/<algo>/<task>/seed_<k>`` (``default_run_dir``), never a timestamp,
so the same command finds the same runs again; what to do with each follows from what its directory holds.
"""

from __future__ import annotations

import hashlib
import json
import shlex
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import md_envs
from md_bench.errors import UserError
from md_bench.launch.lock import Holder, holder
from md_bench.training.config import ExperimentConfig, reference_preset, resolve_config
from md_bench.training.run_dir import RunDir, atomic_write_text, check_same_config, default_run_dir

__all__ = [
    "MANIFEST_DIR",
    "PlannedRun",
    "RunSpec",
    "checkpoint_steps",
    "classify",
    "expand",
    "parse_list",
    "parse_seeds",
    "read_manifests",
    "resolve_tasks",
    "write_manifest",
]

#: Where a sweep records the runs it planned (so ``status`` can list runs that have not started yet).
MANIFEST_DIR = ".sweeps"

#: What a sweep does with a run, by what its directory holds.
#: new: nothing there yet; resume: started, not finished, not held; done: finished (skipped);
#: failed: failed (skipped unless --retry-failed, then ``retry``); running: held by a live process.
STATES = ("new", "resume", "retry", "done", "failed", "running")


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: what ``md-bench run`` would be called with, and where it writes."""

    algo: str
    task: str
    seed: int
    preset: str
    suite: str
    out: Path
    budget: int
    overrides: tuple[str, ...] = ()

    @property
    def key(self) -> str:
        """``algo/task/seed_k``: how progress lines and tables name the run."""
        return f"{self.algo}/{self.task}/seed_{self.seed}"

    def all_overrides(self) -> list[str]:
        """The overrides with the seed, as the run's config is built from them."""
        return [*self.overrides, f"run.seed={self.seed}"]

    def config(self) -> ExperimentConfig:
        """The run's resolved config (what its run.json records)."""
        return resolve_config(self.algo, self.preset, self.task, self.all_overrides())

    def worker_args(self) -> list[str]:
        """Arguments of ``python -m md_bench.launch.worker`` (the same as ``md-bench run``'s)."""
        args = ["--algo", self.algo, "--env", self.task, "--preset", self.preset, "--seed", str(self.seed),
                "--out", str(self.out)]
        return args + (["--set", *self.overrides] if self.overrides else [])

    def command(self) -> str:
        """The equivalent single-run command, for the dry-run listing and for debugging one run by hand."""
        return shlex.join(["md-bench", "run", *self.worker_args()])


@dataclass(frozen=True)
class PlannedRun:
    """A run and what its directory says about it."""

    spec: RunSpec
    state: str
    env_steps: int = 0
    holder: Holder | None = None
    error: str | None = None

    @property
    def to_launch(self) -> bool:
        """Whether a sweep starts a process for it."""
        return self.state in ("new", "resume", "retry")


def parse_list(text: str | None) -> list[str]:
    """``a,b`` as ``["a", "b"]`` (blanks dropped, order kept, duplicates removed)."""
    items = [item.strip() for item in (text or "").split(",") if item.strip()]
    return list(dict.fromkeys(items))


def parse_seeds(text: str) -> list[int]:
    """``5`` means seeds 0..4 (a count); ``0,3,4`` (any comma) means exactly those seeds."""
    try:
        if "," in text:
            seeds = [int(item) for item in parse_list(text)]
        else:
            count = int(text)
            if count < 1:
                raise ValueError(text)
            seeds = list(range(count))
    except ValueError:
        raise UserError(f"--seeds takes a count (5 = seeds 0..4) or a comma list (0,3,4), "
                        f"got {text!r}") from None
    if not seeds or any(seed < 0 for seed in seeds):
        raise UserError(f"--seeds must name non-negative seeds, got {text!r}")
    return seeds


def resolve_tasks(suite: str | None, tasks: list[str]) -> list[str]:
    """The tasks of a sweep: a suite's (optionally a subset of it), or the tasks named."""
    if suite is None:
        if not tasks:
            raise UserError("a sweep needs tasks: give --suite (dmc20, three-ring) or --tasks a,b")
        return tasks
    try:
        specs = md_envs.suite_tasks(suite)
    except md_envs.UnknownEnvError as error:
        raise UserError(str(error)) from None
    if not tasks:
        return [spec.task for spec in specs]
    names = {spec.task for spec in specs}
    chosen = []
    for name in tasks:
        try:
            task = md_envs.find_task(name).task
        except md_envs.UnknownEnvError:
            task = name
        if task not in names:
            raise UserError(f"task {name!r} is not in suite {suite}; its tasks: {', '.join(sorted(names))}")
        chosen.append(task)
    return list(dict.fromkeys(chosen))


def expand(algos: list[str], tasks: list[str], seeds: list[int], preset: str | None, overrides: list[str],
           root: Path) -> list[RunSpec]:
    """One ``RunSpec`` per (algo, task, seed), in that order; resolving each config checks every name.

    ``preset`` None gives each algo its own reference preset (``reference_preset``: DreamerV3's DMC
    configuration for DreamerV3, the MD paper's table for Mind Dreamer, ...).
    """
    if not algos:
        raise UserError("a sweep needs at least one algo (--algo md,dreamerv3)")
    specs: dict[Path, RunSpec] = {}
    for algo in algos:
        algo_preset = preset or reference_preset(algo)
        for task in tasks:
            for seed in seeds:
                cfg = resolve_config(algo, algo_preset, task, [*overrides, f"run.seed={seed}"])
                out = default_run_dir(cfg, root)
                suite, canonical = out.relative_to(root).parts[:3:2]
                specs.setdefault(out, RunSpec(algo, canonical, seed, algo_preset, suite, out, cfg.run.steps,
                                              tuple(overrides)))
    return list(specs.values())


def checkpoint_steps(run_dir: Path) -> int:
    """Env steps of the run's newest complete checkpoint (what a resume starts from); 0 without one."""
    return RunDir(run_dir).checkpoint_steps()


def _check_same_config(spec: RunSpec, meta: dict[str, Any]) -> None:
    check_same_config(spec.out, meta.get("config", {}), spec.config(), remedy="another --results")


def classify(spec: RunSpec, retry_failed: bool = False) -> PlannedRun:
    """What a sweep does with ``spec``, from its directory (a different config there is a UserError)."""
    found = holder(spec.out)
    run = RunDir(spec.out)
    if found is not None:
        return PlannedRun(spec, "running", checkpoint_steps(spec.out), holder=found)
    if not run.exists():
        return PlannedRun(spec, "new")
    meta = run.read_meta()
    _check_same_config(spec, meta)
    status = meta.get("status")
    if status == "done":
        return PlannedRun(spec, "done", int(meta.get("env_steps", spec.budget)))
    run.check_checkpoint(meta)  # steps recorded but no checkpoint: refused, never restarted from 0
    if status == "failed":
        return PlannedRun(spec, "retry" if retry_failed else "failed", checkpoint_steps(spec.out),
                          error=meta.get("error"))
    return PlannedRun(spec, "resume", checkpoint_steps(spec.out))


def _manifest_name(specs: list[RunSpec]) -> str:
    ident = json.dumps(sorted([s.key, s.preset, *s.overrides] for s in specs))
    return hashlib.sha1(ident.encode()).hexdigest()[:12] + ".json"


def write_manifest(root: Path, specs: list[RunSpec], command: str) -> Path:
    """Record the sweep's runs under ``<root>/.sweeps/`` (one file per distinct sweep, rewritten on rerun)."""
    path = Path(root) / MANIFEST_DIR / _manifest_name(specs)
    runs = [{"algo": s.algo, "task": s.task, "suite": s.suite, "seed": s.seed, "budget": s.budget,
             "dir": str(s.out.relative_to(root))} for s in specs]
    record = {"command": command, "written": time.time(), "runs": runs}
    atomic_write_text(path, json.dumps(record, indent=1) + "\n")
    return path


def read_manifests(root: Path) -> list[dict[str, Any]]:
    """Every planned run recorded under ``<root>/.sweeps/`` (unreadable files are skipped)."""
    runs: list[dict[str, Any]] = []
    for path in sorted((Path(root) / MANIFEST_DIR).glob("*.json")):
        try:
            runs.extend(json.loads(path.read_text())["runs"])
        except (OSError, ValueError, KeyError):
            continue
    return runs
