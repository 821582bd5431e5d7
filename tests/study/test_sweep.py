"""The study's sweep order (seeds interleaved across algos) and which runs count as finished."""

import json

import pytest

from md_bench.errors import UserError
from md_bench.study import sweep
from md_bench.study.report import study_prefill
from md_bench.study.three_ring import BUDGETS


def _request(tmp_path, jobs, seeds=(0, 1, 2), budget="smoke"):
    return sweep.SweepRequest(BUDGETS[budget], ["md", "dreamerv3"], list(seeds), tmp_path / "runs", jobs=jobs,
                              task="three_ring_easy")


def _plan(requests):
    return [(part.algos, part.seeds, part.task) for part in requests]


def _mark_done(spec, config=None):
    spec.out.mkdir(parents=True)
    meta = {"status": "done", "env_steps": spec.budget, "budget": spec.budget,
            "config": spec.config().to_dict() if config is None else config}
    (spec.out / "run.json").write_text(json.dumps(meta))


def test_one_run_at_a_time_alternates_the_algos_seed_by_seed(tmp_path):
    both = ["md", "dreamerv3"]
    assert _plan(sweep.pending_requests(_request(tmp_path, jobs=1))) == [
        (both, [0], "three_ring_easy"), (both, [1], "three_ring_easy"), (both, [2], "three_ring_easy")]
    # 4 runs at a time: two seeds of both algos per sweep; None (one per GPU): every seed in one sweep
    assert _plan(sweep.pending_requests(_request(tmp_path, jobs=4))) == [
        (both, [0, 1], "three_ring_easy"), (both, [2], "three_ring_easy")]
    assert _plan(sweep.pending_requests(_request(tmp_path, jobs=None, budget="full"))) == [
        (both, [0, 1, 2], "three_ring_easy")]


def test_finished_runs_are_left_out_of_the_sweep(tmp_path):
    request = _request(tmp_path, jobs=1)
    specs = {(s.algo, s.seed): s for s in sweep.specs(request)}
    _mark_done(specs["dreamerv3", 1])
    _mark_done(specs["md", 2])
    _mark_done(specs["dreamerv3", 2])
    assert _plan(sweep.pending_requests(request)) == [
        (["md", "dreamerv3"], [0], "three_ring_easy"), (["md"], [1], "three_ring_easy")]


def test_a_committed_run_stays_finished_when_the_config_gains_or_loses_a_field(tmp_path):
    spec = sweep.specs(_request(tmp_path, jobs=1, seeds=(0,)))[0]
    config = spec.config().to_dict()
    del config["run"]["eval_every"]  # written by an older md-bench without this field
    config["run"]["retired_field"] = 7  # a field a later md-bench dropped
    _mark_done(spec, config)
    assert sweep.finished(spec)


def test_a_finished_run_with_another_value_is_a_one_line_error(tmp_path):
    spec = sweep.specs(_request(tmp_path, jobs=1, seeds=(0,)))[0]
    config = spec.config().to_dict()
    config["run"]["train_ratio"] = 999
    _mark_done(spec, config)
    with pytest.raises(UserError, match=r"run.train_ratio: 999.0 there, 16.0 asked.*another --runs"):
        sweep.finished(spec)


def test_unfinished_runs_are_not_finished(tmp_path):
    spec = sweep.specs(_request(tmp_path, jobs=1, seeds=(0,)))[0]
    assert not sweep.finished(spec)  # no directory
    spec.out.mkdir(parents=True)
    (spec.out / "run.json").write_text(json.dumps({"status": "running", "config": spec.config().to_dict()}))
    assert not sweep.finished(spec)


def test_the_post_prefill_clock_starts_at_the_prefill_the_runs_were_trained_with(tmp_path):
    """The mech budget's prefill comes from its preset (1000), not from the budget's own settings."""
    for budget, prefill in (("mech", 1000), ("cpu", 1000), ("smoke", 300)):
        request = sweep.SweepRequest(BUDGETS[budget], ["md", "dreamerv3", "dreamerv3_oracle"], [0, 1],
                                     tmp_path / budget, task="three_ring_medium")
        assert study_prefill(sweep.specs(request)) == prefill, budget
    mixed = [spec for budget in ("mech", "smoke") for spec in sweep.specs(
        sweep.SweepRequest(BUDGETS[budget], ["md"], [0], tmp_path / budget, task="three_ring_medium"))]
    with pytest.raises(UserError, match="different prefills"):
        study_prefill(mixed)
