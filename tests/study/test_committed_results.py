"""The committed study tables are what ``--analyse-only`` makes of the committed run files alone.

Everything is read from git's HEAD (not the working tree, where a study may be writing), as a fresh clone
would have it.
"""

import json
from pathlib import Path

import pandas as pd
import pytest

from md_bench.cli import main
from md_bench.study.ladder import LADDER_FILES
from md_bench.study.three_ring import LEVELS
from tests.head_files import checkout_head, git, head_names


def _committed_studies() -> list[tuple[str, list[str]]]:
    """(budget, levels with committed done runs) under results/three_ring/<budget>/runs in HEAD."""
    files = head_names("results/three_ring")
    found: dict[str, set[str]] = {}
    for name in files:
        parts = Path(name).parts  # results three_ring <budget> runs three-ring <algo> <task> seed_k run.json
        if len(parts) == 9 and parts[3] == "runs" and parts[-1] == "run.json":
            if json.loads(git("show", f"HEAD:{name}")).get("status") == "done":
                found.setdefault(parts[2], set()).add(parts[6])
    return [(budget, [n for n, level in LEVELS.items() if level.task in tasks])
            for budget, tasks in sorted(found.items())]


@pytest.mark.parametrize(("budget", "levels"), _committed_studies() or [pytest.param(
    None, None, marks=pytest.mark.skip(reason="no committed study runs under results/three_ring/*/runs"))])
def test_committed_csvs_rebuild_from_committed_runs(budget, levels, tmp_path, capsys):
    """Same algos and seeds as the committed tables (from their hitting_times.csv); byte-identical CSVs."""
    tables = tmp_path / "committed"
    checkout_head(f"results/three_ring/{budget}", tables, strip=f"results/three_ring/{budget}")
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
    # the mech budget's ladder files, where the committed outputs have them (fixed-start evaluations)
    csvs += [Path(level) / name for level in levels for name in LADDER_FILES
             if (tables / level / name).exists()]
    for name in [*csvs, Path("summary.csv")]:
        assert (out / name).read_bytes() == (tables / name).read_bytes(), name
    for level in levels:  # the ladder is rebuilt exactly where it was committed, and nowhere else
        for name in LADDER_FILES:
            assert (out / level / name).exists() == (tables / level / name).exists(), f"{level}/{name}"
