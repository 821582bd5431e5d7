"""Speedups: how many times fewer env steps a method needs than the reference to reach a threshold.

Per task, speedup = steps_reference / steps_method (Tables threshold-90..75). N/A (never reached) is either
excluded (the task leaves that method's averages) or counted at the budget, and the table says which.
"""

from __future__ import annotations

import numpy as np

from md_bench.analysis.tables import Cell, Table
from md_bench.errors import UserError

__all__ = ["NA_MODES", "speedup_table"]

NA_MODES: tuple[str, ...] = ("exclude", "budget")


def _steps(cell: Cell, na: str, budget_k: float) -> tuple[float | None, bool]:
    """Steps used for a cell (None = the task is left out) and whether the budget stood in for N/A."""
    if cell.ok:
        return cell.value, False
    if cell.status == "na" and na == "budget":
        return budget_k, True
    return None, False


def speedup_table(
    thr: Table, reference: str, na: str = "exclude", budget_k: dict[str, float] | None = None
) -> Table:
    """Per-task speedups of every method over `reference`; mean-of-ratios, ratio-of-means and max rows."""
    if na not in NA_MODES:
        raise UserError(f"--na must be one of {', '.join(NA_MODES)}, got {na!r}")
    if reference not in thr.methods:
        raise UserError(
            f"reference method {reference!r} is not in the table (methods: {', '.join(thr.methods)})"
        )
    if na == "budget" and not budget_k:
        raise UserError("--na budget needs a budget (--budget STEPS)")
    methods = [m for m in thr.methods if m != reference]
    cells: dict[tuple[str, str], Cell] = {}
    used: dict[str, list[tuple[str, float, float]]] = {m: [] for m in methods}
    for task in thr.tasks:
        budget = (budget_k or {}).get(task, np.nan)
        ref, ref_at_budget = _steps(thr.cell(task, reference), na, budget)
        for m in methods:
            mine, mine_at_budget = _steps(thr.cell(task, m), na, budget)
            if ref is None or mine is None:
                cells[(task, m)] = Cell(status="na" if thr.cell(task, m).status != "missing" else "missing")
                continue
            note = "at budget" if ref_at_budget or mine_at_budget else ""
            cells[(task, m)] = Cell(value=ref / mine, note=note)
            used[m].append((task, ref, mine))
    mean_row, ratio_row, max_row = {}, {}, {}
    for m in methods:
        if not used[m]:
            mean_row[m] = ratio_row[m] = max_row[m] = Cell(status="na")
            continue
        tasks, ref, mine = zip(*used[m], strict=True)
        ratios = np.asarray(ref) / np.asarray(mine)
        n = f"{len(tasks)}/{len(thr.tasks)}"
        mean_row[m] = Cell(value=float(ratios.mean()), note=n)
        ratio_row[m] = Cell(value=float(np.mean(ref) / np.mean(mine)), note=n)
        max_row[m] = Cell(value=float(ratios.max()), note=tasks[int(ratios.argmax())])
    na_text = (
        "N/A excluded: a task where either method never reaches the threshold is left out of that "
        "method's averages"
        if na == "exclude"
        else "N/A counted at the budget: a method that never reaches the threshold is given the budget "
        "(" + ", ".join(sorted({f"{b:g}k" for b in (budget_k or {}).values()})) + ")"
    )
    percent = thr.key.split("_")[-1]
    return Table(
        key=f"speedup_{percent}",
        title=f"Speedup over {reference} to reach {percent}% (= {reference}'s steps / the method's steps)",
        tasks=list(thr.tasks),
        methods=methods,
        cells=cells,
        summary=[("Mean of ratios", mean_row), ("Ratio of mean steps", ratio_row), ("Max ratio", max_row)],
        unit="x",
        better=None,
        decimals=2,
        footer=[
            f"{na_text}; (n/N) = tasks counted.",
            f"Mean of ratios = mean over tasks of steps_{reference} / steps_method; Ratio of mean steps = "
            f"mean(steps_{reference}) / mean(steps_method) over the same tasks; Max ratio names its task.",
        ],
    )
