"""The paper's reported tables, loaded from the transcribed CSV files in `results/paper/`.

The CSV files are the data; `tests/analysis/test_paper_data.py` checks them against the paper's `.tex`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from md_bench.analysis.labels import PAPER_METHODS, order_tasks, task_label
from md_bench.analysis.tables import Cell, Table, mark_table
from md_bench.errors import UserError

__all__ = [
    "PAPER_BUDGET_K",
    "PERCENTS",
    "MarkerMismatch",
    "PaperTables",
    "default_paper_dir",
    "load_paper_tables",
    "marker_mismatches",
]

PERCENTS: tuple[int, ...] = (90, 85, 80, 75)
# Budget (thousands of env steps) at which `--na budget` counts the paper's N/A cells: 1M env steps, the DMC
# budget of DreamerV3's published runs; every entry outside the Plan2Explore column is below it (at most
# 985.4k). The largest entry of all (3256.7k, Plan2Explore at 80% on Acrobot Swingup) would reward a method
# for never reaching a threshold.
PAPER_BUDGET_K = 1000.0
MARKERS: tuple[str, ...] = ("bold", "underline", "none")
PAPER_AVG_LABEL = "AVG. Score"
RECOMPUTED_AVG_LABEL = "AVG. recomputed"


def default_paper_dir() -> Path:
    """`results/paper/` of the repository this package lives in, else of the working directory.

    The second place serves a non-editable install run from a checkout.
    """
    beside = Path(__file__).resolve().parents[2] / "results" / "paper"
    return beside if beside.is_dir() else Path.cwd() / "results" / "paper"


@dataclass(frozen=True)
class MarkerMismatch:
    """A cell whose mark in the paper differs from the mark its numbers give."""

    table: str
    row: str
    method: str
    value: float
    paper: str
    computed: str

    def line(self) -> str:
        """One human-readable line."""
        return (
            f"{self.table}: {self.row}, {self.method} ({self.value:.1f}): paper marks {self.paper}, "
            f"the numbers give {self.computed}"
        )


@dataclass(frozen=True)
class PaperTables:
    """The five tables with the paper's own marks (`performance`, `thresholds[90]`, ...)."""

    performance: Table
    thresholds: dict[int, Table]

    def all(self) -> list[Table]:
        """The five tables in the paper's order."""
        return [self.performance] + [self.thresholds[p] for p in sorted(self.thresholds, reverse=True)]


def _read(path: Path, columns: tuple[str, ...]) -> pd.DataFrame:
    if not path.is_file():
        raise UserError(
            f"{path}: the paper's numbers are missing (expected in results/paper/); see its README"
        )
    df = pd.read_csv(path, dtype=str, keep_default_na=False)
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise UserError(f"{path}: missing column(s) {', '.join(missing)}; need {','.join(columns)}")
    for i, row in df.iterrows():
        if row["method"] not in PAPER_METHODS:
            raise UserError(
                f"{path}: line {i + 2}: unknown method {row['method']!r} "
                f"(allowed: {', '.join(PAPER_METHODS)})"
            )
        if row["marker"] not in MARKERS:
            raise UserError(
                f"{path}: line {i + 2}: marker must be one of {', '.join(MARKERS)}, got {row['marker']!r}"
            )
    return df


def _number(text: str, path: Path, line: int, column: str, allow: tuple[str, ...]) -> float | None:
    if text in allow:
        return None
    try:
        return float(text)
    except ValueError:
        raise UserError(
            f"{path}: line {line}: {column} must be a number"
            + (f" or {' / '.join(repr(a) for a in allow)}" if allow else "")
            + f", got {text!r}"
        ) from None


def _cells(path: Path) -> dict[tuple[str, str], Cell]:
    df = _read(path, ("task", "method", "mean", "std", "marker"))
    cells = {}
    for i, row in df.iterrows():
        mean = _number(row["mean"], path, i + 2, "mean", ("N/A",))
        std = _number(row["std"], path, i + 2, "std", ("",))
        cells[(row["task"], row["method"])] = (
            Cell(status="na", marker=row["marker"])
            if mean is None
            else Cell(value=mean, std=std, marker=row["marker"])
        )
    return cells


def load_paper_tables(directory: Path | None = None) -> PaperTables:
    """The five tables as printed, marks included; AVG rows: the paper's and the recomputed mean."""
    directory = Path(directory) if directory else default_paper_dir()
    perf_cells = _cells(directory / "performance.csv")
    tasks = order_tasks({t for t, _ in perf_cells})
    avg_path = directory / "performance_avg.csv"
    avg_df = _read(avg_path, ("method", "mean", "marker"))
    paper_avg = {
        r["method"]: Cell(value=_number(r["mean"], avg_path, i + 2, "mean", ()), marker=r["marker"])
        for i, r in avg_df.iterrows()
    }
    methods = list(PAPER_METHODS)
    recomputed = {m: Cell(value=float(np.mean([perf_cells[(t, m)].value for t in tasks]))) for m in methods}
    performance = Table(
        key="performance",
        title="Performance comparison on 20 DMC Vision tasks (mean +- std)",
        tasks=tasks,
        methods=methods,
        cells=perf_cells,
        summary=[(PAPER_AVG_LABEL, paper_avg), (RECOMPUTED_AVG_LABEL, recomputed)],
        footer=[
            "Source: the paper's Table table-performance-comparison (results/paper/performance.csv).",
            f"{PAPER_AVG_LABEL} = the paper's printed row; {RECOMPUTED_AVG_LABEL} = the mean of the "
            f"{len(tasks)} rows above, which the printed row does not equal.",
        ],
    )
    thresholds = {}
    for p in PERCENTS:
        cells = _cells(directory / f"threshold_{p}.csv")
        thresholds[p] = Table(
            key=f"threshold_{p}",
            title=f"Env steps (k) to reach {p}% of DreamerV3's maximum return",
            tasks=order_tasks({t for t, _ in cells}),
            methods=methods,
            cells=cells,
            unit="k",
            better="lower",
            footer=[
                f"Source: the paper's Table table-threshold-{p} (results/paper/threshold_{p}.csv); "
                "one number per cell as printed (the caption says Mean +- Std).",
                "N/A = the threshold was not reached.",
            ],
        )
    return PaperTables(performance=performance, thresholds=thresholds)


def marker_mismatches(table: Table) -> list[MarkerMismatch]:
    """Cells where the table's marks (the paper's) differ from the marks its numbers give."""
    computed = mark_table(table)
    out = []
    rows = [
        (
            task_label(t),
            {m: table.cell(t, m) for m in table.methods},
            {m: computed.cell(t, m) for m in table.methods},
        )
        for t in table.tasks
    ]
    rows += [
        (label, row, dict(computed.summary)[label])
        for label, row in table.summary
        if label != RECOMPUTED_AVG_LABEL
    ]
    for label, given, derived in rows:
        for m in table.methods:
            if m in given and given[m].marker != derived[m].marker:
                out.append(
                    MarkerMismatch(table.key, label, m, given[m].value, given[m].marker, derived[m].marker)
                )
    return out
