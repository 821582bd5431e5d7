"""Extra algorithms for runs started in fresh processes (sweep workers, Slurm jobs, Ray tasks).

A sweep starts every run in a new Python process, so an algorithm registered only in the calling process
(a test's fake agent, an algorithm under development outside ``md_bench.agents``) would be unknown there.
``MD_BENCH_PLUGINS`` lists modules, comma-separated, that every such process imports before it resolves
its config; importing a module is what registers its algorithms (however it chooses to do that).
"""

from __future__ import annotations

import importlib
import os

from md_bench.errors import UserError

__all__ = ["PLUGINS_ENV", "load_plugins"]

PLUGINS_ENV = "MD_BENCH_PLUGINS"


def load_plugins(spec: str | None = None) -> list[str]:
    """Import every module named in ``spec`` (default: ``$MD_BENCH_PLUGINS``); returns their names."""
    text = os.environ.get(PLUGINS_ENV, "") if spec is None else spec
    names = [name.strip() for name in text.split(",") if name.strip()]
    for name in names:
        try:
            importlib.import_module(name)
        except ImportError as error:
            raise UserError(f"{PLUGINS_ENV} names {name!r}, which cannot be imported ({error}); "
                            "give importable module names, comma-separated") from None
    return names
