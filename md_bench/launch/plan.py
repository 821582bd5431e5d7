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
from md_bench.errors import DamagedFile, UserError
from md_bench.launch.lock import Holder, holder
from md_bench.training.config import ExperimentConfig, reference_preset, resolve_config
from md_bench.training.run_dir import (
    RunDir,
    atomic_write_text,
    check_same_config,
    default_run_dir,
    restart_remedy,
)

__all__ = [
    "MANIFEST_DIR",
    "PlannedRun",
    "RunSpec",
    "checked_meta",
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


#: The most seeds a count may ask for: more is a typo (and ``range(4294967297)`` as a list is a MemoryError).
MAX_SEED_COUNT = 10_000
SEED_LIMIT = 2**32  # run.seed is in 0..2**32-1 (numpy's seed range)


def parse_seeds(text: str) -> list[int]:
    """``5`` means seeds 0..4 (a count); ``0,3,4`` (any comma) means exactly those seeds."""
    try:
        if "," in text:
            seeds = [int(item) for item in parse_list(text)]
        else:
            count = int(text)
            if count < 1:
                raise ValueError(text)
            if count > MAX_SEED_COUNT:
                raise UserError(f"--seeds {text}: a count of at most {MAX_SEED_COUNT} seeds, or a comma list")
            seeds = list(range(count))
    except ValueError:
        raise UserError(f"--seeds takes a count (5 = seeds 0..4) or a comma list (0,3,4), "
                        f"got {text!r}") from None
    if not seeds or any(not 0 <= seed < SEED_LIMIT for seed in seeds):
        raise UserError(f"--seeds must name seeds in 0..2**32-1, got {text!r}")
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
    meta = checked_meta(run)
    _check_same_config(spec, meta)
    status = meta.get("status")
    if status == "done":
        return PlannedRun(spec, "done", int(meta.get("env_steps", spec.budget)))
    run.check_checkpoint(meta)  # steps recorded but no checkpoint: refused, never restarted from 0
    if status == "failed":
        return PlannedRun(spec, "retry" if retry_failed else "failed", checkpoint_steps(spec.out),
                          error=meta.get("error"))
    return PlannedRun(spec, "resume", checkpoint_steps(spec.out))


#: run.json fields a sweep reads, and the types they must have (anything else is a damaged file).
_META_TYPES: dict[str, tuple[type, ...]] = {"config": (dict,), "env_steps": (int,), "budget": (int,),
                                             "status": (str,), "checkpoint_env_steps": (int, type(None))}
_TYPE_WORDS = {dict: "an object", int: "a whole number", str: "a string", type(None): "null"}


def checked_meta(run: RunDir) -> dict[str, Any]:
    """run.json of ``run`` with the fields a sweep reads type-checked (``DamagedFile`` naming the field)."""
    meta = run.read_meta()
    for key, types in _META_TYPES.items():
        value = meta.get(key)
        if key in meta and (not isinstance(value, types) or isinstance(value, bool)):
            wanted = " or ".join(_TYPE_WORDS[t] for t in types)
            raise DamagedFile(run.run_json, f"{key} is {json.dumps(value)[:40]}, not {wanted}",
                              restart_remedy(run.path))
    return meta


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


#: Fields of a manifest's run and their types.
_MANIFEST_TYPES: dict[str, type] = {"algo": str, "task": str, "suite": str, "seed": int, "budget": int,
                                    "dir": str}


def read_manifests(root: Path) -> list[dict[str, Any]]:
    """Every planned run recorded under ``<root>/.sweeps/``.

    A file that is not JSON is skipped (a sweep writes it atomically, so it was not written by one); a run
    entry with a missing or wrong-typed field (a seed that is not a whole number) is a ``DamagedFile``.
    """
    runs: list[dict[str, Any]] = []
    for path in sorted((Path(root) / MANIFEST_DIR).glob("*.json")):
        try:
            entries = json.loads(path.read_text())["runs"]
        except (OSError, ValueError, KeyError, TypeError):
            continue
        for entry in entries if isinstance(entries, list) else [None]:
            bad = next((k for k, t in _MANIFEST_TYPES.items() if not isinstance(entry, dict)
                        or not isinstance(entry.get(k), t) or isinstance(entry.get(k), bool)), None)
            if bad is not None:
                value = json.dumps(entry.get(bad) if isinstance(entry, dict) else entry)[:40]
                raise DamagedFile(path, f"a run's {bad} is {value}; delete the file, the next sweep "
                                  "rewrites it")
            if not 0 <= entry["seed"] < SEED_LIMIT:
                raise DamagedFile(path, f"a run's seed {entry['seed']} is not in 0..2**32-1; delete the "
                                  "file, the next sweep rewrites it")
            runs.append(entry)
    return runs
