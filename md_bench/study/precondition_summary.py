"""The precondition of each study run, saved beside its logs and tabled in the level's summary.

The check (md_bench/study/precondition.py) needs the run's final checkpoint and replay chunks, which are
never committed; its result is saved once as ``precondition.json`` in the run directory (a few KB, committed
with the run's small files), so a clone rebuilds the tables from that file alone.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["PRECONDITION_FILE", "precondition_line", "precondition_markdown", "precondition_of"]

PRECONDITION_FILE = "precondition.json"


def precondition_of(run_dir: Path, env_steps: int) -> dict[str, Any] | None:
    """The run's precondition at its final checkpoint (``env_steps``): the saved file, or computed.

    None where neither a saved file of that step nor a checkpoint with replay chunks and state
    observations exists (e.g. the committed ``cpu`` runs, trained before the check existed).
    """
    from md_bench.errors import DamagedFile, UserError

    path = Path(run_dir) / PRECONDITION_FILE
    if path.exists():
        try:
            saved = json.loads(path.read_text(encoding="utf-8"))
        except ValueError:
            raise DamagedFile(path, "not valid JSON", "delete it to recompute it from the checkpoint"
                              ) from None
        if isinstance(saved, dict) and saved.get("env_step") == env_steps:
            return saved
    if not (Path(run_dir) / "checkpoint").exists() or not (Path(run_dir) / "replay").exists():
        return None
    from md_bench.atomic import write_atomic
    from md_bench.study.precondition import as_dict, check_run

    try:
        result = check_run(Path(run_dir))
    except UserError as error:  # pixels, the disk store: the check does not apply to this run
        print(f"precondition: {run_dir}: {error}")
        return None
    if result is None or result.env_step != env_steps:
        return None
    data = as_dict(result)
    write_atomic(path, json.dumps(data, indent=1, sort_keys=True) + "\n")
    return data


def _diff(means: dict[str, Any]) -> str:
    est, lo, hi = (float("nan") if v is None else float(v) for v in means["diff21"])
    return "-" if not math.isfinite(est) else f"{est:+.3f} [{lo:+.3f}, {hi:+.3f}]"


def precondition_markdown(items: Sequence[tuple[str, dict[str, Any]]]) -> list[str]:
    """Markdown lines: one row per run (name, saved precondition) and how many pass."""
    if not items:
        return []
    lines = ["## The precondition at each run's final checkpoint", "",
             "Whether the world model and critic know the structure MD's generator needs (`md-bench study "
             "precondition`, docs/study.md): ring 2 - ring 1 of the reward head and of the critic V over "
             "replay posteriors and over scripted-expert states (mean [95% episode-cluster bootstrap CI]), "
             "and open-loop pushes at gateway 1->2 (model crossings / true crossings) and at closed walls "
             "(model leaks / true stops).", "",
             "| run | env step | reward, replay | V, replay | reward, expert | V, expert | gateway pushes | "
             "wall pushes | verdict |", "|---|---|---|---|---|---|---|---|---|"]
    for name, data in items:
        lines.append(
            f"| {name} | {data['env_step']:,} | {_diff(data['reward']['replay'])} | "
            f"{_diff(data['value']['replay'])} | {_diff(data['reward']['expert'])} | "
            f"{_diff(data['value']['expert'])} | {data['push_model']} / {data['push_true']} | "
            f"{data['wall_model']} / {data['wall_true']} | {'pass' if data['passed'] else 'FAIL'} |")
    passed = sum(bool(data["passed"]) for _, data in items)
    lines += ["", f"{passed} of {len(items)} runs pass every check.", ""]
    return lines


def precondition_line(items: Sequence[tuple[str, dict[str, Any]]]) -> str:
    """One sentence for a result's headline: how many runs pass the precondition, and which fail."""
    if not items:
        return ""
    failed = [name for name, data in items if not data["passed"]]
    tail = f"; failing: {', '.join(failed)}" if failed else ""
    return (f"Precondition at each run's final checkpoint: {len(items) - len(failed)} of {len(items)} runs "
            f"pass every check{tail}.")
