"""bf16 autocast learns what fp32 learns: DreamerV3 on the SignMatch probe reaches one threshold both ways.

The run is tests/training/test_learning.py's (same overrides, seed 0); only ``agent.precision`` differs.
SignMatch's optimal return is 20 and a random policy's 0 in expectation; both precisions must reach 15.
On CPU, bf16 autocast is emulated and no faster at these sizes, so the pair is marked slow
(docs/backbone.md, "Precision", has the measured returns and times).
"""

import json
import time

import pytest

from md_bench.training import resolve_config, train
from tests.training.test_learning import FAST

THRESHOLD = 15.0  # test_learning's bar for fp32


@pytest.mark.slow
@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_sign_match_is_learned_in_either_precision(tmp_path, precision):
    cfg = resolve_config("dreamerv3", "tiny", "sign_match", FAST + [f"agent.precision={precision}"])
    start = time.perf_counter()
    result = train(cfg, tmp_path / "run")
    seconds = time.perf_counter() - start
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert meta["config"]["agent"]["precision"] == precision
    got = f"{precision}: eval return {result.last_eval} after {result.env_steps} env steps, {seconds:.0f} s"
    print("\n" + got)
    assert result.status == "done"
    assert result.last_eval >= THRESHOLD, f"{got} (optimal 20, random 0)"


def test_the_default_precision_runs_and_is_recorded_resolved(tmp_path):
    short = [o for o in FAST if not o.startswith("run.steps=")] + ["run.steps=300", "run.device=cpu"]
    result = train(resolve_config("dreamerv3", "tiny", "sign_match", short), tmp_path / "run")
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert result.status == "done" and meta["device"] == "cpu"
    assert meta["config"]["agent"]["precision"] == "fp32"  # "auto" on CPU, as it ran
