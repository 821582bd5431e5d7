"""What SOURCE means: `paper`, a results tree of run directories, a tidy CSV, or a DreamerV3 scores file."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from md_bench.analysis.align import median_spacing
from md_bench.analysis.curves import read_scores_json, read_tidy_csv
from md_bench.analysis.rundirs import CURVE_FILES, load_results_tree
from md_bench.errors import UserError

__all__ = ["PAPER", "CurveSource", "load_curves", "source_kind"]

PAPER = "paper"
_ALLOWED = (
    "'paper', a results directory of runs, a .csv file (algo,task,seed,step,return) "
    "or a .json/.json.gz DreamerV3 scores file"
)


@dataclass
class CurveSource:
    """Learning curves plus what was included or left out, and each task's budget in env steps."""

    label: str
    curves: pd.DataFrame
    notes: list[str] = field(default_factory=list)
    budgets: dict[str, float] = field(default_factory=dict)


def source_kind(spec: str) -> str:
    """`paper`, `tree`, `csv` or `scores`; anything else is a `UserError`."""
    if spec == PAPER:
        return PAPER
    path = Path(spec)
    if not path.exists():
        raise UserError(f"{spec}: no such file or directory; SOURCE is {_ALLOWED}")
    if path.is_dir():
        return "tree"
    name = path.name.lower()
    if name.endswith(".csv"):
        return "csv"
    if name.endswith((".json", ".json.gz")):
        return "scores"
    raise UserError(f"{spec}: unknown kind of source; SOURCE is {_ALLOWED}")


def _split_partial(curves: pd.DataFrame, include_partial: bool) -> tuple[pd.DataFrame, list[str]]:
    """Partial seeds of a file source (it has no run status).

    A seed is partial if it ends more than one logged spacing before the longest seed of its method and task.
    """
    last = curves.groupby(["algo", "task", "seed"])["step"].max()
    short = []
    for (algo, task), group in last.groupby(level=["algo", "task"]):
        spacing = median_spacing(curves[(curves["algo"] == algo) & (curves["task"] == task)])
        short += [key for key, v in group.items() if v < group.max() - spacing]
    if not short:
        return curves, []
    listing = "; ".join(f"{a}/{t}/seed {s} (ends at {last[(a, t, s)]:g})" for a, t, s in short)
    if include_partial:
        return curves, [f"partial seeds included (--include-partial): {listing}"]
    keys = pd.MultiIndex.from_frame(curves[["algo", "task", "seed"]])
    kept = curves[~keys.isin(short)].reset_index(drop=True)
    return kept, [f"partial seeds excluded (pass --include-partial to include them): {listing}"]


def load_curves(spec: str, include_partial: bool = False, curve: str = "eval") -> CurveSource:
    """Learning curves from SOURCE (not `paper`, which holds tables, not curves)."""
    kind = source_kind(spec)
    if kind == PAPER:
        raise UserError(
            "paper: the paper ships tables, not learning curves; give a results directory, "
            "a .csv or a .json/.json.gz scores file"
        )
    if curve not in CURVE_FILES:
        raise UserError(f"--curve must be one of {', '.join(CURVE_FILES)}, got {curve!r}")
    if kind == "tree":
        curves, notes, budgets = load_results_tree(Path(spec), include_partial, curve)
        notes.append(f"Curves: {CURVE_FILES[curve][0]} of each run (--curve {curve}); step = env steps.")
        return CurveSource(spec, curves, notes, budgets)
    curves = read_tidy_csv(Path(spec)) if kind == "csv" else read_scores_json(Path(spec))
    curves, notes = _split_partial(curves, include_partial)
    budgets = {str(t): float(s) for t, s in curves.groupby("task")["step"].max().items()}
    n_runs = curves.groupby(["algo", "task", "seed"]).ngroups
    notes.insert(
        0, f"{spec}: {n_runs} runs ({curves['algo'].nunique()} methods, {curves['task'].nunique()} tasks)"
    )
    return CurveSource(spec, curves, notes, budgets)
