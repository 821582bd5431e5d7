"""Sources (results trees at any depth, tidy CSV, DreamerV3 scores); bad input is one line naming the file."""

import gzip
import json

import pytest

from md_bench.analysis.curves import read_scores_json, read_tidy_csv
from md_bench.analysis.sources import load_curves, source_kind
from md_bench.errors import UserError


def one_line(excinfo) -> str:
    msg = str(excinfo.value)
    assert "\n" not in msg
    return msg


def test_results_tree_finds_runs_at_any_depth(tmp_path, make_run):
    make_run(tmp_path, "dreamerv3", "walker_walk", 0, [0, 10], [1, 2])
    make_run(tmp_path, "dreamerv3", "walker_walk", 1, [0, 10], [3, 4], layout="deep/er/still/run_b")
    make_run(tmp_path, "md_h15", "dmc_walker_walk", 0, [0, 10], [5, 6], layout="flat")
    src = load_curves(str(tmp_path))
    assert sorted(src.curves.groupby(["algo", "seed"]).groups) == [
        ("dreamerv3", "0"),
        ("dreamerv3", "1"),
        ("md_h15", "0"),
    ]
    assert set(src.curves["task"]) == {"walker_walk"}  # dmc_ prefix dropped
    assert src.budgets == {"walker_walk": 10.0}


def test_partial_runs_are_excluded_by_default_and_listed(tmp_path, make_run):
    make_run(tmp_path, "a", "t", 0, [0, 10], [1, 2])
    make_run(tmp_path, "a", "t", 1, [0, 5], [1, 2], status="running", budget=10)
    make_run(tmp_path, "a", "t", 2, [0], [1], status="failed", budget=10)
    src = load_curves(str(tmp_path))
    assert set(src.curves["seed"]) == {"0"}
    note = next(n for n in src.notes if n.startswith("partial runs excluded"))
    assert "seed_1 (running, 5/10 steps)" in note and "seed_2 (failed, 0/10 steps)" in note
    assert "--include-partial" in note
    src = load_curves(str(tmp_path), include_partial=True)
    assert set(src.curves["seed"]) == {"0", "1", "2"}
    assert any(n.startswith("partial runs included") for n in src.notes)


def test_all_partial_is_an_error_that_names_the_switch(tmp_path, make_run):
    make_run(tmp_path, "a", "t", 0, [0, 5], [1, 2], status="running", budget=10)
    with pytest.raises(UserError, match="all 1 runs are partial; pass --include-partial") as e:
        load_curves(str(tmp_path))
    one_line(e)


def test_run_with_no_evaluations_names_its_eval_csv(tmp_path, make_run):
    run = make_run(tmp_path, "a", "t", 0, [], [])
    with pytest.raises(UserError) as e:
        load_curves(str(tmp_path))
    assert (
        one_line(e) == f"{run / 'eval.csv'}: no evaluations (only the header); the run has not logged any yet"
    )


def test_eval_csv_missing_column_non_numeric_and_duplicated_steps(tmp_path, make_run):
    run = make_run(tmp_path, "a", "t", 0, [0, 10], [1, 2])
    (run / "eval.csv").write_text("step,episodes\n0,10\n")
    with pytest.raises(UserError) as e:
        load_curves(str(tmp_path))
    assert one_line(e).startswith(f"{run / 'eval.csv'}: missing column(s) return")
    (run / "eval.csv").write_text("step,return,episodes\n0,1.0,10\n10,oops,10\n")
    with pytest.raises(UserError) as e:
        load_curves(str(tmp_path))
    assert one_line(e) == f"{run / 'eval.csv'}: line 3: column 'return' must be a finite number, got 'oops'"
    (run / "eval.csv").write_text("step,return,episodes\n0,1.0,10\n10,2.0,10\n10,3.0,10\n")
    with pytest.raises(UserError) as e:
        load_curves(str(tmp_path))
    assert one_line(e) == f"{run / 'eval.csv'}: duplicated step 10 for algo=a task=t seed=0 (lines 3 and 4)"


def test_training_episodes_ending_on_the_same_step_are_averaged(tmp_path, make_run):
    run = make_run(tmp_path, "a", "t", 0, [0, 10], [1, 2])
    (run / "scores.csv").write_text("step,return,length\n10,1.0,5\n10,3.0,5\n20,5.0,5\n")
    src = load_curves(str(tmp_path), curve="train", bin_steps=0)
    assert src.curves["return"].tolist() == [2.0, 5.0]
    # Binned into 10-step windows (0, 10] and (10, 20]: the same two points.
    assert load_curves(str(tmp_path), curve="train", bin_steps=10).curves["return"].tolist() == [2.0, 5.0]
    assert (
        "scores.csv (training episodes, sampled policy) of each run (--curve train)"
        in load_curves(str(tmp_path), curve="train").curve_text
    )


def test_run_json_problems(tmp_path, make_run):
    run = make_run(tmp_path, "a", "t", 0, [0], [1])
    (run / "run.json").write_text(
        json.dumps({"algo": "a", "task": "t", "seed": 0, "status": "paused", "env_steps": 0, "budget": 1})
    )
    with pytest.raises(UserError, match="status 'paused' is not one of running, done, failed") as e:
        load_curves(str(tmp_path))
    assert one_line(e).startswith(str(run / "run.json"))
    (run / "run.json").write_text("{}")
    with pytest.raises(UserError, match="missing key"):
        load_curves(str(tmp_path))


def test_same_seed_twice_names_both_directories(tmp_path, make_run):
    a = make_run(tmp_path, "a", "t", 0, [0], [1], layout="x")
    b = make_run(tmp_path, "a", "t", 0, [0], [1], layout="y")
    with pytest.raises(UserError) as e:
        load_curves(str(tmp_path))
    msg = one_line(e)
    assert str(a) in msg and str(b) in msg


def test_tidy_csv_errors_name_the_file_and_line(tmp_path):
    path = tmp_path / "c.csv"
    path.write_text("algo,task,seed,step\na,t,0,1\n")
    with pytest.raises(UserError) as e:
        read_tidy_csv(path)
    assert (
        one_line(e)
        == f"{path}: missing column(s) return; need algo,task,seed,step,return (found algo,task,seed,step)"
    )
    path.write_text("algo,task,seed,step,return\na,t,0,1,2\na,t,0,x,3\n")
    with pytest.raises(UserError) as e:
        read_tidy_csv(path)
    assert one_line(e) == f"{path}: line 3: column 'step' must be a finite number, got 'x'"
    path.write_text("algo,task,seed,step,return\na,t,0,1,2\na,t,0,1,3\n")
    with pytest.raises(UserError, match="duplicated step 1 for algo=a task=t seed=0 \\(lines 2 and 3\\)"):
        read_tidy_csv(path)
    path.write_text("algo,task,seed,step,return\na,t,0,1,\n")
    with pytest.raises(UserError, match="line 2: column 'return' must be a finite number"):
        read_tidy_csv(path)
    path.write_text("algo,task,seed,step,return\n")
    with pytest.raises(UserError, match="no rows"):
        read_tidy_csv(path)


def test_csv_partial_seed_is_excluded_unless_asked(tmp_path):
    path = tmp_path / "c.csv"
    rows = ["algo,task,seed,step,return"] + [f"a,t,{s},{x},1" for s in (0, 1) for x in (10, 20, 30)]
    rows += ["a,t,2,10,1"]  # seed 2 stops at 10 while the others reach 30
    path.write_text("\n".join(rows) + "\n")
    src = load_curves(str(path))
    assert set(src.curves["seed"]) == {"0", "1"}
    assert any("excluded" in n and "a/t/seed 2 (ends at 10)" in n for n in src.notes)
    assert set(load_curves(str(path), include_partial=True).curves["seed"]) == {"0", "1", "2"}


def test_dreamerv3_scores_json_and_gz(tmp_path):
    records = [
        {"task": "dmc_walker_walk", "method": "dreamerv3", "seed": "0", "xs": [0, 10], "ys": [1.0, 2.0]},
        {"task": "dmc_walker_walk", "method": "dreamerv3", "seed": 1, "xs": [5, 15], "ys": [3.0, 4.0]},
    ]
    plain, zipped = tmp_path / "s.json", tmp_path / "s.json.gz"
    plain.write_text(json.dumps(records))
    with gzip.open(zipped, "wt") as f:
        json.dump(records, f)
    for path in (plain, zipped):
        df = read_scores_json(path)
        assert set(df["task"]) == {"walker_walk"} and sorted(set(df["seed"])) == ["0", "1"]
        assert df["return"].tolist() == [1.0, 2.0, 3.0, 4.0]


def test_scores_json_errors(tmp_path):
    path = tmp_path / "s.json"
    path.write_text(json.dumps([{"task": "t", "method": "m", "seed": 0, "xs": [1, 2]}]))
    with pytest.raises(UserError) as e:
        read_scores_json(path)
    assert one_line(e) == f"{path}: record 0: missing key(s) ys; need task, method, seed, xs, ys"
    path.write_text(json.dumps([{"task": "t", "method": "m", "seed": 0, "xs": [1, 1], "ys": [1, 2]}]))
    with pytest.raises(UserError, match="record 0: duplicated step 1"):
        read_scores_json(path)
    path.write_text(json.dumps([{"task": "t", "method": "m", "seed": 0, "xs": [1], "ys": ["a"]}]))
    with pytest.raises(UserError) as e:
        read_scores_json(path)
    assert one_line(e) == f'{path}: record 0: ys[0] must be a finite number, got "a"'
    path.write_text(json.dumps([{"task": "t", "method": "m", "seed": 0, "xs": [1, 2], "ys": [1.0, None]}]))
    with pytest.raises(UserError) as e:
        read_scores_json(path)
    assert one_line(e) == f"{path}: record 0: ys[1] must be a finite number, got null"
    path.write_text("[{")
    with pytest.raises(UserError, match="not a readable JSON scores file"):
        read_scores_json(path)


def test_unknown_source_is_one_clear_line(tmp_path):
    with pytest.raises(UserError) as e:
        source_kind(str(tmp_path / "nope"))
    assert "no such file or directory; SOURCE is 'paper', a results directory" in one_line(e)
    odd = tmp_path / "x.parquet"
    odd.write_text("")
    with pytest.raises(UserError, match="unknown kind of source"):
        source_kind(str(odd))
    with pytest.raises(UserError, match="the paper ships tables, not learning curves"):
        load_curves("paper")
