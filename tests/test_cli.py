"""The CLI's contract: user mistakes give one line on stderr and exit code 2."""

import subprocess
import sys

import pytest

from md_bench.cli import main


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["bogus"], "invalid choice: 'bogus'"),
        (["envs", "--suite", "nope"], "unknown suite 'nope'; allowed: dmc20, three-ring"),
        (["run", "--algo", "nope", "--dry-run"], "unknown algo 'nope'"),
        (["run", "--env", "nope", "--dry-run"], "unknown env 'nope'"),
        (["run", "--preset", "huge", "--dry-run"], "unknown preset 'huge'; allowed: tiny, small, dmc, paper"),
        (["run", "--set", "agent.nope=1", "--dry-run"], "unknown config key 'agent.nope'"),
        (
            ["run", "--set", "run.steps=many", "--dry-run"],
            "config key 'run.steps' takes an integer, got 'many'",
        ),
        (["run", "--device", "tpu", "--dry-run"], "unknown device 'tpu'"),
        (["run", "--obs", "rgb", "--dry-run"], "unknown observation type"),
    ],
)
def test_user_mistakes_are_one_line_and_exit_2(argv, fragment, capsys):
    with pytest.raises(SystemExit) as info:
        code = main(argv)
        raise SystemExit(code)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert fragment in err, err
    assert len(err.strip().splitlines()) == 1, err


def test_console_script_runs_without_traceback():
    proc = subprocess.run(
        [sys.executable, "-m", "md_bench.cli", "run", "--env", "nope"], capture_output=True, text=True
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and "unknown env 'nope'" in proc.stderr


def test_envs_lists_the_three_ring_suite(capsys):
    assert main(["envs", "--suite", "three-ring"]) == 0
    out = capsys.readouterr().out
    assert "md_envs/ThreeRing-v0" in out and "Box(0, 255, (64, 64, 3), uint8)" in out
    assert "Box(-1, 1, (2,), float32)" in out
    assert "dmc20 (20 tasks)" in out


def test_dry_run_prints_the_resolved_config(capsys):
    assert main(["run", "--dry-run", "--steps", "5000", "--set", "run.train_ratio=256"]) == 0
    out = capsys.readouterr().out
    assert '"steps": 5000' in out and '"train_ratio": 256.0' in out
    assert '"precision": "fp32"' in out  # auto, as run.json records it on a CPU run


@pytest.mark.parametrize("text, steps", [("100k", 100000), ("1e5", 100000), ("0.1M", 100000), ("500", 500)])
def test_steps_take_the_units_max_steps_takes(text, steps, capsys):
    assert main(["run", "--dry-run", "--steps", text]) == 0
    assert f'"steps": {steps},' in capsys.readouterr().out


def test_the_set_example_in_run_help_is_a_real_key(capsys):
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    example = help_text.split("e.g. --set ", 1)[1].split(" (")[0].split()
    assert example and all("=" in item for item in example), example
    assert main(["run", "--dry-run", "--set", *example]) == 0, example
