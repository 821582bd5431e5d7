"""The training loop: replay, env stepping, schedules, run directories, checkpoints and resume."""

from md_bench.training.config import EnvConfig, ExperimentConfig, ReplayConfig, RunConfig, make_config
from md_bench.training.loop import RunFailed, RunResult, default_run_dir, resolve_device, train

__all__ = [
    "EnvConfig",
    "ExperimentConfig",
    "ReplayConfig",
    "RunConfig",
    "RunFailed",
    "RunResult",
    "default_run_dir",
    "make_config",
    "resolve_device",
    "train",
]
