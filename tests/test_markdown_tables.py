"""Every Markdown table the project ships renders: its header, delimiter and rows have one cell count.

GitHub drops a table whose header and delimiter rows disagree and splits a cell at an unescaped ``|``;
the READMEs' result tables are edited by hand, so a missing ``|`` would hide a whole table of numbers.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PLACES = [ROOT / "README.md", *(ROOT / d for d in ("docs", "envs", "results"))]
DELIMITER = re.compile(r"^\|(\s*:?-+:?\s*\|)+\s*$")


def cell_count(line: str) -> int:
    """Cells of one table row, as GFM splits it: escaped pipes and code spans do not split."""
    line = re.sub(r"`[^`]*`", "code", line.replace("\\|", "pipe"))
    return len(line.strip().strip("|").split("|"))


def bad_rows(text: str) -> list[str]:
    """``line N: C cells, header H`` for each row (delimiter included) off its table's header count."""
    lines = text.splitlines()
    problems, fenced = [], False
    for i, line in enumerate(lines[:-1]):
        fenced ^= line.lstrip().startswith("```")
        starts_table = line.startswith("|") and DELIMITER.match(lines[i + 1])
        if fenced or not starts_table or (i and lines[i - 1].startswith("|")):
            continue
        header, j = cell_count(line), i + 1
        while j < len(lines) and lines[j].startswith("|"):
            if cell_count(lines[j]) != header:
                problems.append(f"line {j + 1}: {cell_count(lines[j])} cells, header {header}")
            j += 1
    return problems


def markdown_files() -> list[Path]:
    found = [p for place in PLACES for p in ([place] if place.is_file() else sorted(place.rglob("*.md")))]
    return [p for p in found if p.is_file()]


def test_the_checker_catches_what_github_would_not_render():
    good = "| a | b |\n|---|---|\n| `x|y` | 1 \\| 2 |\n"
    assert bad_rows(good) == []
    torn_header = "| a | b  c |\n|---|---|---|\n| 1 | 2 | 3 |\n"  # a header that lost a pipe
    assert bad_rows(torn_header) == ["line 2: 3 cells, header 2", "line 3: 3 cells, header 2"]
    assert bad_rows("| a | b |\n|---|---|\n| |x| / 2 | 1 |\n") == ["line 3: 4 cells, header 2"]
    assert bad_rows("```\n| a |\n|---|---|\n```\n") == []  # a code block is not a table


def test_there_are_tables_to_check():
    lines = (line for p in markdown_files() for line in p.read_text().splitlines())
    assert sum(bool(DELIMITER.match(line)) for line in lines) > 50


@pytest.mark.parametrize("path", markdown_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_table_has_one_cell_count(path: Path):
    assert bad_rows(path.read_text()) == []
