"""The test sweep: 2 probe algos x 2 seeds on Three-Ring (state observations), 600 env steps per run.

Each run evaluates at 200, 400 and 600 env steps, writes a periodic checkpoint at 300 and makes
(600 - 100) * 64 // (4 * 8) = 1000 updates.
"""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PLUGIN = "tests.launch.probe_plugin"
STEPS = 600
EVAL_STEPS = [200, 400, 600]
UPDATES = (STEPS - 100) * 64 // (4 * 8)
SET = ["run.prefill=100", "run.train_ratio=64", "run.eval_every=200", "run.checkpoint_every=300",
       "run.log_every=5", "run.tensorboard=false", "replay.batch_size=4", "replay.batch_length=8",
       "run.eval_episodes=1"]
KEYS = ["probe/three_ring/seed_0", "probe/three_ring/seed_1", "probe_b/three_ring/seed_0",
        "probe_b/three_ring/seed_1"]


def sweep_argv(results, *extra, algos="probe,probe_b", seeds="2"):
    """``md-bench run`` arguments of the test sweep."""
    return ["run", "--algo", algos, "--env", "three_ring", "--seeds", seeds, "--obs", "state",
            "--steps", str(STEPS), "--results", str(results), *extra, "--set", *SET]


def run_dir(results, key):
    algo, task, seed = key.split("/")
    return Path(results) / "three-ring" / algo / task / seed


def steps_in(path):
    with open(path) as handle:
        return [int(row["step"]) for row in csv.DictReader(handle)]


def logged_updates(path):
    return [json.loads(line)["updates"] for line in Path(path).read_text().splitlines()]


def meta(results, key):
    return json.loads((run_dir(results, key) / "run.json").read_text())


def assert_complete(results, keys=KEYS):
    """Every run done, and its logs hold each row exactly once (no gap, no duplicate).

    Training episodes are 500 env steps; a run that never resumed logs one at 500. A resumed run restarts
    the episode that was in flight at its checkpoint (the loop does not save env state), so it may log none.
    """
    for key in keys:
        folder = run_dir(results, key)
        assert meta(results, key)["status"] == "done", key
        assert meta(results, key)["updates"] == UPDATES, key
        assert steps_in(folder / "eval.csv") == EVAL_STEPS, key
        assert logged_updates(folder / "metrics.jsonl") == list(range(5, UPDATES + 1, 5)), key
        scores = steps_in(folder / "scores.csv")
        assert scores == sorted(set(scores)) and all(s <= STEPS for s in scores), key
        if meta(results, key).get("episodes") == 1:
            assert scores == [500], key


def spawn_sweep(argv, log_path, **env):
    """The sweep as its own process (``md-bench`` with the sweep options), output to ``log_path``."""
    with open(log_path, "ab") as log:
        return subprocess.Popen([sys.executable, "-m", "tests.launch.sweep_main", *argv], cwd=REPO,
                                env={**os.environ, **env}, stdout=log, stderr=subprocess.STDOUT)
