"""Same seed, config and device (CPU): the same losses and returns; each env instance its own seed."""

import json

import numpy as np

import md_envs
from md_bench.training import resolve_config, train
from md_bench.training.env_pool import EnvPool, env_seeds

SHORT = [
    "run.steps=300",
    "run.prefill=100",
    "run.train_ratio=32",
    "replay.batch_size=4",
    "replay.batch_length=16",
    "run.eval_every=150",
    "run.eval_episodes=2",
    "run.log_every=5",
    "run.tensorboard=false",
    "run.progress=false",
    "run.device=cpu",
    "env.num_envs=2",
    "agent.actor_critic.horizon=5",
]


def _metrics(path):
    rows = [json.loads(line) for line in (path / "metrics.jsonl").read_text().splitlines()]
    for row in rows:
        del row["wall_time"]
    return rows


def test_two_runs_with_the_same_seed_log_identical_metrics(tmp_path):
    runs = {}
    for name, seed in (("a", 0), ("b", 0), ("c", 1)):
        cfg = resolve_config("dreamerv3", "tiny", "sign_match", SHORT + [f"run.seed={seed}"])
        train(cfg, tmp_path / name)
        runs[name] = tmp_path / name
    a, b, c = (_metrics(runs[k]) for k in "abc")
    assert len(a) == 20 and a[0]["updates"] == 5, "the first 100 updates, every 5"
    assert a == b, "same seed: bitwise identical losses"
    assert a != c, "another seed gives other losses"
    for name in ("eval.csv", "scores.csv", "episodes.jsonl"):
        assert (runs["a"] / name).read_text() == (runs["b"] / name).read_text(), name


def test_each_env_instance_gets_its_own_seed_from_the_run_seed():
    seeds = env_seeds(7, 0, 4)
    assert len(set(seeds)) == 4, "no two env instances share a seed"
    assert seeds == env_seeds(7, 0, 4), "a function of the run seed"
    assert not set(seeds) & set(env_seeds(8, 0, 4)), "another run seed, other env seeds"
    assert not set(seeds) & set(env_seeds(7, 1, 4)), "a resumed run does not replay its episodes"
    assert env_seeds(7, 0, 2) == seeds[:2], "adding envs keeps the seeds of the first ones"

    def make():
        return md_envs.make("three_ring", obs_type="state")

    pool, twin = EnvPool(make, 3, env_seeds(7, 0, 3)), EnvPool(make, 3, env_seeds(7, 0, 3))
    first = pool.rows.obs
    np.testing.assert_array_equal(first, twin.rows.obs)
    assert len({tuple(row) for row in first.round(6)}) == 3, "each env starts from its own state"
    actions = np.zeros((3, *pool.action_space.shape), np.float32)
    for _ in range(5):
        np.testing.assert_array_equal(pool.step(actions)[0].obs, twin.step(actions)[0].obs)
    pool.close()
    twin.close()


def test_evaluations_and_videos_do_not_change_training(tmp_path, monkeypatch):
    from md_bench import agents
    from md_bench.config import apply_overrides
    from md_bench.training import make_config
    from tests.training.probe_agent import ProbeAgent, ProbeConfig

    real_get = agents.get
    monkeypatch.setattr(agents, "get", lambda a: (ProbeAgent, ProbeConfig) if a == "probe" else real_get(a))
    base = ["run.steps=600", "env.obs=state", "run.prefill=100", "run.train_ratio=8",
            "run.checkpoint_every=600", "run.log_every=5", "run.tensorboard=false", "run.progress=false",
            "replay.batch_size=4", "replay.batch_length=8", "run.eval_episodes=1"]
    runs = {"plain": ["run.eval_every=600"], "videos": ["run.eval_every=300", "run.video_every=2"]}
    for name, extra in runs.items():
        train(apply_overrides(make_config("probe", "tiny", "three_ring"), base + extra), tmp_path / name)
    # the probe acts with torch's RNG, in training and (discarded in mode) in evaluation
    assert _metrics(tmp_path / "plain") == _metrics(tmp_path / "videos")
    assert (tmp_path / "plain" / "scores.csv").read_text() == (tmp_path / "videos" / "scores.csv").read_text()
    from md_bench.training.video import read_gif

    frames = read_gif(tmp_path / "videos" / "videos" / "eval_0000000300.gif")
    assert frames.shape[1:] == (256, 256, 3), "state observations: frames from env.render()"
