"""The committed study tables are what ``--analyse-only`` makes of the committed run files alone.

Everything is read from git's HEAD (not the working tree, where a study may be writing), as a fresh clone
would have it.
"""

import json
import subprocess
from pathlib import Path

import pandas as pd
import pytest

from md_bench.cli import main
from md_bench.study.three_ring import LEVELS

REPO = Path(__file__).resolve().parents[2]


def _git(*args: str) -> bytes:
    return subprocess.run(["git", "-C", str(REPO), *args], check=True, capture_output=True).stdout


def _committed_studies() -> list[tuple[str, list[str]]]:
    """(budget, levels with committed done runs) under results/three_ring/<budget>/runs in HEAD."""
    try:
        files = _git("ls-tree", "-r", "--name-only", "HEAD", "results/three_ring").decode().split()
    except (OSError, subprocess.CalledProcessError):
        return []
    found: dict[str, set[str]] = {}
    for name in files:
        parts = Path(name).parts  # results three_ring <budget> runs three-ring <algo> <task> seed_k run.json
        if len(parts) == 9 and parts[3] == "runs" and parts[-1] == "run.json":
            if json.loads(_git("show", f"HEAD:{name}")).get("status") == "done":
                found.setdefault(parts[2], set()).add(parts[6])
    return [(budget, [n for n, level in LEVELS.items() if level.task in tasks])
            for budget, tasks in sorted(found.items())]


def _checkout(prefix: str, to: Path) -> None:
    """The files under ``prefix`` as HEAD has them, written below ``to``."""
    for name in _git("ls-tree", "-r", "--name-only", "HEAD", prefix).decode().split():
        path = to / Path(name).relative_to(prefix)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(_git("show", f"HEAD:{name}"))


@pytest.mark.parametrize(("budget", "levels"), _committed_studies() or [pytest.param(
    None, None, marks=pytest.mark.skip(reason="no committed study runs under results/three_ring/*/runs"))])
def test_committed_csvs_rebuild_from_committed_runs(budget, levels, tmp_path, capsys):
    """Same algos and seeds as the committed tables (from their hitting_times.csv); byte-identical CSVs."""
    tables = tmp_path / "committed"
    _checkout(f"results/three_ring/{budget}", tables)
    hits = pd.concat([pd.read_csv(tables / level / "hitting_times.csv") for level in levels])
    algos = [a for a in dict.fromkeys(hits["algo"]) if a not in ("expert", "random")]
    seeds = ",".join(str(s) for s in sorted(set(hits.loc[hits["algo"] == "expert", "seed"]))) + ","
    out = tmp_path / "out"
    assert main(["study", "three-ring", "--budget", budget, "--difficulty", ",".join(levels), "--algos",
                 ",".join(algos), "--seeds", seeds, "--runs", str(tables / "runs"), "--out", str(out),
                 "--analyse-only"]) == 0
    capsys.readouterr()
    csvs = [Path(level) / name for level in levels
            for name in ("hitting_times.csv", "summary.csv", "diagnostics.csv", "landscape.csv")]
    for name in [*csvs, Path("summary.csv")]:
        assert (out / name).read_bytes() == (tables / name).read_bytes(), name
