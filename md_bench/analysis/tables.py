"""The paper's tables as data: a grid of cells (tasks x methods) plus summary rows, with bold/underline marks.

`performance_table` and `threshold_tables` build them from learning curves; `paper.py` loads the paper's own.
Marks follow one rule everywhere: on the values as printed (rounded to the table's decimals), the best
value is bold and the second best underlined, using competition ranking, so tied values share a mark and a
tie for best leaves no second place ("1, 1, 3"). N/A and missing cells are never marked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd

from md_bench.analysis.align import Aligned, align_curves, describe_grids, grids_of, steps_text
from md_bench.analysis.labels import NAMES, Names, order_methods, order_tasks, task_label
from md_bench.analysis.stats import (
    BEST,
    Interval,
    ThresholdSpec,
    bootstrap_hits,
    final_returns,
    hitting_steps,
    key_rng,
    percentile_interval,
    small_n_note,
)
from md_bench.errors import UserError

__all__ = [
    "Cell",
    "Table",
    "mark_table",
    "merge_tables",
    "performance_table",
    "rank_markers",
    "reference_maxima",
    "rename_methods",
    "return_at_hits_tables",
    "return_at_tables",
    "seed_count_note",
    "seeds_per_method",
    "threshold_tables",
]

NAN = float("nan")


@dataclass(frozen=True)
class Cell:
    """One table entry: `status` `ok`, `na` (never reached), `missing` (no data) or `undefined` (no value).

    `undefined` is a cell that can have no value, e.g. a speedup with a hit at step 0; `note` says why and
    it prints as `- (note)`.

    `ci` is a bootstrap interval; `boot` keeps its resampled values (thousands of env steps, +inf = never)
    so the speedup tables can form intervals of ratios from the same resamples.
    """

    value: float = NAN
    std: float | None = None
    marker: str = "none"
    note: str = ""
    status: str = "ok"
    ci: Interval | None = None
    boot: np.ndarray | None = field(default=None, compare=False, repr=False)
    bound: str = ""  # "<=" or ">=": the value is a bound (one side censored at the budget)

    @property
    def ok(self) -> bool:
        """A number is shown (not N/A, not missing)."""
        return self.status == "ok"


MISSING = Cell(status="missing")
# Average rows that merge_tables recomputes over the merged columns instead of keeping.
_AVERAGE_ROWS: tuple[str, ...] = ("AVG. Score", "AVG. recomputed")


@dataclass
class Table:
    """Rows are tasks, columns methods; `summary` rows (label -> cells) are printed under a rule."""

    key: str
    title: str
    tasks: list[str]
    methods: list[str]
    cells: dict[tuple[str, str], Cell]
    summary: list[tuple[str, dict[str, Cell]]] = field(default_factory=list)
    unit: str = ""
    better: str | None = "higher"
    decimals: int = 1
    footer: list[str] = field(default_factory=list)
    names: Names = NAMES

    def cell(self, task: str, method: str) -> Cell:
        """The cell, or a `missing` cell where the source has no data."""
        return self.cells.get((task, method), MISSING)

    def values(self, method: str) -> dict[str, float]:
        """Per-task values of a method's shown cells (N/A and missing left out)."""
        return {t: self.cell(t, method).value for t in self.tasks if self.cell(t, method).ok}


def rank_markers(values: dict[str, float], better: str, decimals: int) -> dict[str, str]:
    """Bold for the best, underline for the second (competition ranking on rounded values)."""
    shown = {k: round(v, decimals) for k, v in values.items() if not math.isnan(v)}
    sign = -1.0 if better == "higher" else 1.0
    out = {}
    for k, v in shown.items():
        rank = 1 + sum(sign * w < sign * v for w in shown.values())
        out[k] = {1: "bold", 2: "underline"}.get(rank, "none")
    return out


def rename_methods(table: Table, mapping: dict[str, str], names: Names = NAMES) -> Table:
    """The same table with method ids renamed (`--label N:OLD=NEW` on `paper`) and display names set."""

    def new(m: str) -> str:
        return mapping.get(m, m)

    return replace(
        table,
        methods=[new(m) for m in table.methods],
        cells={(t, new(m)): c for (t, m), c in table.cells.items()},
        summary=[(label, {new(m): c for m, c in row.items()}) for label, row in table.summary],
        names=names,
    )


def mark_table(table: Table) -> Table:
    """A copy of `table` whose marks follow from its numbers (every row and summary row)."""
    if table.better is None:
        return table

    def mark_row(row: dict[str, Cell]) -> dict[str, Cell]:
        marks = rank_markers({m: c.value for m, c in row.items() if c.ok}, table.better, table.decimals)
        return {m: replace(c, marker=marks.get(m, "none")) for m, c in row.items()}

    cells = {}
    for task in table.tasks:
        row = mark_row({m: table.cell(task, m) for m in table.methods if (task, m) in table.cells})
        cells.update({(task, m): c for m, c in row.items()})
    summary = [(label, mark_row(row)) for label, row in table.summary]
    return replace(table, cells=cells, summary=summary)


def seed_count_note(curves: pd.DataFrame, names: Names = NAMES) -> str:
    """One line with the seeds of each (method, task): the usual count, and the tasks where it differs."""
    parts = []
    counts = curves.groupby(["algo", "task"])["seed"].nunique()
    for algo in order_methods(list(curves["algo"].unique())):
        per_task = counts.loc[algo]
        usual = int(per_task.mode().max())
        other = ", ".join(f"{t} {int(n)}" for t, n in per_task.items() if n != usual)
        text = f"{names(algo)} {usual} on {int((per_task == usual).sum())} of {len(per_task)} tasks"
        parts.append(text + (f" ({other})" if other else ""))
    return "Seeds per (method, task): " + "; ".join(parts) + "."


def _average_row(table: Table) -> tuple[dict[str, Cell], str]:
    """Mean over the tasks every method has, so the averages compare like with like."""
    common = [t for t in table.tasks if all(table.cell(t, m).ok for m in table.methods)]
    row = {}
    for m in table.methods:
        row[m] = Cell(value=float(np.mean([table.cell(t, m).value for t in common]))) if common else MISSING
    left_out = sorted(set(table.tasks) - set(common))
    note = f"AVG. = mean over tasks of the per-task means ({len(common)} of {len(table.tasks)} tasks" + (
        f"; left out because a method has no value: {', '.join(left_out)})." if left_out else ")."
    )
    return row, note


def performance_table(
    curves: pd.DataFrame, final_window: float = 0.1, ddof: int = 0, names: Names = NAMES
) -> Table:
    """Final return mean +- std over seeds per task and method, and the average row (Table performance)."""
    tasks, methods = order_tasks(curves["task"].unique()), order_methods(curves["algo"].unique())
    cells = {}
    for (algo, task), group in curves.groupby(["algo", "task"]):
        finals = final_returns(group, final_window).to_numpy()
        std = float(np.std(finals, ddof=ddof)) if len(finals) > ddof else None
        cells[(str(task), str(algo))] = Cell(
            value=float(finals.mean()), std=std, note="" if std is not None else f"{len(finals)} seed"
        )
    table = Table(
        key="performance",
        title="Final return (mean +- std over seeds)",
        tasks=tasks,
        methods=methods,
        cells=cells,
        names=names,
    )
    row, note = _average_row(table)
    table.summary.append(("AVG. Score", row))
    window = (
        f"the mean of its returns in the last {final_window:.0%} of its steps"
        if final_window > 0
        else "its last logged return"
    )
    table.footer += [
        f"Final return of a seed = {window}; std over seeds with ddof={ddof}.",
        note,
        seed_count_note(curves, names),
    ]
    return mark_table(table)


def _threshold_cell(
    hits: np.ndarray, how: str, boot: np.ndarray | None, confidence: float, seeds: int
) -> Cell:
    reached = hits[~np.isnan(hits)] / 1000.0
    extra: dict = {}
    if boot is not None:
        extra["boot"] = boot / 1000.0
        if seeds > 1:  # resampling one seed gives it back: no interval
            extra["ci"] = percentile_interval(extra["boot"], confidence)
    if reached.size == 0:
        return Cell(status="na", **extra)
    if how == "mean-curve":
        return Cell(value=float(reached[0]), **extra)
    note = f"{reached.size}/{hits.size}" if reached.size < hits.size else ""
    return Cell(value=float(reached.mean()), std=float(reached.std()), note=note, **extra)


def seeds_per_method(curves: pd.DataFrame) -> dict[str, int]:
    """The smallest seed count of each method over its tasks (the n its intervals rest on)."""
    counts = curves.groupby(["algo", "task"])["seed"].nunique().groupby(level="algo").min()
    return {m: int(counts[m]) for m in order_methods(list(counts.index))}


def _at_last_point(run: Aligned) -> bool:
    """The seed-mean curve's maximum is its last point: X% of it is reached by construction."""
    curve = run.mean_curve()
    ok = np.flatnonzero(~np.isnan(curve))
    return ok.size > 1 and int(np.nanargmax(curve)) == int(ok[-1])


def _check_base(curves: pd.DataFrame, spec: ThresholdSpec) -> None:
    if spec.score is None and spec.max_of != BEST and spec.base not in set(curves["algo"]):
        option = spec.base_option
        raise UserError(
            f"{option} method {spec.base!r} is not in the source (methods: "
            f"{', '.join(order_methods(curves['algo'].unique()))}); choose one with {option}"
        )


def threshold_tables(
    curves: pd.DataFrame,
    spec: ThresholdSpec,
    percents: tuple[float, ...] = (90, 85, 80, 75),
    names: Names = NAMES,
) -> tuple[list[Table], dict[str, float]]:
    """Env steps (k) to reach X% of M_task per task (Tables threshold-90..75), and M_task.

    M_task is the reference's maximum, `--max-of`'s, the best method's or a fixed score (`spec`). With
    `spec.reps` > 0 every cell also gets a bootstrap interval over its method's seeds (one generator per
    method and task, shared by all thresholds, so loading other methods never changes it).
    """
    _check_base(curves, spec)
    tasks, methods = order_tasks(curves["task"].unique()), order_methods(curves["algo"].unique())
    ref_max: dict[str, float] = {}
    cells: dict[float, dict[tuple[str, str], Cell]] = {p: {} for p in percents}
    aligned_all = align_curves(curves, spec.grid_step, spec.smooth)
    no_ref, at_last, best_of = [], [], []
    for task, aligned in aligned_all.items():
        base = spec.level_base(aligned)
        if base is None:
            no_ref.append(task)
            continue
        ref_max[task], who = base
        if who and spec.ref_max == spec.hit == "mean-curve" and _at_last_point(aligned[who]):
            at_last.append(f"{names(who)} on {task_label(task)}")
        if spec.max_of == BEST:
            best_of.append(f"{task_label(task)} {names(who)} ({ref_max[task]:.1f})")
        levels = [p / 100.0 * ref_max[task] for p in percents]
        for algo in order_methods(list(aligned)):
            run = aligned[algo]
            rng = key_rng(spec.seed, "hits", algo, task)
            boots = bootstrap_hits(run, levels, spec.hit, spec.reps, rng) if spec.reps else None
            for i, (p, level) in enumerate(zip(percents, levels, strict=True)):
                cells[p][(task, algo)] = _threshold_cell(
                    hitting_steps(run, level, spec.hit),
                    spec.hit,
                    None if boots is None else boots[i],
                    spec.confidence,
                    len(run.seeds),
                )
    footer = [
        spec.describe(names),
        describe_grids(grids_of(aligned_all), names, spec.grid_step),
        "N/A = the threshold is never reached within the logged steps.",
        spec.describe_intervals(),
        seed_count_note(curves, names),
    ]
    if spec.reps:
        few = small_n_note(seeds_per_method(curves), names)
        footer += [few] if few else []
    if best_of:
        footer.append("Best maximum per task: " + "; ".join(best_of) + ".")
    if at_last:
        footer.append(
            "Maximum at the last logged point (so that method reaches every X% of it by construction, "
            f"at its last step at the latest): {', '.join(at_last)}; --max-of SCORE or best is symmetric."
        )
    if no_ref:
        footer.append(f"No {names(spec.base)} runs (no threshold) on: {', '.join(no_ref)}.")
    tables = [
        mark_table(
            Table(
                key=f"threshold_{p:g}",
                title=f"Env steps (k) to reach {p:g}% of {spec.of_text(names)}",
                tasks=tasks,
                methods=methods,
                cells=cells[p],
                unit="k",
                better="lower",
                footer=list(footer),
                names=names,
            )
        )
        for p in percents
    ]
    return tables, ref_max


def _seed_values_at(run: Aligned, step: float) -> np.ndarray:
    """Each seed's return at ``step``, linear between its grid points; NaN where the seed did not log it."""
    out = np.full(len(run.seeds), np.nan)
    for i, row in enumerate(run.values):
        ok = ~np.isnan(row)
        if ok.any() and run.grid[ok][0] <= step <= run.grid[ok][-1]:
            out[i] = float(np.interp(step, run.grid[ok], row[ok]))
    return out


def _return_cell(run: Aligned, step: float, spec: ThresholdSpec, key: tuple[str, str]) -> Cell | None:
    """The seeds' mean return at ``step`` (+- std, bootstrap CI of the mean); None if no seed logged it.

    `key` (method, task) and the step seed the resampling, so the same return gets the same interval in
    every table that prints it.
    """
    values = _seed_values_at(run, step)
    values = values[~np.isnan(values)]
    if values.size == 0:
        return None
    ci = None
    if spec.reps and values.size > 1:
        rng = key_rng(spec.seed, "return", *key, f"{round(step, 3):.10g}")
        means = values[rng.integers(0, values.size, size=(spec.reps, values.size))].mean(axis=1)
        ci = percentile_interval(means, spec.confidence)
    n = len(run.seeds)
    note = f"{values.size}/{n} seeds" if values.size < n else ("1 seed" if n == 1 else "")
    return Cell(
        value=float(values.mean()), std=float(values.std()) if values.size > 1 else None, note=note, ci=ci
    )


def _return_footer(grids: dict, spec: ThresholdSpec, curves: pd.DataFrame, names: Names) -> list[str]:
    lines = [
        "Return at S = each seed's curve at env step S (linear between its grid points; a seed that did not "
        "log S is left out, '(k/n seeds)'); mean +- std over seeds (ddof=0).",
        describe_grids(grids, names, spec.grid_step),
        f"[low, high] = {spec.confidence:.0%} percentile bootstrap of the mean of the n seeds of the cell "
        f"(n in 'Seeds per'; {spec.reps} resamples, seed {spec.seed}, one generator per method, task and "
        "step, so a return has the same interval in every table); none for a single seed."
        if spec.reps
        else "No intervals (--reps 0).",
        seed_count_note(curves, names),
    ]
    few = small_n_note(seeds_per_method(curves), names) if spec.reps else None
    return lines + ([few] if few else [])


def return_at_hits_tables(
    curves: pd.DataFrame, thresholds: list[Table], of: str, spec: ThresholdSpec, names: Names = NAMES
) -> list[Table]:
    """`of`'s return at the env step where each method reaches each threshold (one table per threshold).

    The threshold table says when a method got there; this says how far along `of` (the published
    DreamerV3, say) was at that same step: the per-task comparison the paper's threshold tables leave out.
    """
    if of not in set(curves["algo"]):
        raise UserError(
            f"--at-hits method {of!r} has no learning curves (methods with curves: "
            f"{', '.join(order_methods(curves['algo'].unique()))})"
        )
    aligned = align_curves(curves, spec.grid_step, spec.smooth)
    grids = grids_of(aligned)
    tables = []
    drawn: dict[tuple[str, float], Cell | None] = {}
    for thr in thresholds:
        cells: dict[tuple[str, str], Cell] = {}
        for task in thr.tasks:
            for algo in thr.methods:
                hit = thr.cell(task, algo)
                if not hit.ok or of not in aligned.get(task, {}):
                    cells[(task, algo)] = Cell(status=hit.status if not hit.ok else "missing")
                    continue
                key = (task, hit.value)  # one draw per step, so equal steps print equal intervals
                if key not in drawn:
                    drawn[key] = _return_cell(aligned[task][of], hit.value * 1000.0, spec, (of, task))
                cell = drawn[key]
                at = f"at {steps_text(hit.value * 1000.0)}"
                cells[(task, algo)] = MISSING if cell is None else replace(
                    cell, note=f"{at}, {cell.note}" if cell.note else at
                )
        percent = thr.key.split("_")[-1]
        footer = [
            f"Cell = {names(of)}'s return at the env step (shown) where the column's method reaches the "
            f"threshold of the table '{thr.title}' (its step as printed there); N/A = the method never "
            "reaches it; no marks (the cells are one method's returns at different steps).",
            *_return_footer(grids, spec, curves, names),
        ]
        tables.append(
            Table(
                key=f"at_hits_{percent}",
                title=f"{names(of)}'s return where each method reaches {percent}% "
                "(mean +- std over its seeds)",
                tasks=list(thr.tasks),
                methods=list(thr.methods),
                cells=cells,
                better=None,
                footer=footer,
                names=names,
            )
        )
    return tables


def return_at_tables(
    curves: pd.DataFrame, steps: tuple[float, ...], spec: ThresholdSpec, names: Names = NAMES
) -> list[Table]:
    """Each method's return at given env steps (mean +- std over seeds, bootstrap CI of the seed mean).

    What a threshold table cannot say: how far along another curve (a published one) is at the steps where
    a method reached the threshold. One table per step; seeds that did not log that step are left out.
    """
    tasks, methods = order_tasks(curves["task"].unique()), order_methods(curves["algo"].unique())
    cells: dict[float, dict[tuple[str, str], Cell]] = {s: {} for s in steps}
    aligned_all = align_curves(curves, spec.grid_step, spec.smooth)
    grids = grids_of(aligned_all)
    for task, aligned in aligned_all.items():
        for algo in order_methods(list(aligned)):
            for step in steps:
                cell = _return_cell(aligned[algo], step, spec, (algo, task))
                if cell is not None:
                    cells[step][(task, algo)] = cell
    footer = _return_footer(grids, spec, curves, names)
    tables = []
    for step in steps:
        table = Table(
            key=f"return_at_{steps_text(step)}",
            title=f"Return at {steps_text(step)} env steps (mean +- std over seeds)",
            tasks=tasks,
            methods=methods,
            cells=cells[step],
            footer=list(footer),
            names=names,
        )
        row, note = _average_row(table)
        table.summary.append(("AVG. Score", row))
        table.footer.insert(1, note)
        tables.append(mark_table(table))
    return tables


def reference_maxima(curves: pd.DataFrame, spec: ThresholdSpec) -> dict[str, float]:
    """M_task (as `spec` defines it) for every task that has it: the plots' threshold lines."""
    out = {}
    for task, aligned in align_curves(curves, spec.grid_step, spec.smooth).items():
        base = spec.level_base(aligned)
        if base is not None:
            out[task] = base[0]
    return out


def merge_tables(parts: list[Table], footer: list[str]) -> Table:
    """The columns of several tables side by side (the paper's tables beside tables from curves).

    Marks are recomputed over all columns. Summary rows of the parts are kept for the methods that have
    them, except average rows, which are recomputed over every method on the tasks they all have, so the
    averages of different sources compare like with like.
    """
    first = parts[0]
    seen: dict[str, int] = {}
    for i, part in enumerate(parts):
        for m in part.methods:
            if m in seen:
                raise UserError(f"method {m!r} is in two sources; rename one with --label N:{m}=NEW")
            seen[m] = i
    merged = Table(
        key=first.key,
        title=first.title,
        tasks=order_tasks([t for part in parts for t in part.tasks]),
        methods=order_methods(list(seen)),
        cells={k: c for part in parts for k, c in part.cells.items()},
        unit=first.unit,
        better=first.better,
        decimals=first.decimals,
        footer=list(footer),
        names=first.names,
    )
    rows: dict[str, dict[str, Cell]] = {}
    for part in parts:
        for label, row in part.summary:
            if label not in _AVERAGE_ROWS:
                rows.setdefault(label, {}).update(row)
    merged.summary = list(rows.items())
    if first.key == "performance":
        row, note = _average_row(merged)
        merged.summary.append(("AVG. Score", row))
        merged.footer.append(note)
    return mark_table(merged)
