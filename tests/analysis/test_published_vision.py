"""The committed DMC-vision comparison of two published methods (DreamerV3, DrQ-v2) is what
`results/published/dmc_vision/rebuild.sh` makes of the shipped scores files alone.

Its `tables` lines are rerun on git's HEAD files and every committed `.md`/`.csv` table compared byte for byte
(the `plots` line is left to the script: its figures carry fonts and timestamps, and its bootstrap takes a
minute on this machine).
"""

import shlex
from pathlib import Path

import pytest

from md_bench.cli import main
from tests.head_files import checkout_head, git, head_names

PREFIX = "results/published/dmc_vision"
SCRIPT = f"{PREFIX}/rebuild.sh"
FILES = ("results/published/dmc_vision-dreamerv3.json.gz", "results/published/dmc_vision-drqv2.json.gz")


def _commands() -> list[list[str]]:
    if SCRIPT not in head_names(SCRIPT):
        return []
    lines = git("show", f"HEAD:{SCRIPT}").decode().splitlines()
    return [shlex.split(line)[1:] for line in lines if line.startswith("md-bench tables ")]


def _tables(root: Path, out: str) -> dict[Path, bytes]:
    files = (root / out).rglob("*")
    return {p.relative_to(root): p.read_bytes() for p in files if p.suffix in (".md", ".csv")}


@pytest.mark.skipif(not _commands(), reason=f"no {SCRIPT} in HEAD")
def test_committed_vision_tables_rebuild_from_the_published_files(tmp_path, monkeypatch, capsys):
    checkout_head(PREFIX, tmp_path)
    for name in (*FILES, "results/paper"):  # the paper's tables: the four-method comparison's first source
        checkout_head(name, tmp_path)
    monkeypatch.chdir(tmp_path)
    for argv in _commands():
        out = argv[argv.index("--out") + 1]
        committed = _tables(tmp_path, out)
        assert committed, f"no committed tables in {out}: run sh {SCRIPT} and commit them"
        for path in committed:
            (tmp_path / path).unlink()
        assert main(argv) == 0, argv
        capsys.readouterr()
        rebuilt = _tables(tmp_path, out)
        assert sorted(map(str, rebuilt)) == sorted(map(str, committed))
        for name, data in committed.items():
            assert rebuilt[name] == data, f"{name} differs from what {SCRIPT} makes of the published files"
