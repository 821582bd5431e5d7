"""Which code a run ran: the git commit of the checkout (and whether it had changes), or the package version.

run.json records it as ``code`` when a run starts and again in every entry of ``resumes``. One ``git`` call
per start, with a timeout; no git, no checkout or a slow disk give the package version alone, never an error.
"""

from __future__ import annotations

import subprocess
import time
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = ["code_version", "resume_entry"]

_CHECKOUT = Path(__file__).resolve().parent.parent  # the repository root when md_bench is not installed
_GIT_TIMEOUT_S = 5.0


def _package_version() -> str | None:
    try:
        return metadata.version("md-bench")
    except metadata.PackageNotFoundError:
        return None


def _git_state(root: Path) -> tuple[str, bool] | None:
    """(commit, dirty) of the checkout at ``root`` from one ``git status``; None when that does not work."""
    if not (root / ".git").exists():  # an installed package: never ask git about an enclosing repository
        return None
    try:
        done = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain=v2", "--branch", "--untracked-files=no"],
            capture_output=True, text=True, timeout=_GIT_TIMEOUT_S, check=False,
        )
    except (OSError, subprocess.SubprocessError):  # no git, not executable, too slow
        return None
    if done.returncode != 0:
        return None
    commit, dirty = None, False
    for line in done.stdout.splitlines():
        if line.startswith("# branch.oid "):
            commit = line.split()[2]
        elif line and not line.startswith("#"):
            dirty = True  # a changed tracked file (untracked files are not asked for: that is the slow part)
    if commit is None or commit == "(initial)":
        return None
    return commit, dirty


def code_version(root: Path | None = None) -> dict[str, Any]:
    """``{"commit": sha or None, "dirty": bool or None, "version": the md-bench package version or None}``."""
    state = _git_state(_CHECKOUT if root is None else Path(root))
    commit, dirty = state if state is not None else (None, None)
    return {"commit": commit, "dirty": dirty, "version": _package_version()}


def resume_entry(env_step: int, code: dict[str, Any]) -> dict[str, Any]:
    """One entry of run.json ``resumes``: when (UTC), from which env step, with which code."""
    return {"time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "env_step": int(env_step),
            "code": code}
