"""``md-bench study three-ring``: one-line user errors, and a dry run that writes nothing."""

import pytest

from md_bench import agents
from md_bench.cli import main
from md_bench.errors import UserError
from md_bench.study.three_ring import BUDGETS


def test_an_algo_missing_from_the_registry_is_one_line(monkeypatch, tmp_path, capsys):
    real_get = agents.get

    def without_md(algo):
        if algo == "md":
            raise UserError(f"unknown algo {algo!r}; known: dreamerv3")
        return real_get(algo)

    monkeypatch.setattr(agents, "get", without_md)
    code = main(["study", "three-ring", "--budget", "smoke", "--algos", "md", "--runs", str(tmp_path / "r"),
                 "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2
    assert err == "md-bench: error: unknown algo 'md'; known: dreamerv3\n"
    assert not (tmp_path / "r").exists() and not (tmp_path / "o").exists()


def test_unknown_budget_is_refused(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["study", "three-ring", "--budget", "huge"])
    assert exit_info.value.code == 2
    assert "invalid choice: 'huge'" in capsys.readouterr().err


def test_dry_run_lists_every_run_and_the_sweep_command(tmp_path, capsys):
    code = main(["study", "three-ring", "--budget", "cpu", "--algos", "dreamerv3", "--seeds", "3,",
                 "--runs", str(tmp_path / "r"), "--out", str(tmp_path / "o"), "--dry-run"])
    out = capsys.readouterr().out
    assert code == 0
    assert "1 runs: 1 to start" in out and "dreamerv3/three_ring/seed_3" in out
    assert f"run.steps={BUDGETS['cpu'].steps}" in out and "env.obs=state" in out
    assert "md-bench run --algo dreamerv3 --env three_ring --preset tiny --seeds 3," in out
    assert not (tmp_path / "r").exists() and not (tmp_path / "o").exists()


def test_unknown_difficulty_is_one_line(tmp_path, capsys):
    code = main(["study", "three-ring", "--budget", "smoke", "--difficulty", "easy,brutal",
                 "--runs", str(tmp_path / "r"), "--out", str(tmp_path / "o")])
    assert code == 2
    err = capsys.readouterr().err
    assert err == "md-bench: error: --difficulty takes a comma list of levels from easy, medium, hard, " \
        "got 'easy,brutal'\n"


def test_dry_run_per_level_with_an_md_variant(tmp_path, capsys):
    code = main(["study", "three-ring", "--budget", "cpu", "--difficulty", "medium,easy", "--algos",
                 "md_no_ruf,dreamerv3", "--seeds", "1", "--runs", str(tmp_path / "r"), "--out",
                 str(tmp_path / "o"), "--dry-run"])
    out = capsys.readouterr().out
    assert code == 0
    assert "levels to train: easy, medium" in out  # easiest first, whatever the order given
    assert out.index("md_no_ruf/three_ring_easy/seed_0") < out.index("md_no_ruf/three_ring_medium/seed_0")
    assert "dreamerv3/three_ring_medium/seed_0" in out
    assert "--env three_ring_easy" in out and "--env three_ring_medium" in out
    assert not (tmp_path / "r").exists() and not (tmp_path / "o").exists()


def test_default_directories_are_the_committed_ones(capsys):
    assert main(["study", "three-ring", "--budget", "cpu", "--algos", "dreamerv3", "--seeds", "0,",
                 "--difficulty", "easy", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "results/three_ring/cpu/runs;" in out and "outputs to" in out and "results/three_ring/cpu\n" in out
