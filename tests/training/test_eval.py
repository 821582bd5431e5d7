"""``md-bench eval`` repeats the run's own last evaluation from its checkpoint, and fails in one line."""

import csv

import pytest

from md_bench.cli import main
from md_bench.training import resolve_config, train
from md_bench.training.eval_run import EVAL_LOG, evaluate_run

SHORT = [
    "run.steps=300",
    "run.prefill=100",
    "run.train_ratio=32",
    "replay.batch_size=4",
    "replay.batch_length=16",
    "run.eval_every=150",
    "run.eval_episodes=3",
    "run.log_every=5",
    "run.tensorboard=false",
    "run.progress=false",
    "agent.actor_critic.horizon=5",
]


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A short DreamerV3 run on SignMatch (stochastic latents, so the seed matters)."""
    out = tmp_path_factory.mktemp("eval") / "run"
    result = train(resolve_config("dreamerv3", "tiny", "sign_match", SHORT), out)
    assert result.status == "done"
    return out, result


def _rows(path):
    with open(path) as handle:
        return list(csv.DictReader(handle))


def test_eval_repeats_the_last_evaluation_of_the_run(finished_run, capsys):
    out, result = finished_run
    report = evaluate_run(out, device="cpu")
    last = _rows(out / "eval.csv")[-1]
    assert report.checkpoint_step == 300 and report.seed == int(last["seed"])
    assert report.mean == result.last_eval, "same weights, same seed: the same episodes"
    assert len(report.returns) == 3 and report.policy == "mode"

    assert main(["eval", str(out), "--device", "cpu"]) == 0
    printed = capsys.readouterr().out
    assert f"return {result.last_eval:.2f} ± {report.std:.2f} over 3 episodes (mode policy" in printed
    logged = _rows(out / EVAL_LOG)
    assert [float(r["mean"]) for r in logged[-2:]] == [pytest.approx(result.last_eval, rel=1e-5)] * 2
    assert logged[-1]["returns"].split() == [f"{r:.6g}" for r in report.returns]


def test_more_episodes_keep_the_first_ones_and_sampling_is_a_switch(finished_run):
    out, _ = finished_run
    three = evaluate_run(out, device="cpu")
    five = evaluate_run(out, episodes=5, device="cpu")
    assert five.returns[:3] == three.returns
    sampled = evaluate_run(out, sample=True, device="cpu")
    again = evaluate_run(out, sample=True, device="cpu")
    assert sampled.policy == "sample" and sampled.returns == again.returns
    assert sampled.returns != three.returns, "the sampled policy is not the mode policy"
    other_seed = evaluate_run(out, seed=1, device="cpu")
    assert other_seed.seed == 1 and other_seed.returns != three.returns


def test_eval_mistakes_are_one_line(finished_run, tmp_path, capsys):
    out, _ = finished_run
    assert main(["eval", str(tmp_path)]) == 2
    assert "is not a run directory" in capsys.readouterr().err
    assert main(["eval", str(out), "--checkpoint", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "is not a checkpoint directory" in err and len(err.strip().splitlines()) == 1
    assert main(["eval", str(out), "--checkpoint", str(out / "checkpoint"), "--device", "cpu"]) == 0
