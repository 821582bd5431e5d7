"""Run directories from the training loop: `run.json`, `eval.csv` (`step,return,episodes`), `scores.csv`.

A results tree is any directory; every directory below it (any depth) that holds a `run.json` is a run.
Runs whose status is not `done` are partial: they are left out unless the caller asks for them, and the
notes returned say which were left out, so nothing is dropped silently.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from md_bench.analysis.curves import numeric_column, seed_key, validate_curves
from md_bench.analysis.labels import canonical_task
from md_bench.errors import UserError
from md_bench.logfiles import complete_text

__all__ = [
    "CURVES",
    "CURVE_FILES",
    "Run",
    "code_text",
    "describe_code",
    "describe_curve",
    "find_run_dirs",
    "load_results_tree",
    "read_run",
    "read_run_curve",
]

RUN_STATUSES: tuple[str, ...] = ("running", "done", "failed")
CURVES: tuple[str, ...] = ("eval", "train")
# Which file a curve comes from: evaluation with the mode policy, or every training episode.
CURVE_FILES: dict[str, tuple[str, tuple[str, ...]]] = {
    "eval": ("eval.csv", ("step", "return", "episodes")),
    "train": ("scores.csv", ("step", "return", "length")),
}
# What each curve is when run.json does not say (runs written before it recorded `curves`).
_CURVE_MEANING: dict[str, dict[str, str]] = {
    "eval": {"curve": "evaluation", "policy": "mode"},
    "train": {"curve": "training", "policy": "sampled"},
}


@dataclass(frozen=True)
class Run:
    """What `run.json` says about one run (the fields the analysis needs)."""

    path: Path
    algo: str
    task: str
    seed: str
    status: str
    env_steps: float
    budget: float
    curves: tuple[tuple[str, str, str], ...] = ()  # run.json `curves`: (file, curve kind, policy)
    code: str = ""  # run.json `code` as text (`commit abc1234 (dirty)`, `version 0.1`); "" = unrecorded
    resumes: tuple[tuple[int, str], ...] = ()  # run.json `resumes`: (env step, code text) of each resume

    @property
    def partial(self) -> bool:
        """A run that did not finish (still running, or failed)."""
        return self.status != "done"


def find_run_dirs(root: Path) -> list[Path]:
    """Every directory under `root` (any depth, `root` included) holding a `run.json`.

    Folders `restarted-<time>/` hold what `md-bench run --restart` moved aside (the training layer's
    `RESTART_PREFIX`); they are not runs of their own.
    """
    root = Path(root)
    found = (p.parent for p in root.rglob("run.json"))
    return sorted(d for d in found if not any(p.startswith("restarted-") for p in d.relative_to(root).parts))


def read_run(path: Path) -> Run:
    """Parse and check `run.json` of the run directory `path`."""
    meta_path = Path(path) / "run.json"
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise UserError(f"{meta_path}: not readable JSON ({str(e).splitlines()[0]})") from None
    if not isinstance(meta, dict):
        raise UserError(f"{meta_path}: expected a JSON object")
    missing = [k for k in ("algo", "task", "seed", "status", "env_steps", "budget") if k not in meta]
    if missing:
        raise UserError(f"{meta_path}: missing key(s) {', '.join(missing)}")
    if meta["status"] not in RUN_STATUSES:
        raise UserError(f"{meta_path}: status {meta['status']!r} is not one of {', '.join(RUN_STATUSES)}")
    numbers = {}
    for key in ("env_steps", "budget"):
        try:
            numbers[key] = float(meta[key])
        except (TypeError, ValueError):
            raise UserError(f"{meta_path}: {key} must be a number, got {meta[key]!r}") from None
    recorded = meta.get("curves")
    curves = ()
    if isinstance(recorded, dict):
        curves = tuple(
            (str(name), str(info.get("curve", "")), str(info.get("policy", "")))
            for name, info in recorded.items()
            if isinstance(info, dict)
        )
    resumes = meta.get("resumes")
    return Run(
        path=Path(path),
        algo=str(meta["algo"]),
        task=canonical_task(str(meta["task"])),
        seed=str(meta["seed"]),
        status=meta["status"],
        curves=curves,
        code=code_text(meta.get("code")),
        resumes=tuple(
            (int(r.get("env_step", 0)) if isinstance(r.get("env_step"), int | float) else -1,
             code_text(r.get("code")))
            for r in (resumes if isinstance(resumes, list) else [])
            if isinstance(r, dict)
        ),
        **numbers,
    )


def code_text(code: object) -> str:
    """run.json `code` (`{commit, dirty, version}`) as text; "" where unrecorded (older runs lack it)."""
    if not isinstance(code, dict):
        return ""
    commit, dirty, version = code.get("commit"), code.get("dirty"), code.get("version")
    if isinstance(commit, str) and commit:
        return f"commit {commit[:10]}" + (" (dirty)" if dirty else "")
    return f"version {version}" if isinstance(version, str) and version else ""


def describe_code(runs: list[Run], root: Path) -> str:
    """Which code versions made the runs, and every resume (where and with which code)."""
    counts: dict[str, int] = {}
    for r in runs:
        counts[r.code] = counts.get(r.code, 0) + 1
    parts = [f"{code} ({n} run{'s' if n != 1 else ''})" for code, n in sorted(counts.items()) if code]
    if "" in counts:
        parts.append(f"unrecorded on {counts['']} run{'s' if counts[''] != 1 else ''} (run.json older than "
                     "code versions)")
    text = "code: " + ", ".join(parts)
    resumed = [
        f"{r.path.relative_to(root) if r.path != Path(root) else r.path} at "
        + ", ".join(f"env step {step:,}" + (f" ({code})" if code else "") for step, code in r.resumes)
        for r in runs
        if r.resumes
    ]
    return text + ("; resumed: " + "; ".join(resumed) if resumed else "; no resume recorded")


def describe_curve(runs: list[Run], curve: str) -> str:
    """Which curve of the runs a number comes from: the file, and the episodes and policy behind it.

    From run.json `curves` where the runs record it (saying so), else from what the training loop writes.
    """
    name = CURVE_FILES[curve][0]
    recorded = {(kind, policy) for r in runs for file, kind, policy in r.curves if file == name}
    if recorded:
        parts = sorted(f"{kind} episodes, {policy} policy" for kind, policy in recorded)
        return f"{name} ({' / '.join(parts)}, as run.json records)"
    meaning = _CURVE_MEANING[curve]
    return f"{name} ({meaning['curve']} episodes, {meaning['policy']} policy)"


def read_run_curve(run: Run, curve: str = "eval") -> pd.DataFrame:
    """The run's curve as tidy rows; training episodes that end at the same step are averaged."""
    name, header = CURVE_FILES[curve]
    path = run.path / name
    if not path.is_file():
        raise UserError(f"{run.path}: no {name} (a run directory holds run.json, eval.csv and scores.csv)")
    text = complete_text(path, done=not run.partial)  # a torn last row: refused (done) or left out
    try:
        df = pd.read_csv(io.StringIO(text), dtype=str, keep_default_na=False, na_values=[""],
                         skipinitialspace=True)
    except pd.errors.EmptyDataError:
        raise UserError(f"{path}: empty file; expected the header {','.join(header)}") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as e:
        raise UserError(f"{path}: not a readable CSV file ({str(e).splitlines()[0]})") from None
    missing = [c for c in header if c not in df.columns]
    if missing:
        raise UserError(
            f"{path}: missing column(s) {', '.join(missing)}; expected the header {','.join(header)}"
        )
    if df.empty:
        what = "evaluations" if curve == "eval" else "training episodes"
        raise UserError(f"{path}: no {what} (only the header); the run has not logged any yet")
    df["algo"], df["task"], df["seed"] = run.algo, run.task, run.seed
    if curve == "train":
        # With parallel envs several episodes can end on the same env step: one point per step, their mean.
        steps, returns = numeric_column(df, "step", str(path)), numeric_column(df, "return", str(path))
        df = pd.DataFrame({"step": steps, "return": returns}).groupby("step", as_index=False)["return"].mean()
        df = df.assign(algo=run.algo, task=run.task, seed=run.seed)
    return validate_curves(df, str(path))


def load_results_tree(
    root: Path, include_partial: bool = False, curve: str = "eval"
) -> tuple[pd.DataFrame, list[str], dict[str, float], list[Run]]:
    """Curves of every run under `root`, notes on what was included, the largest budget per task, the runs."""
    dirs = find_run_dirs(root)
    if not dirs:
        raise UserError(f"{root}: no run directories (no run.json at any depth)")
    runs = [read_run(d) for d in dirs]
    seen: dict[tuple[str, str, str], Path] = {}
    for run in runs:
        key = (run.algo, run.task, run.seed)
        if key in seen:
            raise UserError(
                f"{run.path}: same algo={run.algo} task={run.task} seed={run.seed} as {seen[key]}; "
                "keep one of them"
            )
        seen[key] = run.path
    partial = [r for r in runs if r.partial]
    used = runs if include_partial else [r for r in runs if not r.partial]
    notes = [f"{root}: {len(runs)} run directories, {len(runs) - len(partial)} done, {len(partial)} partial"]
    if partial:
        listing = "; ".join(
            f"{r.path.relative_to(root) if r.path != Path(root) else r.path} ({r.status}, "
            f"{r.env_steps:g}/{r.budget:g} steps)"
            for r in partial
        )
        verb = (
            "included (--include-partial)"
            if include_partial
            else "excluded (pass --include-partial to include them)"
        )
        notes.append(f"partial runs {verb}: {listing}")
    if not used:
        raise UserError(f"{root}: all {len(runs)} runs are partial; pass --include-partial to use them")
    frames = [
        read_run_curve(r, curve) for r in sorted(used, key=lambda r: (r.algo, r.task, seed_key(r.seed)))
    ]
    budgets: dict[str, float] = {}
    for r in used:
        budgets[r.task] = max(budgets.get(r.task, 0.0), r.budget)
    data = pd.concat(frames, ignore_index=True)
    return (
        data.sort_values(["algo", "task", "seed", "step"], kind="stable").reset_index(drop=True),
        notes,
        budgets,
        used,
    )
