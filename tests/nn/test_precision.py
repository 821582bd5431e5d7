"""``agent.precision``: ``auto`` means bf16 on a bf16-capable CUDA device and fp32 on CPU, resolved once."""

import dataclasses
import json

import gymnasium as gym
import numpy as np
import pytest
import torch

from md_bench import agents
from md_bench.cli import main
from md_bench.errors import UserError
from md_bench.nn.precision import COMPUTE_PRECISIONS, PRECISIONS, autocast, resolve_precision
from md_bench.training import train
from md_bench.training.config import resolve_config
from md_bench.training.run_dir import check_same_config

VECTOR = gym.spaces.Box(-np.inf, np.inf, (5,), np.float32)
DISCRETE = gym.spaces.Discrete(3)
ALGOS = ("dreamerv3", "dreamerv2", "plan2explore", "plan2explore_v3", "md")


@pytest.fixture
def fake_cuda(monkeypatch):
    """Pretend a CUDA device is visible; the returned setter says whether it supports bf16."""
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)

    def bf16(supported: bool) -> None:
        monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *a, **k: supported)

    bf16(True)
    return bf16


def test_auto_is_fp32_on_cpu_and_explicit_values_pass_through():
    assert resolve_precision("auto", torch.device("cpu")) == "fp32"
    assert resolve_precision("auto", "cpu") == "fp32"
    for explicit in COMPUTE_PRECISIONS:
        assert resolve_precision(explicit, "cpu") == explicit
        assert resolve_precision(resolve_precision(explicit, "cpu"), "cpu") == explicit
    assert set(PRECISIONS) == {*COMPUTE_PRECISIONS, "auto"}


def test_auto_is_bf16_on_cuda_only_where_supported(fake_cuda):
    assert resolve_precision("auto", "cuda") == "bf16"
    assert resolve_precision("auto", "cuda:1") == "bf16"
    assert resolve_precision("auto", "auto") == "bf16"  # run.device auto picks the visible CUDA device
    assert resolve_precision("auto", "cpu") == "fp32"  # CUDA visible, but the run asked for the CPU
    assert resolve_precision("fp32", "cuda") == "fp32"  # one switch away
    fake_cuda(False)
    assert resolve_precision("auto", "cuda") == "fp32"


def test_auto_without_cuda_is_fp32_even_for_a_cuda_device_string(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_precision("auto", "cuda") == "fp32" and resolve_precision("auto", "auto") == "fp32"


def test_autocast_refuses_an_unresolved_auto():
    with pytest.raises(ValueError, match="resolve_precision"):
        autocast(torch.device("cpu"), "auto")


@pytest.mark.parametrize("algo", ALGOS)
def test_every_agent_defaults_to_auto_and_resolves_it_once_when_built(algo):
    agent_cls, config_cls = agents.get(algo)
    cfg = config_cls.preset("tiny")
    assert cfg.precision == "auto"
    agent = agent_cls(cfg, VECTOR, DISCRETE, "cpu")
    assert agent.cfg.precision == "fp32" and cfg.precision == "auto"  # the caller's config is not changed
    learners = [m for m in agent.modules() if hasattr(m, "precision")]
    assert learners and all(m.precision == "fp32" for m in learners)
    bf16 = agent_cls(dataclasses.replace(cfg, precision="bf16"), VECTOR, DISCRETE, "cpu")
    assert bf16.cfg.precision == "bf16"


@pytest.mark.parametrize("algo", ALGOS)
def test_a_bad_precision_is_a_user_error_listing_the_allowed_values(algo):
    allowed = "agent.precision='fp16' is not allowed; choose one of: fp32, bf16, auto"
    with pytest.raises(UserError, match=allowed):
        resolve_config(algo, "tiny", "sign_match", ["agent.precision=fp16"])


def test_cli_bad_precision_is_one_line_and_exit_2(capsys):
    assert main(["run", "--set", "agent.precision=half", "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "choose one of: fp32, bf16, auto" in err, err


def test_the_run_config_records_the_resolved_precision(fake_cuda):
    cfg = resolve_config("dreamerv3", "tiny", "sign_match", ["run.device=cuda"])
    assert cfg.agent.precision == "auto"
    assert cfg.with_resolved_precision().agent.precision == "bf16"
    assert cfg.with_resolved_precision().to_dict()["agent"]["precision"] == "bf16"
    cpu = resolve_config("dreamerv3", "tiny", "sign_match", ["run.device=cpu"])
    assert cpu.with_resolved_precision().agent.precision == "fp32"
    explicit = resolve_config("dreamerv3", "tiny", "sign_match", ["run.device=cuda", "agent.precision=fp32"])
    assert explicit.with_resolved_precision() is explicit


def test_resume_under_auto_keeps_the_saved_runs_precision(tmp_path, fake_cuda):
    """auto on a resume means the precision the run started with, on any machine; explicit values stay."""
    cfg = resolve_config("md", "tiny", "sign_match", ["run.device=cpu"])
    saved = json.loads(json.dumps(cfg.with_resolved_precision().to_dict()))
    assert saved["agent"]["precision"] == "fp32"
    check_same_config(tmp_path, saved, cfg)  # a CPU run, resumed on a CPU
    saved["agent"]["precision"] = "bf16"  # a run started on a bf16 GPU, resumed on a CPU: stays bf16
    check_same_config(tmp_path, saved, cfg)
    assert cfg.with_resolved_precision(saved).agent.precision == "bf16"
    fake_cuda(True)  # an fp32 run saved before "auto" existed, resumed on a bf16 GPU: stays fp32
    gpu = resolve_config("md", "tiny", "sign_match", ["run.device=cuda"])
    saved["agent"]["precision"] = "fp32"
    assert gpu.with_resolved_precision().agent.precision == "bf16"  # a fresh run there
    assert gpu.with_resolved_precision(saved).agent.precision == "fp32"
    check_same_config(tmp_path, saved, gpu)
    explicit = resolve_config("md", "tiny", "sign_match", ["run.device=cpu", "agent.precision=fp32"])
    saved["agent"]["precision"] = "bf16"
    with pytest.raises(UserError, match="agent.precision: 'bf16' there, 'fp32' asked"):
        check_same_config(tmp_path, saved, explicit)


def test_a_resumed_run_keeps_its_precision_through_train(tmp_path):
    """train() resolves auto against the run directory's run.json before comparing and saving."""
    out = tmp_path / "run"
    cfg = resolve_config("dreamerv3", "tiny", "sign_match", ["run.steps=200", "run.prefill=100",
                                                             "run.eval_every=100", "run.device=cpu"])
    train(cfg, out)
    meta = json.loads((out / "run.json").read_text())
    assert meta["config"]["agent"]["precision"] == "fp32"
    meta["config"]["agent"]["precision"] = "bf16"  # as if it had started on a bf16 GPU
    (out / "run.json").write_text(json.dumps(meta))
    result = train(dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, steps=300)), out)
    assert result.status == "done" and result.env_steps == 300  # not refused on this CPU
    assert json.loads((out / "run.json").read_text())["config"]["agent"]["precision"] == "bf16"
