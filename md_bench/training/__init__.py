"""The training loop: replay, env stepping, schedules, run directories, checkpoints and resume.

Names are imported lazily so that light modules (``run_dir``, ``config``) load without torch.
"""

from importlib import import_module

__all__ = [
    "EnvConfig",
    "ExperimentConfig",
    "ReplayConfig",
    "RunConfig",
    "RunFailed",
    "RunResult",
    "default_run_dir",
    "make_config",
    "resolve_config",
    "resolve_device",
    "train",
]

_WHERE = {
    name: "config"
    for name in (
        "EnvConfig",
        "ExperimentConfig",
        "ReplayConfig",
        "RunConfig",
        "make_config",
        "resolve_config",
    )
}
_WHERE.update(
    {name: "loop" for name in ("RunFailed", "RunResult", "default_run_dir", "resolve_device", "train")}
)


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(import_module(f"md_bench.training.{_WHERE[name]}"), name)
