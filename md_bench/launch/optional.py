"""The optional launchers' packages (submitit, Ray): imported only when asked for, with an install hint."""

from __future__ import annotations

import importlib
from types import ModuleType

from md_bench.errors import UserError

__all__ = ["require"]

#: module name -> (what it is for, the md-bench extra that installs it)
EXTRAS = {"submitit": ("--launcher slurm", "slurm"), "ray": ("--launcher ray", "ray")}


def require(module: str) -> ModuleType:
    """Import an optional package, or say in one line how to install it."""
    try:
        return importlib.import_module(module)
    except ImportError:
        purpose, extra = EXTRAS[module]
        raise UserError(f"{purpose} needs {module}, which is not installed; install it with "
                        f"pip install 'md-bench[{extra}]' (or pip install {module})") from None
