"""W&B logging with a fake ``wandb`` module: same W&B run after a resume, one-line error without wandb."""

import sys
import types

import pytest

from md_bench import agents
from md_bench.cli import main
from md_bench.config import apply_overrides
from md_bench.errors import UserError
from md_bench.training import make_config, train
from md_bench.training.wandb_logger import ID_FILE
from tests.training.probe_agent import ProbeAgent, ProbeConfig


class _FakeRun:
    def __init__(self, calls, kwargs):
        self.calls, self.kwargs = calls, kwargs
        self.logged, self.finished = [], False
        calls.append(self)

    def log(self, row, step):
        self.logged.append((step, row))

    def finish(self):
        self.finished = True


@pytest.fixture
def fake_wandb(monkeypatch):
    calls = []
    module = types.ModuleType("wandb")
    module.init = lambda **kwargs: _FakeRun(calls, kwargs)
    module.Video = lambda path, fps: ("video", path, fps)
    monkeypatch.setitem(sys.modules, "wandb", module)
    monkeypatch.setenv("WANDB_API_KEY", "fake")  # --wandb is refused up front without a login
    real_get = agents.get
    monkeypatch.setattr(agents, "get", lambda a: (ProbeAgent, ProbeConfig) if a == "probe" else real_get(a))
    return calls


def _cfg(steps, *extra):
    return apply_overrides(
        make_config("probe", "tiny", "three_ring"),
        [f"run.steps={steps}", "env.obs=state", "run.prefill=100", "run.train_ratio=8", "run.eval_every=200",
         "run.checkpoint_every=200", "run.log_every=5", "run.tensorboard=false", "run.progress=false",
         "replay.batch_size=4", "replay.batch_length=8", "run.eval_episodes=1", *extra],
    )


def test_a_resumed_run_logs_to_the_same_wandb_run(tmp_path, fake_wandb):
    out = tmp_path / "run"
    train(_cfg(400, "run.wandb=true", "run.wandb_project=probe"), out)
    first = fake_wandb[0]
    run_id = (out / ID_FILE).read_text().strip()
    assert first.kwargs["id"] == run_id and first.kwargs["resume"] == "allow"
    assert first.kwargs["project"] == "probe" and first.kwargs["config"]["run"]["steps"] == 400
    assert first.finished
    evals = [(step, row["eval/return"]) for step, row in first.logged if "eval/return" in row]
    assert [step for step, _ in evals] == [200, 400]
    train(_cfg(600, "run.wandb=true", "run.wandb_project=probe"), out)  # a larger budget: resumes
    second = fake_wandb[1]
    assert second.kwargs["id"] == run_id, "the resumed run continues the same W&B run"
    assert min(step for step, _ in second.logged) > 400


def test_wandb_is_off_by_default_and_refused_in_one_line(tmp_path, fake_wandb, monkeypatch, capsys):
    train(_cfg(200), tmp_path / "run")
    assert fake_wandb == [] and not (tmp_path / "run" / ID_FILE).exists()
    monkeypatch.setitem(sys.modules, "wandb", None)  # import wandb now raises ImportError
    with pytest.raises(UserError, match="wandb is not installed; pip install wandb"):
        _cfg(200, "run.wandb=true")
    capsys.readouterr()  # the training run's own lines (its start-up line) are not the error's
    assert main(["run", "--env", "three_ring", "--wandb", "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "wandb is not installed" in err
