"""A run's agent, rebuilt from its run.json and one of its checkpoints, for the study's offline analyses.

The landscape, the precondition check and the frozen-model study evaluate a trained agent away from its
training loop; this is the one place that turns a run directory into that agent, and replay rows into its
posterior states (torch is imported lazily, so the study's
tables need no torch when every map is already saved).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["LoadedRun", "load_run_agent", "posteriors_of", "replay_streams", "split_episodes"]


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


def replay_streams(loaded: LoadedRun, run_dir: Path, who: str) -> list[dict[str, np.ndarray]]:
    """The run's replay rows up to its checkpoint, one dict per env stream (empty streams left out).

    ``who`` names the analysis in the UserError raised when the run kept no memory-store replay chunks.
    """
    from md_bench.errors import UserError
    from md_bench.training.replay import read_rows

    replay = loaded.state.get("replay", {})
    counts = replay.get("counts")
    if counts is None or replay.get("store", "memory") != "memory":
        raise UserError(f"{run_dir}: {who} needs the replay chunk files (memory store)")
    streams = [s for s in read_rows(Path(run_dir) / "replay", counts) if s]
    if not streams:
        raise UserError(f"{run_dir}/replay: no replay rows ({who} needs the run's replay chunks)")
    return streams


def split_episodes(rows: dict[str, np.ndarray]) -> list[dict[str, np.ndarray]]:
    """A stream's rows cut at ``is_first`` into episodes (a partial first one included)."""
    starts = [*np.flatnonzero(rows["is_first"]).tolist()]
    if not starts or starts[0] != 0:
        starts = [0, *starts]
    bounds = [*starts, len(rows["is_first"])]
    pairs = zip(bounds[:-1], bounds[1:], strict=True)
    return [{k: v[a:b] for k, v in rows.items()} for a, b in pairs if b > a]


def posteriors_of(agent: Any, episodes: list[dict[str, np.ndarray]]) -> Any:
    """Posterior states of each episode (grouped by length into batches), concatenated in order."""
    import torch

    from md_bench.nn.rssm import LatentState

    out: list[Any] = [None] * len(episodes)
    by_length: dict[int, list[int]] = {}
    for i, ep in enumerate(episodes):
        by_length.setdefault(len(ep["reward"]), []).append(i)
    with torch.no_grad():
        for index in by_length.values():
            batch = {k: torch.as_tensor(np.stack([episodes[i][k] for i in index])) for k in
                     ("obs", "action", "is_first")}
            batch["is_first"][:, 0] = True
            post, _, _ = agent.wm.observe(batch)
            for j, i in enumerate(index):
                out[i] = post.map(lambda x, j=j: x[j])
    return LatentState(*(torch.cat([getattr(p, name) for p in out]) for name in ("deter", "stoch", "logits")))
