"""A run's summary says when its guards are out of range (issue 26): the rules by hand, then end to end."""

import json

import pytest

from md_bench.launch.status import collect_status, format_status
from md_bench.training import train
from md_bench.training.guard_notes import WINDOW, guard_notes, guard_notes_of_file
from tests.training.probe_agent import probe_config


def test_cycle_ratio_reads_the_median_of_the_last_rows():
    early = [{"guard/cycle_err_ratio": 9.0}] * 50  # old rows outside the window decide nothing
    late = [{"guard/cycle_err_ratio": v} for v in (0.5, 3.0, 2.0, 2.5, 0.2, 4.0, 2.2, 0.1, 2.4, 2.6)]
    (line,) = guard_notes(early + late)
    assert "off the model's manifold" in line and "2.30x" in line  # median of the 10 late values
    assert f"last {WINDOW} logged rows" in line and "0.023" in line
    assert guard_notes(early + [{"guard/cycle_err_ratio": 0.4}] * WINDOW) == []  # in range: no line


def test_gap_share_rule_rows_without_guards_and_non_finite_values():
    (line,) = guard_notes([{"guard/ruf_gap_share": 0.93}] * 3)
    assert "93%" in line and "last 3 logged rows" in line and "ruf_boot" in line
    assert guard_notes([{"guard/ruf_gap_share": 0.4}]) == []
    assert guard_notes([{"loss/actor": 1.0}] * 20) == []  # agents without guards: nothing to say
    assert guard_notes([{"guard/cycle_err_ratio": float("nan")}, {"guard/cycle_err_ratio": "x"}]) == []


def test_a_torn_metrics_file_gives_what_reads(tmp_path):
    path = tmp_path / "metrics.jsonl"
    assert guard_notes_of_file(path) == []  # missing
    path.write_text(json.dumps({"guard/cycle_err_ratio": 1.6}) + "\n" + '{"guard/cycle_er')
    (line,) = guard_notes_of_file(path)
    assert "1.60x" in line


@pytest.mark.usefixtures("probe_algo")
@pytest.mark.parametrize("ratio,expect", [(1.7, True), (0.02, False)])
def test_the_run_summary_run_json_and_status_carry_the_guard(tmp_path, ratio, expect):
    result = train(probe_config(f"agent.cycle_ratio={ratio}", steps=400), tmp_path / "runs" / "s" / "probe"
                   / "three_ring" / "seed_0")
    assert result.status == "done"
    assert bool(result.guard_notes) == expect
    meta = json.loads((result.path / "run.json").read_text())
    assert meta["guard_notes"] == result.guard_notes
    table = format_status(collect_status(tmp_path / "runs"), tmp_path / "runs")
    assert ("guard: generated starts are off the model's manifold" in table) == expect
