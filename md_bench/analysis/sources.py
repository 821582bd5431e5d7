"""What SOURCE means (`paper`, a results tree, a tidy CSV, a DreamerV3 scores file); several read as one.

Per-episode curves (scores files, and a run's `scores.csv` with `--curve train`) are binned into env-step
windows before anything else (`align.bin_points`). A seed of a file source is complete when it ends within
a tolerance of the longest seed of its method and task. Methods keep their ids as keys; `--label OLD=NEW`
gives a display name, `--label N:OLD=NEW` renames a method of the N-th SOURCE (the way to put two methods
of the same name, e.g. one's own DreamerV3 and the published one, side by side), and a method name that
two sources share is an error naming both.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from md_bench.analysis.align import bin_points, median_spacing, steps_text
from md_bench.analysis.curves import read_scores_json, read_tidy_csv
from md_bench.analysis.labels import PAPER_METHODS, Label, Names, order_methods
from md_bench.analysis.rundirs import CURVE_FILES, CURVES, describe_code, describe_curve, load_results_tree
from md_bench.errors import UserError

__all__ = [
    "DEFAULT_BIN",
    "PAPER",
    "TOLERANCE",
    "CurveSource",
    "SourceSet",
    "default_curve",
    "load_curves",
    "load_sources",
    "parse_tasks",
    "resolve_method",
    "source_kind",
]

PAPER = "paper"
DEFAULT_BIN = 10_000.0  # env steps per window of per-episode curves
TOLERANCE = 0.01  # a file's seed is complete within this fraction of its longest seed (or one bin)
_ALLOWED = (
    "'paper', a results directory of runs, a .csv file (algo,task,seed,step,return) "
    "or a .json/.json.gz DreamerV3 scores file"
)


@dataclass
class CurveSource:
    """Learning curves plus what was included or left out, each task's budget, and which curve they are."""

    label: str
    curves: pd.DataFrame
    notes: list[str] = field(default_factory=list)
    budgets: dict[str, float] = field(default_factory=dict)
    curve_text: str = ""
    bin_width: float = 0.0  # env steps per window when per-episode points were binned, else 0


@dataclass
class SourceSet:
    """Several SOURCEs as one set of methods: curves of the curve sources, and where each method is from."""

    specs: list[str]
    curves: pd.DataFrame | None  # None when `paper` is the only source
    names: Names
    origin: dict[str, str]  # method id -> the SOURCE it comes from
    notes: list[str] = field(default_factory=list)
    budgets: dict[str, float] = field(default_factory=dict)
    paper_renames: dict[str, str] = field(default_factory=dict)  # the paper's method ids -> new ids
    has_paper: bool = False
    binned: dict[str, float] = field(default_factory=dict)  # method id -> bin width of its binned curves

    def methods(self) -> list[str]:
        """Every method id, in the paper's order then alphabetically."""
        return order_methods(list(self.origin))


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


def default_curve(kinds: list[str]) -> str:
    """Training episodes when a DreamerV3 scores file (training-episode returns) is among the sources."""
    return "train" if "scores" in kinds else "eval"


def _split_partial(
    curves: pd.DataFrame, include_partial: bool, width: float | None
) -> tuple[pd.DataFrame, list[str]]:
    """Partial seeds of a file source (it has no run status).

    A seed is partial if it ends more than a tolerance before the longest seed of its method and task: the
    larger of TOLERANCE of that seed's last step and one bin (`width`; unbinned: the median logged spacing).
    """
    last = curves.groupby(["algo", "task", "seed"])["step"].max()
    short = []
    for (algo, task), group in last.groupby(level=["algo", "task"]):
        spacing = width or median_spacing(curves[(curves["algo"] == algo) & (curves["task"] == task)])
        tolerance = max(TOLERANCE * group.max(), spacing)
        short += [key for key, v in group.items() if v < group.max() - tolerance]
    if not short:
        return curves, []
    listing = "; ".join(f"{a}/{t}/seed {s} (ends at {last[(a, t, s)]:g})" for a, t, s in short)
    rule = f"more than max({TOLERANCE:.0%} of the longest seed, one bin or logged spacing) short"
    if include_partial:
        return curves, [f"partial seeds ({rule}) included (--include-partial): {listing}"]
    keys = pd.MultiIndex.from_frame(curves[["algo", "task", "seed"]])
    kept = curves[~keys.isin(short)].reset_index(drop=True)
    return kept, [f"partial seeds ({rule}) excluded (pass --include-partial to include them): {listing}"]


def fixed_spacing(curves: pd.DataFrame) -> float | None:
    """The spacing when every seed logs one point every d env steps (the same d for all), else None."""
    gaps = curves.groupby(["algo", "task", "seed"])["step"].diff().dropna().to_numpy(float)
    if gaps.size == 0 or gaps.min() <= 0:
        return None
    d = float(np.median(gaps))
    return d if np.allclose(gaps, d, rtol=1e-6, atol=1e-6) else None


def describe_points(curves: pd.DataFrame) -> str:
    """What the file's points are: fixed-interval (spacing, first step) or irregular, one per episode."""
    d = fixed_spacing(curves)
    first = curves.groupby(["algo", "task", "seed"])["step"].min()
    start = steps_text(float(first.iloc[0])) if first.nunique() == 1 else "varying steps"
    if d is not None:
        return f"fixed-interval points, one every {steps_text(d)} env steps from {start}"
    gaps = curves.groupby(["algo", "task", "seed"])["step"].diff().dropna()
    return (
        f"irregular points, {len(curves):,} in all (median gap {steps_text(float(gaps.median()))} env steps)"
        if len(gaps)
        else "one point per seed"
    )


def _bin_text(width: float) -> str:
    return (
        f"binned into {steps_text(width)}-env-step windows (--bin): a point at step t is the mean return "
        f"of the episodes that ended in (t - {steps_text(width)}, t], read at t in the tables (never before "
        f"its episodes ended) and drawn at t - {steps_text(width / 2)}, the window's centre, in the figures"
    )


def _cut(curves: pd.DataFrame, tasks: tuple[str, ...] | None, max_steps: float | None) -> pd.DataFrame:
    """Rows of ``tasks`` (all when None) at env steps <= ``max_steps`` (all when None)."""
    keep = pd.Series(True, index=curves.index)
    if tasks is not None:
        keep &= curves["task"].isin(tasks)
    if max_steps is not None:
        keep &= curves["step"] <= max_steps
    return curves[keep].reset_index(drop=True)


def parse_tasks(text: str) -> tuple[str, ...]:
    """``--tasks``: a comma list of task names, or a suite name (md_envs.suites) for its tasks."""
    from md_envs.suites import SUITES

    if text in SUITES:
        return tuple(spec.task for spec in SUITES[text])
    tasks = tuple(t.strip() for t in text.split(",") if t.strip())
    if not tasks:
        raise UserError(
            f"--tasks: a comma list of tasks or a suite ({', '.join(SUITES)}) expected, got {text!r}"
        )
    return tasks


def load_curves(
    spec: str,
    include_partial: bool = False,
    curve: str = "eval",
    bin_steps: float = DEFAULT_BIN,
    tasks: tuple[str, ...] | None = None,
    max_steps: float | None = None,
) -> CurveSource:
    """Learning curves from SOURCE (not `paper`, which holds tables, not curves).

    `bin_steps` (0 = none) bins the per-episode curves: scores files, and run directories' `scores.csv`.
    `tasks` and `max_steps` (`--tasks`, `--max-steps`) keep those tasks and the points up to that env step,
    before completeness is judged: a published 1M-step curve cut at 50k sits beside 50k runs as complete.
    """
    kind = source_kind(spec)
    if kind == PAPER:
        raise UserError(
            "paper: the paper ships tables, not learning curves; give a results directory, "
            "a .csv or a .json/.json.gz scores file"
        )
    if curve not in CURVE_FILES:
        raise UserError(f"--curve must be one of {', '.join(CURVES)}, got {curve!r}")
    if bin_steps < 0:
        raise UserError(f"--bin must be >= 0 env steps (0 = no binning), got {bin_steps:g}")
    if kind == "tree":
        curves, notes, budgets, runs = load_results_tree(Path(spec), include_partial, curve)
        curves = _cut(curves, tasks, max_steps)
        budgets = {
            t: b if max_steps is None else min(b, max_steps)
            for t, b in budgets.items()
            if tasks is None or t in tasks
        }
        text = f"{spec}: {describe_curve(runs, curve)} of each run (--curve {curve})"
        width = 0.0
        if curve == "train" and bin_steps:
            text = f"{text}, one point per episode, {_bin_text(bin_steps)}"
            curves, width = bin_points(curves, bin_steps), bin_steps
        else:
            text = f"{text}, {describe_points(curves)}"
        text += f"; {describe_code(runs, Path(spec))}"
        return CurveSource(spec, curves, notes, budgets, text + "; step = env steps.", width)
    curves = read_tidy_csv(Path(spec)) if kind == "csv" else read_scores_json(Path(spec))
    curves = _cut(curves, tasks, max_steps)
    points = describe_points(curves)
    # Scores files hold training episodes; binned unless they already are fixed-interval points.
    per_episode = kind == "scores" and fixed_spacing(curves) is None
    width = bin_steps if per_episode and bin_steps else None
    curves, notes = _split_partial(curves, include_partial, width)
    if width:
        curves = bin_points(curves, width)
    budgets = {str(t): float(s) for t, s in curves.groupby("task")["step"].max().items()}
    n_runs = curves.groupby(["algo", "task", "seed"]).ngroups
    notes.insert(
        0,
        f"{spec}: {n_runs} runs (seeds x tasks x methods) of {curves['algo'].nunique()} method(s) on "
        f"{curves['task'].nunique()} task(s)",
    )
    if kind == "scores":
        text = f"{spec}: DreamerV3 scores file (training episodes, as that format holds), {points}"
        if per_episode:
            text += f", one per episode; {_bin_text(width) if width else 'not binned (--bin 0)'}"
        else:
            text += " as given (not binned: --bin is for per-episode points)"
    else:
        text = f"{spec}: the returns as given, {points} (a tidy CSV does not record which episodes or policy)"
    text += "; code version: not recorded in the file"
    return CurveSource(spec, curves, notes, budgets, text + "; step = env steps.", float(width or 0.0))


def resolve_method(name: str, methods: list[str], names: Names, what: str = "--reference") -> str:
    """A method id from its id or its display name; a `UserError` listing both otherwise."""
    if name in methods:
        return name
    by_name = [m for m in methods if names(m) == name]
    if len(by_name) == 1:
        return by_name[0]
    listing = ", ".join(m if names(m) == m else f"{m} ({names(m)})" for m in methods)
    raise UserError(f"{what} {name!r} is not a method of the sources (methods: {listing})")


def load_sources(
    specs: list[str],
    labels: list[Label] | tuple[Label, ...] = (),
    include_partial: bool = False,
    curve: str | None = None,
    bin_steps: float = DEFAULT_BIN,
    tasks: tuple[str, ...] | None = None,
    max_steps: float | None = None,
) -> SourceSet:
    """Every SOURCE, renamed by `--label N:OLD=NEW`, checked for clashes, display names from `--label`.

    `tasks` / `max_steps` cut every curve SOURCE (`--tasks`, `--max-steps`; `paper`'s tables are not cut).
    """
    kinds = [source_kind(s) for s in specs]
    curve = curve or default_curve(kinds)
    if max_steps is not None and max_steps <= 0:
        raise UserError(f"--max-steps must be > 0 env steps, got {max_steps:g}")
    loaded: list[CurveSource | None] = [
        None if k == PAPER else load_curves(s, include_partial, curve, bin_steps, tasks, max_steps)
        for s, k in zip(specs, kinds, strict=True)
    ]
    tasks_missing: list[str] = []
    if tasks is not None and any(k != PAPER for k in kinds):
        found = {t for src in loaded if src is not None for t in src.curves["task"].unique()}
        tasks_missing = [t for t in tasks if t not in found]
        if len(tasks_missing) == len(tasks):  # read again, uncut, only to name what there is
            found = {
                t
                for spec, k in zip(specs, kinds, strict=True)
                if k != PAPER
                for t in load_curves(spec, True, curve, 0).curves["task"].unique()
            }
            raise UserError(
                f"--tasks: no curve SOURCE has {', '.join(tasks_missing)}; they have: "
                f"{', '.join(sorted(found)) or 'no tasks'} (or give a suite name, e.g. dmc-proprio-cpu)"
            )
    methods = [
        list(PAPER_METHODS) if src is None else order_methods(list(src.curves["algo"].unique()))
        for src in loaded
    ]
    paper_renames: dict[str, str] = {}
    for label in (lab for lab in labels if lab.source is not None):
        i = label.source - 1
        if not 0 <= i < len(specs):
            raise UserError(
                f"--label {label.source}:{label.old}={label.new}: there are only {len(specs)} SOURCEs "
                "(N counts them from 1)"
            )
        if label.old not in methods[i]:
            raise UserError(
                f"--label {label.source}:{label.old}={label.new}: SOURCE {label.source} ({specs[i]}) has no "
                f"method {label.old!r} (it has: {', '.join(methods[i])})"
            )
        methods[i] = [label.new if m == label.old else m for m in methods[i]]
        src = loaded[i]
        if src is None:
            paper_renames[label.old] = label.new
        else:
            src.curves["algo"] = src.curves["algo"].replace({label.old: label.new})
    origin: dict[str, str] = {}
    for i, spec in enumerate(specs):
        for m in methods[i]:
            if m in origin:
                j = specs.index(origin[m]) + 1
                raise UserError(
                    f"method {m!r} is in two sources, {origin[m]} and {spec}; give one of them another name "
                    f"with --label {j}:{m}=NEW or --label {i + 1}:{m}=NEW (N = the SOURCE's position)"
                )
            origin[m] = spec
    ids = list(origin)
    custom: dict[str, str] = {}
    for label in (lab for lab in labels if lab.source is None):
        custom[resolve_method(label.old, ids, Names(custom), f"--label {label.old}={label.new}:")] = label.new
    names = Names(custom)
    shown: dict[str, str] = {}
    for m in ids:
        if names(m) in shown:
            raise UserError(
                f"methods {shown[names(m)]!r} and {m!r} would both be shown as {names(m)!r}; give one of "
                "them another --label"
            )
        shown[names(m)] = m
    curve_sources = [src for src in loaded if src is not None]
    notes = [n for src in curve_sources for n in src.notes]
    notes += ["Curves: " + src.curve_text for src in curve_sources]
    if tasks is not None or max_steps is not None:
        cut = [
            f"tasks {', '.join(t for t in tasks if t not in tasks_missing)}" if tasks is not None else "",
            f"points at env steps <= {steps_text(max_steps)}" if max_steps is not None else "",
        ]
        notes.append(
            "Cut (--tasks, --max-steps): every curve SOURCE keeps "
            + " and ".join(c for c in cut if c)
            + (f"; no SOURCE has {', '.join(tasks_missing)}" if tasks_missing else "")
            + "."
        )
    if PAPER in kinds:
        notes.append(
            "paper: the paper's printed numbers (results/paper/); the paper does not say whether its curves "
            "are evaluation or training episodes."
        )
    budgets: dict[str, float] = {}
    for src in curve_sources:
        for task, b in src.budgets.items():
            budgets[task] = max(budgets.get(task, 0.0), b)
    binned = {
        m: src.bin_width for src, ms in zip(loaded, methods, strict=True) if src is not None and src.bin_width
        for m in ms
    }
    return SourceSet(
        specs=list(specs),
        curves=pd.concat([s.curves for s in curve_sources], ignore_index=True) if curve_sources else None,
        names=names,
        origin=origin,
        notes=notes,
        budgets=budgets,
        paper_renames=paper_renames,
        has_paper=PAPER in kinds,
        binned=binned,
    )
