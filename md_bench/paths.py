"""Checks of output paths before anything is written, so a wrong path is one line and creates nothing."""

from __future__ import annotations

import os
from pathlib import Path

from md_bench.errors import UserError

__all__ = ["check_output_dir"]


def check_output_dir(path: Path | str, flag: str) -> None:
    """Refuse ``path`` as a directory to write into when it, or the nearest part of it that exists, is a file.

    A path whose nearest existing part is a directory that cannot be written is refused too (root can
    write almost anywhere, so what remains is caught where the directory is made, also as one line).
    """
    path = Path(path)
    existing = path.absolute()
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        where = "is a file" if existing == path.absolute() else f"lies under {existing}, a file"
        raise UserError(f"{flag} {path} {where}, not a directory; give a directory")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise UserError(f"{flag} {path}: {existing} is not writable; give a directory you can write to")
