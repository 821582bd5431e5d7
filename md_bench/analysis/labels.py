"""Method and task names as the paper prints them, the paper's column order, and `--label` display names."""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field

from md_envs.suites import DMC20

__all__ = [
    "NAMES",
    "Label",
    "PAPER_METHODS",
    "PAPER_TASKS",
    "Names",
    "canonical_task",
    "is_dmc",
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
    "plan2explore": ("Plan2Explore", None),
    "plan2explore_v3": ("Plan2Explore", "V3 backbone"),
    "md": ("Mind Dreamer", None),
    "md_literal": ("Mind Dreamer", "paper-literal"),
    "md_no_rvf": ("Mind Dreamer", "w/o RVF"),
    "md_no_ruf": ("Mind Dreamer", "w/o RUF"),
    "md_no_mf": ("Mind Dreamer", "w/o L_mf"),
    # Other methods of the DreamerV3 authors' published scores (results/published/).
    "drqv2": ("DrQ-v2", None),
    "curl": ("CURL", None),
    "sac": ("SAC", None),
}
_HORIZON = re.compile(r"md_h(\d+)")

# DreamerV3's scores files name one task differently from the suite (dm_control's domain is ball_in_cup).
_TASK_ALIASES: dict[str, str] = {"ball_in_cup_catch": "cup_catch"}


def canonical_task(name: str) -> str:
    """Task id without the suite prefix, so `dmc_walker_walk` (DreamerV3 scores) meets `walker_walk`."""
    name = name[4:] if name.startswith("dmc_") else name
    return _TASK_ALIASES.get(name, name)


def is_dmc(task: str) -> bool:
    """A DeepMind Control task: returns lie in [0, 1000] (reward in [0, 1] for 1000 steps)."""
    return task in DMC20


def task_label(task: str) -> str:
    """`cartpole_balance_sparse` -> `Cartpole Balance Sparse`, the paper's row label."""
    return " ".join(part.capitalize() for part in task.split("_"))


def method_label(method: str) -> tuple[str, str | None]:
    """Header lines of a column (`md_h15`: Mind Dreamer / 15 Horizon); unknown methods use their id."""
    if method in _LABELS:
        return _LABELS[method]
    horizon = _HORIZON.fullmatch(method)
    if horizon:
        return ("Mind Dreamer", f"{horizon.group(1)} Horizon")
    return (method, None)


@dataclass(frozen=True)
class Names:
    """Display names: `--label` overrides, else the paper's, else the method id (ids stay the keys)."""

    custom: Mapping[str, str] = field(default_factory=dict)

    def head(self, method: str) -> tuple[str, str | None]:
        """Header lines of a column."""
        return (self.custom[method], None) if method in self.custom else method_label(method)

    def __call__(self, method: str) -> str:
        """The name on one line (`Mind Dreamer 15 Horizon`)."""
        return " ".join(p for p in self.head(method) if p)


NAMES = Names()


@dataclass(frozen=True)
class Label:
    """`--label [N:]OLD=NEW`: a display name, or (with N) a new name for a method of the N-th SOURCE."""

    old: str
    new: str
    source: int | None = None  # 1-based position among the SOURCEs

    @classmethod
    def parse(cls, text: str) -> Label:
        """`OLD=NEW` or `N:OLD=NEW`; ValueError with a message on anything else."""
        old, sep, new = text.partition("=")
        source = None
        head, colon, rest = old.partition(":")
        if colon and head.strip().isdigit():
            source, old = int(head), rest
        if not sep or not old.strip() or not new.strip():
            raise ValueError(f"expected OLD=NEW or N:OLD=NEW (N = position of the SOURCE), got {text!r}")
        return cls(old.strip(), new.strip(), source)


def order_methods(methods: list[str] | set[str] | tuple[str, ...]) -> list[str]:
    """The paper's methods in the paper's order, then any others alphabetically."""
    known = [m for m in PAPER_METHODS if m in methods]
    return known + sorted(m for m in set(methods) if m not in PAPER_METHODS)


def order_tasks(tasks: list[str] | set[str] | tuple[str, ...]) -> list[str]:
    """Tasks alphabetically, which is also the paper's row order."""
    return sorted(set(tasks))
