"""The committed dmc-proprio-cpu tables and figure numbers are what `results/dmc_proprio_cpu/rebuild.sh`
(and `guard/rebuild.sh`, issue 26's guard table) make of the committed run files and the published curves
alone.

Read from git's HEAD, as a fresh clone has them (the working tree may have runs in progress). A run
committed without rebuilding, or a table edited by hand, fails here.
"""

import shlex
from pathlib import Path

import pytest

from md_bench.cli import main
from tests.head_files import checkout_head, git, head_names

PREFIX = "results/dmc_proprio_cpu"
SCRIPTS = (f"{PREFIX}/rebuild.sh", f"{PREFIX}/guard/rebuild.sh")
PUBLISHED = "results/published/dmc_proprio-dreamerv3.json.gz"
COMPARED = (".md", ".csv")  # text outputs; the PNG and PDF files carry timestamps and fonts


def _commands(script: str) -> list[list[str]]:
    """The md-bench command lines of a committed rebuild script, as argv lists without `md-bench`."""
    if script not in head_names(script):
        return []
    lines = git("show", f"HEAD:{script}").decode().splitlines()
    return [shlex.split(line)[1:] for line in lines if line.startswith("md-bench ")]


def _out_dirs(commands: list[list[str]]) -> list[str]:
    return [argv[argv.index("--out") + 1] for argv in commands]


def _outputs(root: Path, outs: list[str]) -> dict[Path, bytes]:
    """The compared files under the output folders, by path below ``root``."""
    return {
        path.relative_to(root): path.read_bytes()
        for out in outs
        for path in (root / out).rglob("*")
        if path.is_file() and path.suffix in COMPARED
    }


@pytest.mark.parametrize("script", [
    pytest.param(s, marks=pytest.mark.skipif(not _commands(s), reason=f"no {s} in HEAD")) for s in SCRIPTS])
def test_committed_tables_and_figure_numbers_rebuild_from_the_committed_files(script, tmp_path, monkeypatch,
                                                                             capsys):
    commands = _commands(script)
    outs = _out_dirs(commands)
    assert all(out.startswith(f"{PREFIX}/") for out in outs), outs
    checkout_head(PREFIX, tmp_path)
    checkout_head(PUBLISHED, tmp_path)
    committed = _outputs(tmp_path, outs)
    assert committed, f"no committed outputs under {', '.join(outs)}: run sh {script} and commit them"
    for out in outs:  # made anew, so a stale file cannot pass for a rebuilt one
        for path in (tmp_path / out).rglob("*"):
            if path.is_file():
                path.unlink()
    monkeypatch.chdir(tmp_path)
    for argv in commands:
        assert main(argv) == 0, argv
    capsys.readouterr()
    rebuilt = _outputs(tmp_path, outs)
    assert sorted(map(str, rebuilt)) == sorted(map(str, committed)), f"run sh {script} and commit its outputs"
    for name, data in committed.items():
        assert rebuilt[name] == data, f"{name} differs from what {script} makes of the committed runs"
