"""A run's agent, rebuilt from its run.json and one of its checkpoints, for the study's offline analyses.

The landscape and the precondition check both evaluate a trained agent away from its training loop; this
is the one place that turns a run directory into that agent (torch is imported lazily, so the study's
tables need no torch when every map is already saved).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["LoadedRun", "load_run_agent"]


@dataclass
class LoadedRun:
    """An agent in eval mode on the CPU, with what it was trained on."""

    agent: Any  # the algo's agent class, weights loaded
    cfg: Any  # md_bench.training.config.ExperimentConfig of the run
    env: Any  # a fresh env of the run's task and observation (close it when done)
    state: dict[str, Any]  # the checkpoint's state.json (counters, replay counts, log sizes)

    @property
    def env_steps(self) -> int:
        """The env step the checkpoint was written at."""
        return int(self.state["counters"]["env_steps"])


def load_run_agent(run_dir: Path, checkpoint: Path | None = None) -> LoadedRun | None:
    """The agent of ``checkpoint`` (default: the run's ``checkpoint/``); None when that is absent."""
    import md_envs
    from md_bench import agents
    from md_bench.training.checkpoint import read_checkpoint
    from md_bench.training.config import ExperimentConfig
    from md_bench.training.run_dir import RunDir

    run = RunDir(Path(run_dir))
    path = run.checkpoint if checkpoint is None else Path(checkpoint)
    if not path.exists():
        return None
    ckpt = read_checkpoint(path, map_location="cpu")
    cfg = ExperimentConfig.from_dict(run.read_meta()["config"])
    env = md_envs.make(cfg.env.task, obs_type=cfg.env.obs or None)
    agent_cls, _ = agents.get(cfg.algo)
    agent = agent_cls(cfg.agent, env.observation_space, env.action_space, "cpu")
    if hasattr(agent, "bind_env"):
        agent.bind_env(env)
    agent.load_state_dict(ckpt["agent"])
    agent.eval()
    return LoadedRun(agent, cfg, env, ckpt["state"])
