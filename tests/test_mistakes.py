"""Every user mistake is one line ``md-bench: error: ...``, exit code 2, and creates nothing.

One table of cases, each a command line (run in-process through ``md_bench.cli.main``, from an empty
directory) with an optional setup; the check is the same for all: the exit code, stderr being exactly one
error line, and the directory tree (and /sys, for the read-only cases) unchanged. Root ignores file
permissions, so a read-only place is a path under /sys, where even root cannot create anything.
"""

from __future__ import annotations

import json
import sys
import types
from collections.abc import Callable
from pathlib import Path

import pytest

from md_bench.cli import main

READ_ONLY = "/sys/md-bench-test"  # mkdir there fails with PermissionError, for root too
RUN = "R/three-ring/md/three_ring/seed_0"  # where the sweeps below put their one run
SWEEP = ["run", "--tasks", "three_ring", "--seeds", "1", "--results", "R"]
SMOKE = ["study", "three-ring", "--budget", "smoke", "--runs", "S/runs", "--out", "S/out"]


def _file(tmp: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp / "afile").write_text("not a directory\n")


def _curves_csv(tmp: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    rows = [f"md,cup_catch,{seed},{step},{step / 100 + seed}" for seed in (0, 1) for step in (0, 5000, 10000)]
    (tmp / "curves.csv").write_text("algo,task,seed,step,return\n" + "\n".join(rows) + "\n")


def _run_json(**fields: object) -> Callable[[Path, pytest.MonkeyPatch], None]:
    def setup(tmp: Path, monkeypatch: pytest.MonkeyPatch) -> None:
        run = tmp / RUN
        run.mkdir(parents=True)
        from md_bench.training.config import resolve_config

        cfg = resolve_config("md", "tiny", "three_ring", ["run.seed=0"]).with_resolved_precision()
        config = cfg.to_dict()
        meta = {"algo": "md", "task": "three_ring", "suite": "three-ring", "seed": 0, "status": "running",
                "budget": 20000, "env_steps": 0, "config": config}
        meta.update(fields)
        (run / "run.json").write_text(json.dumps(meta))
    return setup


def _manifest(tmp: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    sweeps = tmp / "R" / ".sweeps"
    sweeps.mkdir(parents=True)
    run = {"algo": "md", "task": "three_ring", "suite": "three-ring", "seed": "zero", "budget": 20000,
           "dir": "three-ring/md/three_ring/seed_0"}
    (sweeps / "abc.json").write_text(json.dumps({"command": "md-bench run", "written": 0, "runs": [run]}))


def _wandb_without_login(tmp: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "wandb", types.ModuleType("wandb"))  # installed, never logged in
    for name in ("WANDB_API_KEY", "WANDB_MODE"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("HOME", str(tmp / "home"))
    monkeypatch.setenv("NETRC", str(tmp / "no-netrc"))


def _no_srun(tmp: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PATH", str(tmp / "empty-bin"))


def _no_cuda(tmp: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)


STATE_RUN = ["run", "--obs", "state", "--steps", "300"]

CASES: dict[str, tuple[list[str], Callable[[Path, pytest.MonkeyPatch], None] | None]] = {
    # OSError with its path, caught at the CLI
    "run --out read-only": ([*STATE_RUN, "--out", f"{READ_ONLY}/run"], None),
    "run --out a file": ([*STATE_RUN, "--out", "afile"], _file),
    "run --out under a file": ([*STATE_RUN, "--out", "afile/run"], _file),
    "sweep --results a file": ([*SWEEP[:-1], "afile"], _file),
    "sweep --results a file, dry run": ([*SWEEP[:-1], "afile", "--dry-run"], _file),
    "sweep --results under a file, dry run": ([*SWEEP[:-1], "afile/R", "--dry-run"], _file),
    "sweep --results read-only": ([*SWEEP[:-1], READ_ONLY], None),
    "tables --out read-only": (["tables", "paper", "--out", f"{READ_ONLY}/t"], None),
    "tables --out under a file": (["tables", "paper", "--out", "afile/t"], _file),
    "plots --out read-only": (["plots", "curves.csv", "--out", f"{READ_ONLY}/p"], _curves_csv),
    "plots --out under a file": (["plots", "curves.csv", "--out", "afile/p"],
                                 lambda tmp, mp: (_file(tmp, mp), _curves_csv(tmp, mp))),
    "study --runs read-only": ([*SMOKE[:4], "--runs", f"{READ_ONLY}/runs", "--out", "S/out"], None),
    "study --out under a file, analyse only": ([*SMOKE[:6], "--out", "afile/out", "--analyse-only"], _file),
    # values checked before anything is created
    "train_ratio=inf": ([*STATE_RUN, "--set", "run.train_ratio=inf"], None),
    "train_ratio=nan": ([*STATE_RUN, "--set", "run.train_ratio=nan"], None),
    "replay.capacity=1e15": ([*STATE_RUN, "--set", "replay.capacity=1e15"], None),
    "--seeds 4294967297": (SWEEP[:3] + ["--seeds", "4294967297", "--results", "R", "--dry-run"], None),
    "--seeds 4294967296,1": (SWEEP[:3] + ["--seeds", "4294967296,1", "--results", "R"], None),
    "--seed 4294967296": ([*STATE_RUN, "--seed", "4294967296"], None),
    "--steps 1e": ([*STATE_RUN[:-1], "1e"], None),
    "eval --seed -1": (["eval", "nowhere", "--seed", "-1"], None),
    "eval --device bogus": (["eval", "nowhere", "--device", "bogus"], None),
    "eval --episodes 0": (["eval", "nowhere", "--episodes", "0"], None),
    # preflight: what the run needs from this machine
    "--launcher slurm without srun": ([*SWEEP, "--launcher", "slurm"], _no_srun),
    "--wandb without a login": ([*STATE_RUN, "--wandb"], _wandb_without_login),
    "study --device cuda on a CPU machine": ([*SMOKE, "--device", "cuda"], _no_cuda),
    "run --device cuda on a CPU machine": ([*STATE_RUN, "--device", "cuda"], _no_cuda),
    "--jobs 0": ([*SWEEP, "--jobs", "0"], None),
    "--cpus-per-run 0": ([*SWEEP, "--cpus-per-run", "0"], None),
    "study --jobs 0": ([*SMOKE, "--jobs", "0"], None),
    "study --cpus-per-run 0": ([*SMOKE, "--cpus-per-run", "0"], None),
    "tables paper --tasks nosuch": (["tables", "paper", "--tasks", "nosuch", "--out", "T"], None),
    # damaged files a sweep or status reads
    "run.json config not an object": ([*SWEEP, "--dry-run"], _run_json(config="tiny")),
    "run.json env_steps not a number": ([*SWEEP, "--dry-run"], _run_json(status="done", env_steps="many")),
    "status: .sweeps manifest with a bad seed": (["status", "R"], _manifest),
}


def _tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


@pytest.mark.parametrize("name", list(CASES))
def test_mistake_is_one_line_exit_2_nothing_created(name: str, tmp_path: Path, monkeypatch, capsys) -> None:
    argv, setup = CASES[name]
    monkeypatch.chdir(tmp_path)
    if setup is not None:
        setup(tmp_path, monkeypatch)
    before, sys_before = _tree(tmp_path), Path(READ_ONLY).exists()
    try:
        code = main(argv)
    except SystemExit as exit_:  # argparse's own mistakes
        code = exit_.code
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert code == 2, f"{name}: exit {code}, stderr {err!r}"
    assert len(lines) == 1 and lines[0].startswith("md-bench: error: "), f"{name}: stderr {err!r}"
    assert _tree(tmp_path) == before, f"{name}: created {sorted(_tree(tmp_path) - before)}"
    assert Path(READ_ONLY).exists() == sys_before
