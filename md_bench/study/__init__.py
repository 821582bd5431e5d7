"""Case studies of the paper, run through the sweep machinery: ``md-bench study three-ring``.

Layer: with launching and analysis (docs/architecture.md). It may import md_bench.training, md_bench.launch,
md_envs, pandas and matplotlib; the tables and figures never import torch (they read run directories).
"""

from md_bench.study.hitting import HittingTime, first_hits, hitting_frame, ratio_table, summary_table
from md_bench.study.three_ring import BUDGETS, DEFAULT_ALGOS, StudyBudget, get_budget

__all__ = [
    "BUDGETS",
    "DEFAULT_ALGOS",
    "HittingTime",
    "StudyBudget",
    "first_hits",
    "get_budget",
    "hitting_frame",
    "ratio_table",
    "summary_table",
]
