"""MD's diagnostics from a hand-written run directory: second-half means and where the starts fall."""

import json
import math

import numpy as np
import pytest

from md_bench.study.diagnostics import run_diagnostics
from md_bench.study.rundata import read_run
from md_envs.three_ring.geometry import RingGeometry

GEOMETRY = RingGeometry()
GATE_1 = 0.46 * np.array([math.cos(math.pi / 8), math.sin(math.pi / 8)])  # gateway 1->2 on wall 1


def _run_dir(tmp_path):
    path = tmp_path / "run"
    (path / "starts").mkdir(parents=True)
    (path / "run.json").write_text(json.dumps({"status": "done", "budget": 1000, "env_steps": 1000}))
    rows = [  # the row at step 400 is in the first half of the 1000-step budget: left out
        {"step": 400, "md/psi_generated": 10.0, "md/psi_replay": 10.0, "md/cycle_err_generated": 9.0},
        {"step": 600, "md/psi_generated": 1.0, "md/psi_replay": 0.5, "md/cycle_err_generated": 0.2,
         "md/cycle_err_imagined": 0.4},
        {"step": 900, "md/psi_generated": 3.0, "md/psi_replay": 1.5, "md/cycle_err_generated": 0.4,
         "md/cycle_err_imagined": 0.8},
    ]
    (path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    # decoded state obs are positions / 1 m; 1.5 is off the 2 m x 2 m field
    early = np.array([[1.5, 0.0, 0, 0], [0.0, 1.2, 0, 0], [0.34, 0.0, 0, 0]], np.float32)
    last = np.array([[*GATE_1, 0, 0], [1.5, 0.0, 0, 0], [0.0, 0.58, 0, 0],  # generated
                     [0.34, 0.0, 0, 0], [*GATE_1, 0, 0]], np.float32)  # replayed
    np.savez(path / "starts" / "update_00000010.npz", env_step=300, updates=10, obs=early,
             generated=np.array([True, True, False]))
    np.savez(path / "starts" / "update_00000020.npz", env_step=800, updates=20, obs=last,
             generated=np.array([True, True, True, False, False]))
    return path


def test_diagnostics_by_hand(tmp_path):
    row = run_diagnostics(read_run("md", 0, _run_dir(tmp_path), 1000), GEOMETRY)
    assert row["metric_rows"] == 2
    assert row["psi_generated"] == pytest.approx(2.0) and row["psi_replay"] == pytest.approx(1.0)
    assert row["cycle_err_generated"] == pytest.approx(0.3)
    assert row["cycle_err_imagined"] == pytest.approx(0.6)
    # generated starts: 2 early (both off the field) + 3 last (one off): 3 of 5 off; in the last, 1 of 3
    assert row["generated_starts"] == 5
    assert row["generated_off_field"] == pytest.approx(3 / 5)
    assert row["generated_off_field_last"] == pytest.approx(1 / 3)
    # within 0.12 m of a gateway in the last snapshot: generated 1 of 3, replayed 1 of 2
    assert row["generated_at_gateway"] == pytest.approx(1 / 3)
    assert row["replayed_at_gateway"] == pytest.approx(1 / 2)
    # two discs of 0.12 m, both inside the rings, over the rings' annulus 0.22..0.94 m
    area = 2 * math.pi * 0.12**2 / (math.pi * (0.94**2 - 0.22**2))
    assert row["rings_at_gateway"] == pytest.approx(area, abs=1e-3)


def test_an_algo_without_md_metrics_gets_nan(tmp_path):
    path = _run_dir(tmp_path)
    (path / "metrics.jsonl").write_text(json.dumps({"step": 900, "loss/world_model": 1.0}) + "\n")
    row = run_diagnostics(read_run("dreamerv3", 0, path, 1000), GEOMETRY)
    assert row["metric_rows"] == 1
    assert math.isnan(row["psi_generated"]) and math.isnan(row["cycle_err_imagined"])
