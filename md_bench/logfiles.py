"""Whole rows of a run's append-only logs, for every layer that reads them (no torch, no md_envs).

The training loop writes a row and its newline in one flush, so only a kill (or an OS crash) mid-row leaves
a last row without its newline. In a run that is not done that is the row being written or the one a kill
cut: it is left out. In a done run nothing should be cut, so it is a damaged file, named in one line.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from md_bench.errors import DamagedFile, first_line

__all__ = ["complete_text", "read_jsonl"]


def complete_text(path: Path, done: bool) -> str:
    """A log's text up to its last newline ('' when missing); a torn last row of a done run is refused."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return ""
    except (OSError, UnicodeDecodeError) as error:
        raise DamagedFile(path, f"not readable ({first_line(error)})") from None
    if text and not text.endswith("\n"):
        if done:
            row = text.count("\n") + 1
            raise DamagedFile(path, f"line {row} is cut short (no newline after it), though the run is done; "
                              "restore the file")
        text = text[: text.rfind("\n") + 1]
    return text


def read_jsonl(path: Path, done: bool) -> list[dict[str, Any]]:
    """The rows of a JSON-lines log (``complete_text`` rules); a row that is not a JSON object is refused."""
    rows = []
    for number, line in enumerate(complete_text(path, done).splitlines(), start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except ValueError as error:
            raise DamagedFile(path, f"line {number} is not JSON ({first_line(error)})") from None
        if not isinstance(row, dict):
            raise DamagedFile(path, f"line {number} is not a JSON object")
        rows.append(row)
    return rows
