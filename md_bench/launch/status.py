"""``md-bench status``: every run under a results directory, how far it got, and what state it is in.

States: ``running`` (a live process holds its lock), ``done``, ``failed`` (run.json says why), ``pending``
(planned by a sweep but not started, or started and not finished with nobody holding it: the next sweep
resumes it from its checkpoint). Runs a sweep planned that have no directory yet come from the sweep's
record in ``<results>/.sweeps/``.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from md_bench.errors import UserError
from md_bench.launch.lock import holder
from md_bench.launch.plan import checkpoint_steps, read_manifests

__all__ = ["RunStatus", "collect_status", "format_status"]

STATES = ("done", "running", "pending", "failed")
_NOTE_WIDTH = 60


@dataclass(frozen=True)
class RunStatus:
    """One row of the status table."""

    suite: str
    algo: str
    task: str
    seed: int
    env_steps: int
    budget: int
    last_eval: float | None
    state: str
    note: str = ""


def _last_eval(run_dir: Path) -> tuple[int, float | None]:
    try:
        with open(run_dir / "eval.csv", newline="") as handle:
            rows = list(csv.DictReader(handle))
        return int(rows[-1]["step"]), float(rows[-1]["return"])
    except (OSError, IndexError, KeyError, ValueError):
        return 0, None


def _read_meta(run_dir: Path) -> dict[str, Any]:
    try:
        return json.loads((run_dir / "run.json").read_text())
    except (OSError, ValueError):
        return {}


def _one(run_dir: Path, root: Path, planned: dict[str, Any] | None) -> RunStatus:
    meta = _read_meta(run_dir)
    parts = run_dir.relative_to(root).parts
    guess = dict(zip(("suite", "algo", "task"), parts[-4:-1], strict=True)) if len(parts) >= 4 else {}
    recorded = {k: meta[k] for k in ("suite", "algo", "task", "seed") if k in meta}
    info = {**guess, **(planned or {}), **recorded}
    seed = int(info.get("seed", parts[-1].removeprefix("seed_") if parts[-1].startswith("seed_") else -1))
    budget = int(meta.get("budget") or (planned or {}).get("budget") or 0)
    eval_step, last_eval = _last_eval(run_dir)
    found = holder(run_dir)
    status = meta.get("status")
    if found is not None:
        steps = max(eval_step, checkpoint_steps(run_dir), int(meta.get("env_steps") or 0))
        state, note = "running", f"on {found.describe()}"
    elif status == "done":
        state, steps, note = "done", int(meta.get("env_steps") or budget), ""
    elif status == "failed":
        state, steps, note = "failed", checkpoint_steps(run_dir), str(meta.get("error") or "")
    else:
        steps = checkpoint_steps(run_dir)
        state, note = "pending", (f"resumes from {steps} env steps" if meta else "not started")
    names = [str(info.get(k, "?")) for k in ("suite", "algo", "task")]
    return RunStatus(*names, seed, steps, budget, last_eval, state, note)


def collect_status(root: Path) -> list[RunStatus]:
    """The status of every run directory under ``root`` and of every planned run without one."""
    root = Path(root)
    if not root.is_dir():
        raise UserError(f"results directory {str(root)!r} does not exist; give the --results of a sweep "
                        "(default results/runs)")
    planned = {run["dir"]: run for run in read_manifests(root)}
    dirs = {p.parent for p in root.rglob("run.json")} | {p.parent for p in root.rglob("lock")}
    dirs = {d for d in dirs if d != root}
    rows = [_one(d, root, planned.get(str(d.relative_to(root)))) for d in dirs]
    seen = {str(d.relative_to(root)) for d in dirs}
    for rel, run in planned.items():
        if rel not in seen:
            rows.append(RunStatus(run["suite"], run["algo"], run["task"], int(run["seed"]), 0,
                                  int(run["budget"]), None, "pending", "not started"))
    return sorted(rows, key=lambda r: (r.suite, r.algo, r.task, r.seed))


def _table(header: list[str], rows: list[list[str]], right: set[int]) -> list[str]:
    widths = [max(len(str(c)) for c in column) for column in zip(header, *rows, strict=True)]
    out = []
    for row in [header, *rows]:
        pairs = enumerate(zip(row, widths, strict=True))
        cells = [c.rjust(w) if i in right else c.ljust(w) for i, (c, w) in pairs]
        out.append("  ".join(cells).rstrip())
    return out


def format_status(rows: list[RunStatus], root: Path) -> str:
    """The table ``md-bench status`` prints, the totals per state, and why each failed run failed."""
    if not rows:
        return f"no runs under {root}"
    several_suites = len({r.suite for r in rows}) > 1
    lead = ["suite"] if several_suites else []
    header = [*lead, "algo", "task", "seed", "env steps", "last eval", "state", "note"]
    body = []
    for r in rows:
        last = "-" if r.last_eval is None else f"{r.last_eval:.1f}"
        steps = f"{r.env_steps}/{r.budget}" if r.budget else str(r.env_steps)
        note = r.note if len(r.note) <= _NOTE_WIDTH else r.note[:_NOTE_WIDTH - 3] + "..."
        suite = [r.suite] if several_suites else []
        body.append([*suite, r.algo, r.task, str(r.seed), steps, last, r.state, note])
    right = {len(lead) + 2, len(lead) + 3, len(lead) + 4}
    lines = _table(header, body, right)
    counts = {state: sum(r.state == state for r in rows) for state in STATES}
    done_steps, all_steps = sum(r.env_steps for r in rows), sum(r.budget for r in rows)
    share = f" ({100 * done_steps / all_steps:.0f}%)" if all_steps else ""
    states = ", ".join(f"{counts[s]} {s}" for s in STATES if counts[s])
    lines += ["", f"totals: {len(rows)} runs: {states}; env steps {done_steps:,}/{all_steps:,}{share}"]
    lines += [f"failed: {r.algo}/{r.task}/seed_{r.seed}: {r.note}" for r in rows if r.state == "failed"]
    return "\n".join(lines)
