"""Method and task names as the paper prints them, and the paper's column order."""

from __future__ import annotations

from md_envs.suites import DMC20

__all__ = [
    "PAPER_METHODS",
    "PAPER_TASKS",
    "canonical_task",
    "method_label",
    "order_methods",
    "order_tasks",
    "task_label",
]

# The column order of every table in the paper (Tables performance-comparison and threshold-90..75).
PAPER_METHODS: tuple[str, ...] = ("dreamerv2", "dreamerv3", "md_h10", "md_h15", "md_h5", "plan2explore")

# The 20 DMC Vision tasks, in the paper's row order: the suite's own list (suites are defined once).
PAPER_TASKS: tuple[str, ...] = DMC20

# (first line, second line) of each column header; the second line is None for one-line headers.
_LABELS: dict[str, tuple[str, str | None]] = {
    "dreamerv2": ("Dreamer V2", None),
    "dreamerv3": ("Dreamer V3", None),
    "md_h10": ("Mind Dreamer", "10 Horizon"),
    "md_h15": ("Mind Dreamer", "15 Horizon"),
    "md_h5": ("Mind Dreamer", "5 Horizon"),
    "plan2explore": ("Plan2Explore", None),
}


def canonical_task(name: str) -> str:
    """Task id without the suite prefix, so `dmc_walker_walk` (DreamerV3 scores) meets `walker_walk`."""
    return name[4:] if name.startswith("dmc_") else name


def task_label(task: str) -> str:
    """`cartpole_balance_sparse` -> `Cartpole Balance Sparse`, the paper's row label."""
    return " ".join(part.capitalize() for part in task.split("_"))


def method_label(method: str) -> tuple[str, str | None]:
    """Header lines of a method's column; unknown methods use their id."""
    return _LABELS.get(method, (method, None))


def order_methods(methods: list[str] | set[str] | tuple[str, ...]) -> list[str]:
    """The paper's methods in the paper's order, then any others alphabetically."""
    known = [m for m in PAPER_METHODS if m in methods]
    return known + sorted(m for m in set(methods) if m not in PAPER_METHODS)


def order_tasks(tasks: list[str] | set[str] | tuple[str, ...]) -> list[str]:
    """Tasks alphabetically, which is also the paper's row order."""
    return sorted(set(tasks))
