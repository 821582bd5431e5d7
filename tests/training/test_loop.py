"""The loop's bookkeeping with a probe agent: counters, schedules, files, resume, failure."""

import csv
import json

import pytest

from md_bench.errors import UserError
from md_bench.training import RunFailed, train
from md_bench.training.run_dir import RunDir
from tests.training.probe_agent import probe_config as _cfg

pytestmark = pytest.mark.usefixtures("probe_algo")


def _rows(path):
    with open(path) as handle:
        return list(csv.DictReader(handle))


def test_counts_schedules_and_files(tmp_path):
    result = train(_cfg(), tmp_path / "run")
    assert result.status == "done" and result.env_steps == 1200
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert meta["status"] == "done" and meta["env_steps"] == 1200 and meta["budget"] == 1200
    # updates owed: floor((policy_steps - prefill) * ratio / (B*T)) = (1200 - 100) * 64 // 32
    assert meta["updates"] == 2200
    evals = _rows(tmp_path / "run" / "eval.csv")
    assert [int(r["step"]) for r in evals] == [400, 800, 1200]
    scores = _rows(tmp_path / "run" / "scores.csv")
    assert [int(r["step"]) for r in scores] == [500, 1000] and all(int(r["length"]) == 500 for r in scores)
    metrics = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert [m["updates"] for m in metrics] == list(range(5, 2201, 5))
    assert {"loss/probe", "probe/weight", "step"} <= set(metrics[0])
    # a finished run is not rerun
    again = train(_cfg(), tmp_path / "run")
    assert again.message == "already finished; not rerun"


def test_resume_continues_counters_and_logs_without_gaps(tmp_path, monkeypatch):
    out = tmp_path / "run"
    train(_cfg(), tmp_path / "reference")
    monkeypatch.setenv(
        "PROBE_CRASH_AT_UPDATE", "2100"
    )  # past the checkpoint at 1000 env steps (1800 updates)
    with pytest.raises(SystemExit):
        train(_cfg(), out)
    assert RunDir(out).read_meta()["status"] == "running"
    logged = [json.loads(line)["updates"] for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert logged[-1] == 2095, "rows past the checkpoint exist, so resume must truncate them"
    monkeypatch.delenv("PROBE_CRASH_AT_UPDATE")
    resumed = train(_cfg(), out)
    assert resumed.resumed_from == 1000 and resumed.env_steps == 1200
    ref = tmp_path / "reference"
    for name in ("eval.csv", "scores.csv"):
        assert [r["step"] for r in _rows(out / name)] == [r["step"] for r in _rows(ref / name)], name
    updates = [json.loads(line)["updates"] for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert updates == list(range(5, 2201, 5)), "no metric row missing or duplicated"
    assert RunDir(out).read_meta()["updates"] == 2200


def test_different_config_is_refused_in_one_line(tmp_path):
    train(_cfg(steps=600), tmp_path / "run")
    with pytest.raises(
        UserError, match=r"belongs to a different config \(run.train_ratio: 64.0 there, 32.0 asked\)"
    ):
        train(_cfg("run.train_ratio=32", steps=600), tmp_path / "run")


def test_non_finite_loss_marks_failed_and_keeps_the_last_checkpoint(tmp_path):
    out = tmp_path / "run"
    with pytest.raises(RunFailed, match="non-finite loss \\(loss/probe\\) at update 1500"):
        train(_cfg("agent.nan_at_update=1500"), out)
    meta = RunDir(out).read_meta()
    assert meta["status"] == "failed" and "non-finite" in meta["error"]
    state = json.loads((out / "checkpoint" / "state.json").read_text())
    assert state["counters"]["env_steps"] == 500 and state["counters"]["updates"] < 1500


def test_a_finished_run_given_a_larger_budget_continues(tmp_path):
    train(_cfg(steps=800), tmp_path / "run")
    longer = train(_cfg(steps=1200), tmp_path / "run")
    assert longer.resumed_from == 800 and longer.env_steps == 1200
    assert [int(r["step"]) for r in _rows(tmp_path / "run" / "eval.csv")] == [400, 800, 1200]
    meta = RunDir(tmp_path / "run").read_meta()
    assert meta["status"] == "done" and meta["budget"] == 1200 and meta["config"]["run"]["steps"] == 1200
    assert train(_cfg(steps=1000), tmp_path / "run").message == "already finished; not rerun"
