"""Analysis layer: tables and figures from run directories, tidy CSVs, DreamerV3 scores or the paper.

Reads files only (never torch or the agents). Submodules import pandas, matplotlib and rliable, so nothing is
imported here until used: `from md_bench.analysis import performance_table` loads what it needs.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "ThresholdSpec",
    "check_claims",
    "load_curves",
    "load_paper_tables",
    "performance_table",
    "register",
    "speedup_table",
    "threshold_tables",
]

_WHERE = {
    "ThresholdSpec": "stats",
    "check_claims": "claims",
    "load_curves": "sources",
    "load_paper_tables": "paper",
    "performance_table": "tables",
    "register": "commands",
    "speedup_table": "speedup",
    "threshold_tables": "tables",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(f"md_bench.analysis.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'md_bench.analysis' has no attribute {name!r}")
