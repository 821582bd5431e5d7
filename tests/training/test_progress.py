"""Progress off a terminal, the start-up line, the Ctrl-C line and the closing references of a run."""

from __future__ import annotations

import io
import json
import signal

import torch

from md_bench.training.config import resolve_config
from md_bench.training.loop import _StopFlag, startup_line
from md_bench.training.progress import Progress
from md_bench.training.reference import committed_runs, policy_return


class _Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_off_a_terminal_a_line_every_n_steps_or_minute_with_an_eta_from_the_update_rate():
    stream, clock = io.StringIO(), _Clock()  # StringIO.isatty() is False: a log file
    progress = Progress(10_000, 0, bar=True, stream=stream, every_steps=1000, every_s=60, clock=clock)
    for step in range(100, 1001, 100):  # the prefill: fast, no updates
        clock.now += 0.1
        progress.update(step, 0, None)
    prefill = stream.getvalue().splitlines()
    assert len(prefill) == 1 and "1000/10000 env steps (10%)" in prefill[0]
    assert "prefill" in prefill[0] and "ETA after the prefill" in prefill[0]
    for step in range(1010, 1700, 10):  # training: 10 env steps per second, a line after a minute
        clock.now += 1.0
        progress.update(step, step - 1000, 12.5, 1000)
    lines = stream.getvalue().splitlines()
    assert len(lines) == 2, lines
    assert "10.0 env steps/s" in lines[1] and "last eval 12.5 at 1000" in lines[1]
    left = (10_000 - int(lines[1].split("/")[0].split()[-1])) / 10.0
    assert f"ETA {left / 60:.0f} min" in lines[1], lines[1]  # from the training rate, not the prefill's


def test_startup_line_names_directory_device_threads_run_and_budget(tmp_path):
    cfg = resolve_config("md", "tiny", "three_ring", ["env.obs=state", "run.steps=3000"])
    line = startup_line(cfg, tmp_path / "run", torch.device("cpu"), 0)
    for part in (str(tmp_path / "run"), "md on three_ring (state)", "preset tiny", "3000 env steps",
                 "device cpu", f"{torch.get_num_threads()} torch thread"):
        assert part in line, (part, line)


def test_first_ctrl_c_says_at_once_what_happens(capsys):
    flag = _StopFlag()
    flag._handle(signal.SIGINT, None)
    assert flag.signal == "SIGINT"
    assert "stopping after this update, writing a checkpoint" in capsys.readouterr().err


def test_references_expert_beats_random_and_committed_runs_are_matched_by_setting(tmp_path):
    cfg = resolve_config("md", "tiny", "three_ring", ["env.obs=state", "run.steps=400"])
    assert policy_return(cfg, "expert", 1, 5) > policy_return(cfg, "random", 1, 5)
    root = tmp_path / "results"
    for seed, value, steps in ((0, 10.0, 400), (1, 30.0, 400), (2, 99.0, None)):
        run = root / "study" / "runs" / "three-ring" / "md" / "three_ring" / f"seed_{seed}"
        run.mkdir(parents=True)
        other = resolve_config("md", "tiny", "three_ring", ["env.obs=state", f"run.seed={seed}"])
        config = other.to_dict() if steps else {**other.to_dict(), "replay": {**other.to_dict()["replay"],
                                                                              "batch_size": 99}}
        (run / "run.json").write_text(json.dumps({"algo": "md", "config": config}))
        (run / "eval.csv").write_text(f"step,return,episodes\n200,1,1\n400,{value},1\n")
    found = committed_runs(cfg, 400, roots=[root])
    assert [(c.algo, sorted(c.returns)) for c in found] == [("md", [10.0, 30.0])]  # seed 2: other batch
    assert found[0].describe() == "md 20 (median of 2 seeds, 10 to 30)"
    assert committed_runs(cfg, 300, roots=[root]) == []
