"""Sweep expansion, run naming, and what a sweep does with each run (skip, resume, retry, wait)."""

import json

import pytest

from md_bench.errors import UserError
from md_bench.launch import commands
from md_bench.launch.lock import RunLock
from md_bench.launch.plan import classify, expand, parse_seeds, resolve_tasks
from md_bench.training.run_dir import RunDir
from tests.launch import sweep_main
from tests.launch.probe_sweep import SET, sweep_argv


@pytest.mark.parametrize("text, seeds", [
    ("5", [0, 1, 2, 3, 4]), ("1", [0]), ("0,3,4", [0, 3, 4]), ("7,", [7]), ("3,3,1", [3, 1]),
])
def test_seeds_are_a_count_or_a_list(text, seeds):
    assert parse_seeds(text) == seeds


@pytest.mark.parametrize("text", ["0", "-2", "x", "1,b", "1,-1"])
def test_bad_seeds_are_one_line_user_errors(text):
    with pytest.raises(UserError, match="--seeds"):
        parse_seeds(text)


def test_suite_expands_into_one_directory_per_algo_task_seed(tmp_path):
    tasks = resolve_tasks("dmc20", [])
    specs = expand(["probe", "probe_b"], tasks, parse_seeds("5"), "tiny", ["run.steps=1000"], tmp_path)
    assert len(tasks) == 20 and len(specs) == 2 * 20 * 5
    assert specs[0].out == tmp_path / "dmc20" / "probe" / "acrobot_swingup" / "seed_0"
    assert specs[-1].out == tmp_path / "dmc20" / "probe_b" / "walker_walk" / "seed_4"
    assert len({s.out for s in specs}) == len(specs)
    assert {s.budget for s in specs} == {1000}
    assert specs[7].key == "probe/cartpole_balance/seed_2"
    assert specs[7].all_overrides() == ["run.steps=1000", "run.seed=2"]
    assert specs[7].config().run.seed == 2


def test_names_do_not_depend_on_time_or_spelling(tmp_path):
    tasks = resolve_tasks("dmc20", ["dmc_walker_walk", "cheetah_run"])
    first = expand(["probe"], tasks, [0], "tiny", [], tmp_path)
    again = expand(["probe"], resolve_tasks(None, ["walker_walk", "cheetah_run"]), [0], "tiny", [], tmp_path)
    suite = tmp_path / "dmc20" / "probe"
    assert [s.out for s in first] == [s.out for s in again] == [suite / "walker_walk" / "seed_0",
                                                                suite / "cheetah_run" / "seed_0"]


def test_duplicate_runs_collapse(tmp_path):
    specs = expand(["probe", "probe"], ["walker_walk", "dmc_walker_walk"], [1, 1], "tiny", [], tmp_path)
    assert [s.key for s in specs] == ["probe/walker_walk/seed_1"]


def test_task_outside_the_suite_is_refused():
    with pytest.raises(UserError, match="task .three_ring. is not in suite dmc20; its tasks: acrobot_"):
        resolve_tasks("dmc20", ["three_ring"])


def _args(*argv):
    parser = sweep_main.cli._parser()
    sub = sweep_main._subparsers(parser)
    if not sweep_main._wired(parser):
        commands.add_sweep_arguments(sub.choices["run"])
    return parser.parse_args(["run", *argv])


@pytest.mark.parametrize("argv, sweep", [
    ([], False), (["--seed", "3"], False), (["--algo", "probe"], False), (["--seeds", "3"], True),
    (["--algo", "md,dreamerv3"], True), (["--env", "walker_walk,cheetah_run"], True),
    (["--suite", "dmc20"], True), (["--tasks", "walker_walk"], True),
])
def test_what_counts_as_a_sweep(argv, sweep):
    assert commands.is_sweep(_args(*argv)) is sweep


@pytest.mark.parametrize("argv, message", [
    (["--seeds", "2", "--seed", "1"], "give --seed for one run or --seeds for a sweep, not both"),
    (["--seeds", "2", "--out", "somewhere"], "--out names one run's directory"),
    (["--suite", "dmc20", "--env", "walker_walk"], "with --suite pick tasks with --tasks a,b"),
    (["--algo", "probe,nope", "--seeds", "1"], "unknown algo 'nope'"),
    (["--suite", "nope"], "unknown suite 'nope'"),
])
def test_sweep_mistakes_are_user_errors(argv, message, tmp_path):
    algo = [] if "--algo" in argv else ["--algo", "probe"]
    with pytest.raises(UserError, match=message):
        commands.plan_sweep(_args(*algo, *argv, "--results", str(tmp_path)), [])


def _spec(tmp_path, seed=0, overrides=("run.steps=600",)):
    return expand(["probe"], ["three_ring"], [seed], "tiny", list(overrides), tmp_path)[0]


def _write_run(spec, status, env_steps=0, error=None, checkpoint_steps=None, config=None):
    run = RunDir(spec.out)
    run.write_meta({"status": status, "env_steps": env_steps, "budget": spec.budget, "error": error,
                    "config": config or spec.config().to_dict()})
    if checkpoint_steps is not None:
        (spec.out / "checkpoint").mkdir()
        state = {"counters": {"env_steps": checkpoint_steps}, "replay": {"counts": []}, "logs": {}}
        (spec.out / "checkpoint" / "state.json").write_text(json.dumps(state))


def test_each_run_is_skipped_resumed_retried_or_waited_for(tmp_path):
    new, done, failed, partial, held = (_spec(tmp_path, seed) for seed in range(5))
    _write_run(done, "done", env_steps=600)
    _write_run(failed, "failed", error="non-finite loss (loss/probe) at update 9", checkpoint_steps=300)
    _write_run(partial, "running", checkpoint_steps=300)
    with RunLock(held.out):
        states = [(p.state, p.env_steps) for p in (classify(s) for s in (new, done, failed, partial, held))]
        assert states == [("new", 0), ("done", 600), ("failed", 300), ("resume", 300), ("running", 0)]
        assert classify(held).holder is not None
        assert classify(failed).error == "non-finite loss (loss/probe) at update 9"
        assert classify(failed, retry_failed=True).state == "retry"
    assert classify(held).state == "new", "a released lock leaves nothing behind that looks like a run"
    assert [classify(s).to_launch for s in (new, done, failed, partial)] == [True, False, False, True]


def test_a_different_config_in_a_run_directory_is_refused(tmp_path):
    spec = _spec(tmp_path)
    other = _spec(tmp_path, overrides=("run.steps=600", "run.train_ratio=32"))
    _write_run(spec, "running", config=other.config().to_dict())
    with pytest.raises(UserError, match=r"different config \(run.train_ratio: 32.0 there, 128.0 asked"):
        classify(spec)
    _write_run(spec, "running", config={**spec.config().to_dict(), "run": {**spec.config().to_dict()["run"],
                                                                             "device": "cuda"}})
    assert classify(spec).state == "resume", "run.device may change between attempts"


def test_dry_run_prints_the_plan_and_writes_nothing(tmp_path, capsys):
    assert sweep_main.main([*sweep_argv(tmp_path / "res", "--dry-run")]) == 0
    out = capsys.readouterr().out
    assert f"sweep in {tmp_path / 'res'}: 4 runs: 4 to start" in out
    assert "  new      probe_b/three_ring/seed_1" in out
    assert "each run is: md-bench run --algo probe --env three_ring --preset tiny --seed 0 --out " in out
    assert " ".join(SET) in out
    assert not (tmp_path / "res").exists()
