"""The shipped paper numbers (results/paper/*.csv) against the .tex, and `tables paper` against both."""

import argparse
import re
from pathlib import Path

import pandas as pd
import pytest

from md_bench.analysis.commands import register
from md_bench.analysis.labels import PAPER_METHODS, PAPER_TASKS
from md_bench.analysis.paper import load_paper_tables, marker_mismatches

LABELS = {
    "performance": "table-performance-comparison",
    **{f"threshold_{p}": f"table-threshold-{p}" for p in (90, 85, 80, 75)},
}
CELL = re.compile(r"^(?:\\(?P<mark>textbf|underline)\{)?(?P<body>.*?)\}?$")


def parse_cell(text: str) -> tuple[str, str, str]:
    """`\\textbf{401.2 $\\pm$ 4.6}` -> ("401.2", "4.6", "bold"); `763.5k` -> ("763.5", "", "none")."""
    m = CELL.match(text.strip())
    mark = {"textbf": "bold", "underline": "underline", None: "none"}[m["mark"]]
    body = m["body"] if m["mark"] else text.strip()
    if body == "N/A":
        return "N/A", "", mark
    parts = [p.strip().removesuffix("k") for p in body.split(r"$\pm$")]
    return parts[0], (parts[1] if len(parts) > 1 else ""), mark


def parse_tex_table(tex: str, label: str) -> dict[str, list[tuple[str, str, str]]]:
    """Rows of the table with `\\label{label}`: first cell (row name) -> the six parsed cells."""
    body = tex[tex.index(rf"\label{{{label}}}") :]
    body = body[body.index(r"\midrule") + len(r"\midrule") : body.index(r"\bottomrule")]
    rows = {}
    for line in body.splitlines():
        line = line.strip()
        if not line or line == r"\midrule":
            continue
        name, *cells = [c.strip() for c in line.removesuffix(r"\\").split("&")]
        rows[re.sub(r"\\textbf\{(.*)\}", r"\1", name)] = [parse_cell(c) for c in cells]
    return rows


def csv_rows(path: Path) -> dict[str, list[tuple[str, str, str]]]:
    df = pd.read_csv(path, dtype=str, keep_default_na=False)
    out = {}
    for task, group in df.groupby("task", sort=False):
        assert list(group["method"]) == list(PAPER_METHODS)
        out[" ".join(w.capitalize() for w in task.split("_"))] = list(
            zip(group["mean"], group["std"], group["marker"], strict=True)
        )
    return out


@pytest.mark.parametrize("key", list(LABELS))
def test_shipped_csv_matches_the_tex_cell_for_cell(paper_tex, repo_root, key):
    tex_rows = parse_tex_table(paper_tex, LABELS[key])
    avg = tex_rows.pop("AVG. Score", None)
    shipped = csv_rows(repo_root / "results" / "paper" / f"{key}.csv")
    assert shipped == tex_rows
    assert len(shipped) == 20
    if key == "performance":
        df = pd.read_csv(repo_root / "results" / "paper" / "performance_avg.csv", dtype=str)
        assert list(zip(df["mean"], df["marker"], strict=True)) == [(v, m) for v, _, m in avg]


def test_tasks_are_the_papers_twenty(repo_root):
    tables = load_paper_tables()
    assert tables.performance.tasks == list(PAPER_TASKS)
    assert all(t.tasks == list(PAPER_TASKS) for t in tables.thresholds.values())


def run_cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="md-bench")
    register(parser.add_subparsers(required=True))
    args = parser.parse_args(argv)
    return args.func(args)


def test_tables_paper_reproduces_every_number_and_the_marks_that_follow(paper_tex, tmp_path, capsys):
    assert run_cli(["tables", "paper", "--format", "latex", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    mismatched = set()
    for line in (tmp_path / "marker_mismatches.txt").read_text().splitlines()[1:]:
        m = re.match(r"(\w+): (.+?), (\w+) \(", line)
        mismatched.add((m[1], m[2], m[3]))
    for key, label in LABELS.items():
        want = parse_tex_table(paper_tex, label)
        got = parse_tex_table((tmp_path / f"{key}.tex").read_text(), label)
        if key == "performance":
            got_recomputed = got.pop("AVG. recomputed")
            assert [v for v, _, _ in got_recomputed] == ["726.0", "825.9", "855.2", "864.8", "843.2", "720.7"]
        assert list(got) == list(want)
        for row in want:
            assert [(v, s) for v, s, _ in got[row]] == [(v, s) for v, s, _ in want[row]], (key, row)
            for method, (_, _, want_mark), (_, _, got_mark) in zip(
                PAPER_METHODS, want[row], got[row], strict=True
            ):
                assert (want_mark == got_mark) == ((key, row, method) not in mismatched), (key, row, method)
    assert len(mismatched) == 22
    # Hand-checked: Plan2Explore has the row's best numbers but is not bolded by the paper.
    assert ("performance", "Finger Spin", "plan2explore") in mismatched
    assert ("threshold_90", "Pendulum Swingup", "plan2explore") in mismatched
    # A tie for best (1000.0 three times) the paper breaks arbitrarily.
    assert ("performance", "Cartpole Balance Sparse", "md_h5") in mismatched
    assert "Paper marks that do not follow from its numbers" in printed


def test_tables_paper_csv_output_has_the_shipped_numbers(tmp_path, repo_root):
    assert run_cli(["tables", "paper", "--format", "csv", "--out", str(tmp_path)]) == 0
    for key in LABELS:
        out = pd.read_csv(tmp_path / f"{key}.csv", dtype=str, keep_default_na=False)
        shipped = pd.read_csv(
            repo_root / "results" / "paper" / f"{key}.csv", dtype=str, keep_default_na=False
        )
        body = out[out["task"].isin(PAPER_TASKS)].reset_index(drop=True)
        pd.testing.assert_frame_equal(
            body[["task", "method", "mean", "std"]], shipped[["task", "method", "mean", "std"]]
        )


def test_paper_marks_mismatch_count_per_table():
    tables = load_paper_tables()
    counts = {t.key: len(marker_mismatches(t)) for t in tables.all()}
    assert counts == {
        "performance": 11,
        "threshold_90": 5,
        "threshold_85": 2,
        "threshold_80": 2,
        "threshold_75": 2,
    }
