"""Tables as Markdown, LaTeX (the paper's layout: booktabs, small caps, bold best, underlined second), CSV."""

from __future__ import annotations

import csv
import io
import math

from md_bench.analysis.labels import task_label
from md_bench.analysis.tables import Cell, Table

__all__ = ["FORMATS", "SUFFIX", "render", "to_csv", "to_latex", "to_markdown"]

FORMATS: tuple[str, ...] = ("latex", "markdown", "csv")
SUFFIX: dict[str, str] = {"latex": ".tex", "markdown": ".md", "csv": ".csv"}

_LATEX_LABELS = {"performance": "table-performance-comparison"}


def _number(value: float, table: Table) -> str:
    return "N/A" if math.isinf(value) else f"{value:.{table.decimals}f}{table.unit}"


def _interval(cell: Cell, table: Table) -> str:
    """` [low, high]`, with `; k/n` when only k of the n resamples reach the threshold."""
    ci = cell.ci
    if ci is None or math.isnan(ci.low) or ci.hits == 0:
        return ""
    hits = f"; {ci.hits}/{ci.reps}" if ci.hits < ci.reps else ""
    return f" [{_number(ci.low, table)}, {_number(ci.high, table)}{hits}]"


_BOUNDS = {"±": {"<=": "≤", ">=": "≥"}, r"$\pm$": {"<=": r"$\leq$", ">=": r"$\geq$"}}


def cell_text(cell: Cell, table: Table, pm: str = "±") -> str:
    """The printed text of a cell without its mark: `401.2 ± 4.6`, `763.5k [701.0k, 830.0k]`, `N/A`, `-`."""
    if cell.status == "na":
        return "N/A" + _interval(cell, table)
    if not cell.ok or math.isnan(cell.value):
        return "-" + (f" ({cell.note})" if cell.note else "")
    text = _BOUNDS[pm].get(cell.bound, "") + _number(cell.value, table)
    if cell.std is not None:
        text += f" {pm} {_number(cell.std, table)}"
    return text + (f" ({cell.note})" if cell.note else "") + _interval(cell, table)


def _rows(table: Table) -> list[tuple[str, dict[str, Cell]]]:
    body = [(task_label(t), {m: table.cell(t, m) for m in table.methods}) for t in table.tasks]
    return body + table.summary


def to_markdown(table: Table) -> str:
    """A GitHub table: **bold** best, <u>underlined</u> second, footer lines as notes."""
    heads = [table.names(m) for m in table.methods]
    lines = [f"**{table.title}**", "", "| Task | " + " | ".join(heads) + " |", "|---|" + "---:|" * len(heads)]
    for i, (label, row) in enumerate(_rows(table)):
        if i >= len(table.tasks):
            label = f"**{label}**"
        texts = []
        for m in table.methods:
            cell = row.get(m, Cell(status="missing"))
            text = cell_text(cell, table)
            texts.append({"bold": f"**{text}**", "underline": f"<u>{text}</u>"}.get(cell.marker, text))
        lines.append(f"| {label} | " + " | ".join(texts) + " |")
    lines += [""] + [f"- {line}" for line in table.footer]
    return "\n".join(lines) + "\n"


def _latex_escape(text: str) -> str:
    for a, b in (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("_", r"\_"), ("#", r"\#")):
        text = text.replace(a, b)
    return text


def _latex_head(table: Table, method: str) -> str:
    first, second = table.names.head(method)
    if second is None:
        return rf"\textbf{{{_latex_escape(first)}}}"
    return rf"\shortstack{{\textbf{{{_latex_escape(first)}}} \\ {_latex_escape(second)}}}"


def to_latex(table: Table) -> str:
    """The paper's table layout; footer lines become LaTeX comments under the table."""
    label = _LATEX_LABELS.get(table.key, "table-" + table.key.replace("_", "-"))
    lines = [
        r"\begin{table}[H]",
        rf"\caption{{{_latex_escape(table.title)}}}",
        rf"\label{{{label}}}",
        r"\begin{center}",
        r"\scriptsize",
        r"\begin{sc}",
        r"\begin{tabular}{l" + "c" * len(table.methods) + "}",
        r"\toprule",
        "Task & " + " & ".join(_latex_head(table, m) for m in table.methods) + r" \\",
        r"\midrule",
    ]
    for i, (name, row) in enumerate(_rows(table)):
        if i == len(table.tasks) and table.summary:
            lines.append(r"\midrule")
        name = _latex_escape(name)
        if i >= len(table.tasks):
            name = rf"\textbf{{{name}}}"
        texts = []
        for m in table.methods:
            cell = row.get(m, Cell(status="missing"))
            text = cell_text(cell, table, pm=r"$\pm$")  # digits, k, x, N/A, (k/n): nothing to escape
            texts.append(
                {"bold": rf"\textbf{{{text}}}", "underline": rf"\underline{{{text}}}"}.get(cell.marker, text)
            )
        lines.append(f"{name} & " + " & ".join(texts) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}", r"\end{sc}", r"\end{center}", r"\end{table}"]
    lines += [f"% {line}" for line in table.footer]
    return "\n".join(lines) + "\n"


def to_csv(table: Table) -> str:
    """Tidy rows `task,method,mean,std,marker,note` (the schema of `results/paper/`; N/A kept as N/A).

    Tables with bootstrap intervals add `ci_low,ci_high,ci_hits` (`inf` = never reached; hits = k/n).
    """
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    rows = [(t, {m: table.cell(t, m) for m in table.methods}) for t in table.tasks] + table.summary
    with_ci = any(c.ci is not None for _, row in rows for c in row.values())
    writer.writerow(
        ["task", "method", "mean", "std", "marker", "note"] + (["ci_low", "ci_high", "ci_hits"] * with_ci)
    )
    for task, row in rows:
        for m in table.methods:
            cell = row.get(m, Cell(status="missing"))
            if cell.status == "missing":
                continue
            mean = {"na": "N/A", "undefined": "-"}.get(cell.status) or (
                cell.bound + f"{cell.value:.{table.decimals}f}"
            )
            std = "" if cell.std is None or not cell.ok else f"{cell.std:.{table.decimals}f}"
            line = [task, m, mean, std, cell.marker, cell.note]
            if with_ci:
                ci = cell.ci
                line += (
                    ["", "", ""]
                    if ci is None
                    else [
                        f"{ci.low:.{table.decimals}f}",
                        f"{ci.high:.{table.decimals}f}",
                        f"{ci.hits}/{ci.reps}",
                    ]
                )
            writer.writerow(line)
    return buf.getvalue()


def render(table: Table, fmt: str) -> str:
    """`table` in one of FORMATS."""
    return {"latex": to_latex, "markdown": to_markdown, "csv": to_csv}[fmt](table)
