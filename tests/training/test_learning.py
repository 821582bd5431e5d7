"""DreamerV3 learns a probe task end to end through ``train``, and stops learning when the actor is cut.

SignMatch (md_envs.probes): optimal return 20, a random policy 0 in expectation. The learning rates are
raised (1e-3) and the horizon shortened so the test runs in under a minute per variant on one CPU core.
"""

import json

from md_bench.agents.dreamerv3 import DreamerV3
from md_bench.training import resolve_config, train
from md_bench.training.replay import Replay
from tests.resume import kill_and_resume

FAST = [
    "run.steps=1600",
    "run.eval_every=200",
    "run.eval_episodes=3",
    "run.prefill=200",
    "run.train_ratio=64",
    "replay.batch_length=16",
    "agent.actor_critic.horizon=5",
    "agent.world_model.optim.lr=1e-3",
    "agent.actor_critic.actor_optim.lr=1e-3",
    "agent.actor_critic.critic_optim.lr=1e-3",
    "run.tensorboard=false",
    "run.progress=false",
]


def _train(tmp_path, *extra):
    cfg = resolve_config("dreamerv3", "tiny", "sign_match", FAST + list(extra))
    return train(cfg, tmp_path / "run")


def test_dreamerv3_learns_sign_match(tmp_path):
    result = _train(tmp_path)
    assert result.status == "done"
    assert result.last_eval >= 15.0, f"eval return {result.last_eval} (optimal 20, random 0)"


def test_cutting_the_actor_gradient_breaks_learning(tmp_path):
    result = _train(tmp_path, "agent.actor_critic.actor_optim.lr=0")
    assert result.last_eval < 8.0, f"eval return {result.last_eval} although the actor never updates"


def test_dreamerv3_kill_and_resume(tmp_path, monkeypatch):
    short = ["run.steps=600", "run.checkpoint_every=300", "run.log_every=10"]
    # killed at update 180, past the checkpoint at 300 env steps (50 updates)
    result = kill_and_resume(tmp_path, monkeypatch, "dreamerv3", DreamerV3, FAST + short, kill_at_update=180)
    reference, resumed = result.reference, result.resumed
    assert resumed.resumed_from == 300 and resumed.env_steps == 600
    state = json.loads((tmp_path / "run" / "checkpoint" / "state.json").read_text())
    assert state["counters"]["env_steps"] == 600
    evals = (tmp_path / "run" / "eval.csv").read_text().splitlines()
    assert [line.split(",")[0] for line in evals] == ["step", "200", "400", "600"]
    # the replay holds as many rows as the uninterrupted run (reset rows aside, same env steps)
    final = json.loads((tmp_path / "run" / "checkpoint" / "state.json").read_text())["replay"]["counts"]
    ref_final = json.loads((tmp_path / "reference" / "checkpoint" / "state.json").read_text())["replay"][
        "counts"
    ]
    assert abs(final[0] - ref_final[0]) <= 2, (final, ref_final)
    restored = Replay(100_000, 1, (2,), "float32", (1,), "float32")
    restored.restore(tmp_path / "run" / "replay", {"counts": final, "rng": restored.rng.bit_generator.state})
    assert len(restored) == final[0]
    assert reference.last_eval is not None
