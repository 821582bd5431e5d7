"""Sweeps: expanding (algo, task, seed) into run directories, locking them, and launching the runs.

Launchers: local worker processes pinned to GPUs (``local``), a Slurm job array through submitit
(``slurm``), Ray tasks (``ray``). Every launcher runs each run through ``python -m md_bench.launch.worker``,
which holds the run directory's lock while it trains, so a run is never trained twice at once.
"""

from md_bench.launch.commands import add_sweep_arguments, is_sweep, plan_sweep, register, run_sweep
from md_bench.launch.lock import Holder, RunLock, RunLocked, holder
from md_bench.launch.plan import PlannedRun, RunSpec, classify, expand, parse_seeds
from md_bench.launch.plugins import PLUGINS_ENV, load_plugins
from md_bench.launch.status import RunStatus, collect_status, format_status

__all__ = [
    "PLUGINS_ENV",
    "Holder",
    "PlannedRun",
    "RunLock",
    "RunLocked",
    "RunSpec",
    "RunStatus",
    "add_sweep_arguments",
    "classify",
    "collect_status",
    "expand",
    "format_status",
    "holder",
    "is_sweep",
    "load_plugins",
    "parse_seeds",
    "plan_sweep",
    "register",
    "run_sweep",
]
