"""``md-bench eval RUN_DIR``: evaluate a run's checkpoint with its own config, for any algorithm.

The default seed is the one the training loop derives for an evaluation at the checkpoint's step
(:func:`md_bench.training.evaluate.eval_seed`), and the default episode count is the run's
``run.eval_episodes``: evaluating the final checkpoint of a finished run repeats its last ``eval.csv`` row.
Results are appended to ``eval_checkpoint.csv`` (not ``eval.csv``, which is the loop's log and is truncated
on resume).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import md_envs
from md_bench import agents
from md_bench.errors import DamagedFile, UserError
from md_bench.training.checkpoint import find_checkpoint, is_checkpoint, read_checkpoint
from md_bench.training.config import ExperimentConfig
from md_bench.training.evaluate import eval_seed, evaluate_episodes
from md_bench.training.loop import make_eval_env, resolve_device
from md_bench.training.progress import note
from md_bench.training.run_dir import AppendLog, RunDir, restart_remedy
from md_bench.training.video import write_video

__all__ = ["EVAL_LOG", "EvalReport", "evaluate_run"]

EVAL_LOG = "eval_checkpoint.csv"
_HEADER = ("time", "checkpoint_step", "episodes", "policy", "seed", "mean", "std", "returns")


@dataclass
class EvalReport:
    """What one ``md-bench eval`` measured."""

    path: Path
    checkpoint_step: int
    returns: list[float]
    seed: int
    policy: str  # mode | sample
    video: Path | None

    @property
    def mean(self) -> float:
        """Mean return."""
        return float(np.mean(self.returns))

    @property
    def std(self) -> float:
        """Standard deviation of the returns (population, ddof 0)."""
        return float(np.std(self.returns))


def evaluate_run(
    run_dir: Path,
    episodes: int | None = None,
    checkpoint: str = "latest",
    video: bool = False,
    sample: bool = False,
    seed: int | None = None,
    device: str = "auto",
    say: Callable[[str], Any] = note,
) -> EvalReport:
    """Load the run's config and checkpoint, run the episodes, append a row to eval_checkpoint.csv.

    A damaged ``checkpoint/`` is read from ``checkpoint.old/`` when that reads (``say`` is told); a damaged
    file otherwise raises ``DamagedFile`` naming it. Nothing in the run directory is changed but the log.
    """
    run = RunDir(Path(run_dir))
    if not run.exists():
        raise UserError(f"{run.path} is not a run directory (no run.json); give the --out of md-bench run")
    meta = run.read_meta()
    if not isinstance(meta.get("config"), dict):
        raise DamagedFile(run.run_json, "has no config section", restart_remedy(run.path))
    cfg = ExperimentConfig.from_dict(meta["config"])
    torch_device = resolve_device(device)
    ckpt = _load(run, checkpoint, torch_device, say)
    counters = ckpt["state"]["counters"]
    step = int(counters["env_steps"])
    if episodes is None:
        episodes = cfg.run.eval_episodes or 10
    if episodes < 1:
        raise UserError(f"--episodes must be >= 1, got {episodes}")
    if seed is None:
        seed = eval_seed(cfg.run.seed, cfg.env.eval_seed_offset, int(counters["resumes"]), step)
    probe = md_envs.make(cfg.env.task, obs_type=cfg.env.obs or None)
    env = make_eval_env(cfg, probe, video=video)
    agent_cls, _ = agents.get(cfg.algo)
    agent = agent_cls(cfg.agent, probe.observation_space, probe.action_space, torch_device)
    agent.load_state_dict(ckpt["agent"])
    result = evaluate_episodes(
        agent, env, episodes, seed, torch_device, mode=not sample, record=1 if video else 0
    )
    policy = "sample" if sample else "mode"
    path = None
    if video and result.frames:
        fps = float(env.metadata.get("render_fps") or 30)
        name = f"eval_checkpoint_{step:010d}_{policy}_seed{seed}"
        path = write_video(run.path / "videos" / name, np.stack(result.frames), fps, cfg.run.video_format)
    report = EvalReport(run.path, step, result.returns, seed, policy, path)
    log = AppendLog(run.path / EVAL_LOG, _HEADER)
    log.write(
        {
            "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "checkpoint_step": step,
            "episodes": episodes,
            "policy": policy,
            "seed": seed,
            "mean": report.mean,
            "std": report.std,
            "returns": " ".join(f"{r:.6g}" for r in result.returns),
        }
    )
    log.close()
    env.close()
    if env is not probe:
        probe.close()
    return report


def _load(run: RunDir, checkpoint: str, device, say: Callable[[str], Any]):
    if checkpoint == "latest":
        found = find_checkpoint(run, map_location=device)
        if found is None:
            raise UserError(f"{run.path} has no complete checkpoint yet; wait for one or give --checkpoint")
        if found.problem is not None:
            say(f"md-bench: {found.problem}; evaluating checkpoint.old/ ({found.env_steps} env steps)")
        return found.checkpoint
    path = Path(checkpoint)
    if not is_checkpoint(path):
        raise UserError(
            f"--checkpoint {checkpoint!r} is not a checkpoint directory (agent.pt, rng.pt, state.json); "
            "allowed: latest or such a directory"
        )
    return read_checkpoint(path, map_location=device)
