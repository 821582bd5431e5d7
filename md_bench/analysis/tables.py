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

from md_bench.analysis.align import align_task
from md_bench.analysis.labels import order_methods, order_tasks
from md_bench.analysis.stats import ThresholdSpec, final_returns, hitting_steps, reference_max
from md_bench.errors import UserError

__all__ = [
    "Cell",
    "Table",
    "mark_table",
    "performance_table",
    "rank_markers",
    "reference_maxima",
    "seed_count_note",
    "threshold_tables",
]

NAN = float("nan")


@dataclass(frozen=True)
class Cell:
    """One table entry. `status` is `ok`, `na` (threshold never reached) or `missing` (no data)."""

    value: float = NAN
    std: float | None = None
    marker: str = "none"
    note: str = ""
    status: str = "ok"

    @property
    def ok(self) -> bool:
        """A number is shown (not N/A, not missing)."""
        return self.status == "ok"


MISSING = Cell(status="missing")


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


def seed_count_note(curves: pd.DataFrame) -> str:
    """One line with the seeds per task of each method, naming the tasks where the count differs."""
    parts = []
    counts = curves.groupby(["algo", "task"])["seed"].nunique()
    for algo in order_methods(list(curves["algo"].unique())):
        per_task = counts.loc[algo]
        lo, hi = int(per_task.min()), int(per_task.max())
        if lo == hi:
            parts.append(f"{algo} {lo}")
        else:
            fewer = ", ".join(f"{t} {int(n)}" for t, n in per_task.items() if n < hi)
            parts.append(f"{algo} {lo}-{hi} (fewer on {fewer})")
    return "Seeds per task: " + "; ".join(parts) + "."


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


def performance_table(curves: pd.DataFrame, final_window: float = 0.1, ddof: int = 0) -> Table:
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
        seed_count_note(curves),
    ]
    return mark_table(table)


def _threshold_cell(hits: np.ndarray, how: str) -> Cell:
    reached = hits[~np.isnan(hits)] / 1000.0
    if reached.size == 0:
        return Cell(status="na")
    if how == "mean-curve":
        return Cell(value=float(reached[0]))
    note = f"{reached.size}/{hits.size}" if reached.size < hits.size else ""
    return Cell(value=float(reached.mean()), std=float(reached.std()), note=note)


def threshold_tables(
    curves: pd.DataFrame, spec: ThresholdSpec, percents: tuple[float, ...] = (90, 85, 80, 75)
) -> tuple[list[Table], dict[str, float]]:
    """Env steps (k) to reach X% of the reference's maximum per task (Tables threshold-90..75), and M_task."""
    if spec.reference not in set(curves["algo"]):
        raise UserError(
            f"reference method {spec.reference!r} is not in the source (methods: "
            f"{', '.join(order_methods(curves['algo'].unique()))}); choose one with --reference"
        )
    tasks, methods = order_tasks(curves["task"].unique()), order_methods(curves["algo"].unique())
    ref_max: dict[str, float] = {}
    cells: dict[float, dict[tuple[str, str], Cell]] = {p: {} for p in percents}
    no_ref = []
    for task in tasks:
        aligned = align_task(curves[curves["task"] == task], spec.grid_step, spec.smooth)
        if spec.reference not in aligned:
            no_ref.append(task)
            continue
        ref_max[task] = reference_max(aligned[spec.reference], spec.ref_max)
        for p in percents:
            for algo, run in aligned.items():
                hits = hitting_steps(run, p / 100.0 * ref_max[task], spec.hit)
                cells[p][(task, algo)] = _threshold_cell(hits, spec.hit)
    footer = [
        spec.describe(),
        "N/A = the threshold is never reached within the logged steps.",
        seed_count_note(curves),
    ]
    if no_ref:
        footer.append(f"No {spec.reference} runs (no threshold) on: {', '.join(no_ref)}.")
    tables = [
        mark_table(
            Table(
                key=f"threshold_{p:g}",
                title=f"Env steps (k) to reach {p:g}% of {spec.reference}'s maximum return",
                tasks=tasks,
                methods=methods,
                cells=cells[p],
                unit="k",
                better="lower",
                footer=list(footer),
            )
        )
        for p in percents
    ]
    return tables, ref_max


def reference_maxima(curves: pd.DataFrame, spec: ThresholdSpec) -> dict[str, float]:
    """M_task for every task the reference method ran (the normaliser of the aggregates)."""
    out = {}
    for task, task_df in curves.groupby("task"):
        aligned = align_task(task_df, spec.grid_step, spec.smooth)
        if spec.reference in aligned:
            out[str(task)] = reference_max(aligned[spec.reference], spec.ref_max)
    return out
