"""``md-bench status``: every run under a results directory, how far it got, and what state it is in.

States: ``running`` (a live process holds its lock; its env steps are the latest logged step),
``done``, ``failed`` (run.json says why), ``stopped`` (not finished, and only its small files are there:
no checkpoint, no replay, e.g. a partial run committed to git; it cannot resume, ``--restart`` trains it
again), ``pending`` (planned by a sweep but not started, or started and
not finished with nobody holding it: the next sweep resumes it from its checkpoint), ``corrupt`` (run.json
does not read, or is missing beside a run's logs or checkpoint, or it records a checkpoint that is not
there; left out of the totals, and the command exits with code 2 after naming the file). Runs a sweep
planned that have no directory yet come from the sweep's record in ``<results>/.sweeps/``.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from md_bench.errors import DamagedFile, UserError
from md_bench.launch.lock import holder
from md_bench.launch.plan import read_manifests
from md_bench.training.run_dir import LOCK_FILE, LOGS, RESTART_PREFIX, RunDir

__all__ = ["RunStatus", "collect_status", "format_status"]

STATES = ("done", "running", "pending", "stopped", "failed", "corrupt")
_MARKERS = {"run.json", LOCK_FILE, *LOGS}
_NOTE_WIDTH = 60


@dataclass(frozen=True)
class RunStatus:
    """One row of the status table (``error``: the full one-line error of a corrupt run)."""

    suite: str
    algo: str
    task: str
    seed: int
    env_steps: int
    budget: int
    last_eval: float | None
    state: str
    note: str = ""
    error: str = ""


def _last_eval(run_dir: Path) -> tuple[int, float | None]:
    try:
        with open(run_dir / "eval.csv", newline="") as handle:
            rows = list(csv.DictReader(handle))
        return int(rows[-1]["step"]), float(rows[-1]["return"])
    except (OSError, IndexError, KeyError, ValueError, TypeError):
        return 0, None


def _int(value: Any) -> int:
    try:
        return int(value or 0)
    except (TypeError, ValueError):
        return 0


def _one(run_dir: Path, root: Path, planned: dict[str, Any] | None) -> RunStatus | None:
    run = RunDir(run_dir)
    found = holder(run_dir)
    if not run.exists() and found is None and planned is None and not run.run_files():
        return None  # a lock left by a start that never began, outside any sweep: not a run
    meta: dict[str, Any] = {}
    damage: DamagedFile | None = None
    try:
        run.check_run_json()  # a run's logs or checkpoint without run.json: corrupt, as a rerun refuses it
        if run.exists():
            meta = run.read_meta()
            if meta.get("status") != "done" and not _small_files_only(run, meta):
                run.check_checkpoint(meta)  # a finished run needs no checkpoint (deleting it saves disk)
    except DamagedFile as error:
        damage = error
    parts = run_dir.relative_to(root).parts
    guess = dict(zip(("suite", "algo", "task"), parts[-4:-1], strict=True)) if len(parts) >= 4 else {}
    recorded = {k: meta[k] for k in ("suite", "algo", "task", "seed") if k in meta}
    info = {**guess, **(planned or {}), **recorded}
    seed = _int(info.get("seed", parts[-1].removeprefix("seed_") if parts[-1].startswith("seed_") else -1))
    budget = _int(meta.get("budget") or (planned or {}).get("budget"))
    eval_step, last_eval = _last_eval(run_dir)
    status = meta.get("status")
    error = ""
    if damage is not None:
        steps = run.checkpoint_steps()
        state, note, error = "corrupt", f"{damage.path.name}: {damage.problem}", str(damage)
    elif found is not None:
        steps = max(run.last_logged_step(), eval_step, run.checkpoint_steps(), _int(meta.get("env_steps")))
        state, note = "running", f"on {found.describe()}"
    elif status == "done":
        state, steps, note = "done", _int(meta.get("env_steps") or budget), _guard_note(meta)
    elif status == "failed":
        state, steps, note = "failed", run.checkpoint_steps(), str(meta.get("error") or "")
    elif _small_files_only(run, meta):
        steps = max(run.last_logged_step(), eval_step, _int(meta.get("env_steps")))
        state, note = "stopped", "small files only (no checkpoint, no replay): --restart trains it again"
    else:
        steps = run.checkpoint_steps()
        state, note = "pending", (f"resumes from {steps} env steps" if meta else "not started")
    names = [str(info.get(k, "?")) for k in ("suite", "algo", "task")]
    return RunStatus(*names, seed, steps, budget, last_eval, state, note, error)


def _guard_note(meta: dict[str, Any]) -> str:
    """A finished run's guard lines (run.json ``guard_notes``) shortened for the note column."""
    notes = meta.get("guard_notes") or []
    if not isinstance(notes, list) or not notes:
        return ""
    return "guard: " + "; ".join(str(n).split(":")[0] for n in notes)


def _small_files_only(run: RunDir, meta: dict[str, Any]) -> bool:
    """An unfinished run with logs but neither checkpoint nor replay: a copy of its small files.

    Git keeps those of partial runs too; it is not a damaged run, though a rerun still refuses it (there is
    nothing to resume from).
    """
    if not meta or meta.get("status") in ("done", "failed"):
        return False
    replay = run.path / "replay"
    return (not run.checkpoint.exists() and not run.checkpoint_old.exists()
            and not (replay.exists() and any(replay.iterdir())))


def _archived(path: Path, root: Path) -> bool:
    return any(part.startswith(RESTART_PREFIX) for part in path.relative_to(root).parts)


def _run_dirs(root: Path) -> set[Path]:
    """Directories with a run.json, a lock, a log or a checkpoint (one walk; logs alone are a damaged run)."""
    found = set()
    for path in root.rglob("*"):
        if path.name in _MARKERS:
            found.add(path.parent)
        elif path.name == "state.json" and path.parent.name in ("checkpoint", "checkpoint.old"):
            found.add(path.parent.parent)
    return found


def collect_status(root: Path) -> list[RunStatus]:
    """The status of every run directory under ``root`` and of every planned run without one."""
    root = Path(root)
    if not root.is_dir():
        raise UserError(f"results directory {str(root)!r} does not exist; give the --results of a sweep "
                        "(default results/runs)")
    planned = {run["dir"]: run for run in read_manifests(root)}
    dirs = {d for d in _run_dirs(root) if d != root and not _archived(d, root)}
    rows = [_one(d, root, planned.get(str(d.relative_to(root)))) for d in dirs]
    seen = {str(d.relative_to(root)) for d in dirs}
    for rel, run in planned.items():
        if rel not in seen:
            rows.append(RunStatus(run["suite"], run["algo"], run["task"], int(run["seed"]), 0,
                                  int(run["budget"]), None, "pending", "not started"))
    return sorted((r for r in rows if r is not None), key=lambda r: (r.suite, r.algo, r.task, r.seed))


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
    counted = [r for r in rows if r.state != "corrupt"]  # their files do not say how far they got
    done_steps, all_steps = sum(r.env_steps for r in counted), sum(r.budget for r in counted)
    share = f" ({100 * done_steps / all_steps:.0f}%)" if all_steps else ""
    states = ", ".join(f"{counts[s]} {s}" for s in STATES if counts[s])
    lines += ["", f"totals: {len(rows)} runs: {states}; env steps {done_steps:,}/{all_steps:,}{share}"]
    lines += [f"failed: {r.algo}/{r.task}/seed_{r.seed}: {r.note}" for r in rows if r.state == "failed"]
    return "\n".join(lines)
