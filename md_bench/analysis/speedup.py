"""Speedups: how many times fewer env steps a method needs than the reference to reach a threshold.

Per task, speedup = steps_reference / steps_method (Tables threshold-90..75). N/A (never reached) is either
excluded (the task leaves that method's averages) or counted at the budget, and the table says which; a
ratio with one side counted at the budget is a bound and is printed as one: <= when the method never
reached it (its true steps are at least the budget), >= when the reference never did; both never: no ratio.
A hit at step 0 (the first logged point already at the threshold) is a hit, but a ratio with 0 steps on
either side says nothing about speed, so it is '-' (note 'hit at 0') and leaves the averages like N/A.
Where both threshold cells carry bootstrap resamples, every speedup (per task, mean of ratios, ratio of mean
steps) gets the interval of the same statistic over the paired resamples; a resample that never reaches
the threshold counts as never (or at the budget with `--na budget`), so a ratio bound can be 0 or N/A, and
a resample with 0 steps on either side has no ratio (dropped).
"""

from __future__ import annotations

import numpy as np

from md_bench.analysis.labels import task_label
from md_bench.analysis.stats import Interval, percentile_interval
from md_bench.analysis.tables import Cell, Table
from md_bench.errors import UserError

__all__ = ["NA_MODES", "speedup_table"]

NA_MODES: tuple[str, ...] = ("exclude", "budget")


LE, GE = "<=", ">="  # Cell.bound: the true ratio is at most / at least the printed one


def _ratios(ref: np.ndarray, mine: np.ndarray) -> np.ndarray:
    """Ratios ref / mine where they mean something: never/x = inf, x/never = 0; a 0 or never/never: NaN."""
    with np.errstate(divide="ignore", invalid="ignore"):
        out = ref / mine
    return np.where((ref == 0) | (mine == 0) | (np.isinf(ref) & np.isinf(mine)), np.nan, out)


def _bound(directions: set[str]) -> tuple[str, str]:
    """The bound of a summary over per-task ratios, and a note when the bounds point both ways."""
    if len(directions) == 1:
        return next(iter(directions)), ""
    return "", "bounds both ways: neither a bound" if directions else ""


def _steps(cell: Cell, na: str, budget_k: float) -> tuple[float | None, bool]:
    """Steps used for a cell (None = the task is left out) and whether the budget stood in for N/A."""
    if cell.ok:
        return cell.value, False
    if cell.status == "na" and na == "budget":
        return budget_k, True
    return None, False


def _boot(cell: Cell, na: str, budget_k: float) -> np.ndarray | None:
    """The cell's resampled steps, never-reached at the budget under `--na budget`."""
    if cell.boot is None:
        return None
    return np.where(np.isinf(cell.boot), budget_k, cell.boot) if na == "budget" else cell.boot


def _ratio_interval(ref: np.ndarray, mine: np.ndarray, confidence: float) -> Interval:
    """Interval of resampled ratios; k/n counts the resamples where both sides reach the threshold."""
    return percentile_interval(_ratios(ref, mine), confidence, int(_both(ref, mine).sum()))


def _both(ref: np.ndarray, mine: np.ndarray) -> np.ndarray:
    """Resamples where both sides reach the threshold after step 0 (a ratio of two real step counts)."""
    return np.isfinite(ref) & np.isfinite(mine) & (ref > 0) & (mine > 0)


def speedup_table(
    thr: Table,
    reference: str,
    na: str = "exclude",
    budget_k: dict[str, float] | None = None,
    confidence: float = 0.95,
) -> Table:
    """Per-task speedups of every method over `reference`; mean-of-ratios, ratio-of-means and max rows."""
    names = thr.names
    if na not in NA_MODES:
        raise UserError(f"--na must be one of {', '.join(NA_MODES)}, got {na!r}")
    if reference not in thr.methods:
        raise UserError(
            f"reference method {names(reference)!r} is not in the table (methods: "
            f"{', '.join(names(m) for m in thr.methods)})"
        )
    if na == "budget" and not budget_k:
        raise UserError("--na budget needs a budget (--budget STEPS)")
    methods = [m for m in thr.methods if m != reference]
    cells: dict[tuple[str, str], Cell] = {}
    used: dict[str, list[tuple[str, float, float, str]]] = {m: [] for m in methods}
    boots: dict[str, list[tuple[np.ndarray, np.ndarray] | None]] = {m: [] for m in methods}
    for task in thr.tasks:
        budget = (budget_k or {}).get(task, np.nan)
        ref_cell = thr.cell(task, reference)
        ref, ref_at_budget = _steps(ref_cell, na, budget)
        for m in methods:
            cell = thr.cell(task, m)
            mine, mine_at_budget = _steps(cell, na, budget)
            if ref is None or mine is None:
                cells[(task, m)] = Cell(status="na" if cell.status != "missing" else "missing")
                continue
            if ref_at_budget and mine_at_budget:
                cells[(task, m)] = Cell(status="undefined", note="both at budget")
                continue
            if ref == 0 or mine == 0:
                cells[(task, m)] = Cell(status="undefined", note="hit at 0")
                continue
            bound = LE if mine_at_budget else GE if ref_at_budget else ""
            note = "method at budget" if mine_at_budget else "reference at budget" if ref_at_budget else ""
            pair = _boot(ref_cell, na, budget), _boot(cell, na, budget)
            ci = None
            if pair[0] is not None and pair[1] is not None and len(pair[0]) == len(pair[1]):
                ci = _ratio_interval(pair[0], pair[1], confidence)
                boots[m].append(pair)
            else:
                boots[m].append(None)
            cells[(task, m)] = Cell(value=ref / mine, note=note, ci=ci, bound=bound)
            used[m].append((task, ref, mine, bound))
    mean_row, ratio_row, max_row = {}, {}, {}
    for m in methods:
        if not used[m]:
            mean_row[m] = ratio_row[m] = max_row[m] = Cell(status="na")
            continue
        tasks, ref, mine, bounds = zip(*used[m], strict=True)
        ratios = np.asarray(ref) / np.asarray(mine)
        bound, both = _bound({b for b in bounds if b})
        n = f"{len(tasks)}/{len(thr.tasks)}" + (f", {both}" if both else "")
        mean_ci = ratio_ci = None
        if all(b is not None for b in boots[m]):
            ref_b = np.stack([b[0] for b in boots[m]])  # [tasks, reps]
            mine_b = np.stack([b[1] for b in boots[m]])
            with np.errstate(invalid="ignore"):
                per_task = _ratios(ref_b, mine_b)
                hits = int(_both(ref_b, mine_b).all(axis=0).sum())
                mean_ci = percentile_interval(per_task.mean(axis=0), confidence, hits)
                ratio_ci = percentile_interval(
                    _ratios(ref_b.mean(axis=0), mine_b.mean(axis=0)), confidence, hits
                )
        mean_row[m] = Cell(value=float(ratios.mean()), note=n, ci=mean_ci, bound=bound)
        ratio_row[m] = Cell(value=float(np.mean(ref) / np.mean(mine)), note=n, ci=ratio_ci, bound=bound)
        top = int(ratios.argmax())
        max_row[m] = Cell(value=float(ratios.max()), note=task_label(tasks[top]), bound=bounds[top])
    na_text = (
        "N/A excluded: a task where either method never reaches the threshold is left out of that "
        "method's averages"
        if na == "exclude"
        else "N/A counted at the budget: a method that never reaches the threshold is given the budget "
        "(" + ", ".join(sorted({f"{b:g}k" for b in (budget_k or {}).values()})) + ")"
    )
    percent = thr.key.split("_")[-1]
    ref_name = names(reference)
    footer = [
        f"Steps from the table '{thr.title}'.",
        f"{na_text}; (n/N) = tasks counted.",
        "'-' (hit at 0) = a method reaches the threshold at step 0, its first logged point: a hit, but no "
        "ratio (left out of the averages like N/A)."
        + (
            " <= / >= = a bound: the method (<=) or the reference (>=) never reaches the threshold and is "
            "counted at the budget, so its true steps are at least that; both at the budget: no ratio."
            if na == "budget"
            else ""
        ),
        f"Mean of ratios = mean over tasks of {ref_name}'s steps / the method's steps; Ratio of mean steps = "
        f"mean of {ref_name}'s steps / mean of the method's steps over the same tasks; Max ratio names its "
        "task.",
    ]
    if any(c.ci is not None for c in cells.values()):
        footer.append(
            f"[low, high] = {confidence:.0%} percentile-bootstrap interval of the same ratio over the paired "
            "resamples of the two methods' seeds (those of the threshold table); a resample that never "
            "reaches the threshold counts as never (ratio 0 or N/A = unbounded)"
            + (" or at the budget" if na == "budget" else "")
            + "; a resample with 0 steps on either side has no ratio; '; k/n' = only k of n resamples have "
            "both methods reaching it."
        )
    return Table(
        key=f"speedup_{percent}",
        title=f"Speedup over {ref_name} to reach {percent}% (= {ref_name}'s steps / the method's steps)",
        tasks=list(thr.tasks),
        methods=methods,
        cells=cells,
        summary=[("Mean of ratios", mean_row), ("Ratio of mean steps", ratio_row), ("Max ratio", max_row)],
        unit="x",
        better=None,
        decimals=2,
        footer=footer,
        names=names,
    )
