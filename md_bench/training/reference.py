"""What a finished run learned, beside references: random or zero actions, a scripted expert, committed runs.

``md-bench run`` ends with these lines so a first run says whether it learned: its last evaluation return
next to uniformly random and all-zero actions over as many episodes (measured now, in the same env, from
the seeds of the last evaluation), the scripted expert where the env has one (Three-Ring's
``expert_action``), and the runs committed under ``results/*/runs/`` with the same task and settings at the
same env step (their own eval.csv rows), e.g. the dmc-proprio-cpu runs of DreamerV3 and Mind Dreamer.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import md_envs
from md_bench.config import diff, flatten
from md_bench.training.config import ExperimentConfig
from md_bench.training.evaluate import eval_seed

__all__ = ["CommittedRuns", "committed_runs", "policy_return", "reference_lines"]

#: Keys in which a committed run may differ from this one and still be the same setting.
_IGNORED = {"run.seed", "run.steps", "run.progress", "run.tensorboard", "run.device", "run.wandb",
            "agent.precision"}


def policy_return(cfg: ExperimentConfig, policy: str, episodes: int, seed: int) -> float:
    """Mean return over ``episodes`` of ``random`` (uniform) or ``zero`` actions, or of the ``expert``."""
    env = md_envs.make(cfg.env.task, obs_type=cfg.env.obs or None)
    env.action_space.seed(seed)
    returns = []
    for episode in range(episodes):
        env.reset(seed=seed + episode)
        total, done = 0.0, False
        while not done:
            if policy == "expert":
                action = env.unwrapped.expert_action()
            elif policy == "zero":
                action = np.zeros(env.action_space.shape, env.action_space.dtype)
            else:
                action = env.action_space.sample()
            _, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    env.close()
    return float(np.mean(returns))


@dataclass(frozen=True)
class CommittedRuns:
    """Committed runs of one algo in the same setting, and their returns at one env step."""

    algo: str
    returns: tuple[float, ...]

    def describe(self) -> str:
        """``dreamerv3 526 (median of 3 seeds, 395 to 661)``."""
        r = self.returns
        spread = f", {min(r):.0f} to {max(r):.0f}" if len(r) > 1 else ""
        return f"{self.algo} {np.median(r):.0f} (median of {len(r)} seed{'s' if len(r) > 1 else ''}{spread})"


def _roots() -> list[Path]:
    here = Path(__file__).resolve().parents[2] / "results"  # a checkout's results/ (pip install . too)
    roots = [Path.cwd() / "results", here]
    return list(dict.fromkeys(root.resolve() for root in roots if root.is_dir()))


def _eval_at(path: Path, step: int) -> float | None:
    try:
        lines = path.read_text().splitlines()
    except OSError:
        return None
    for line in lines[1:]:
        cells = line.split(",")
        if len(cells) >= 2 and cells[0] == str(step):
            try:
                return float(cells[1])
            except ValueError:
                return None
    return None


def _same_setting(cfg: ExperimentConfig, other: dict[str, Any], same_algo: bool) -> bool:
    mine = {k: v for k, v in flatten(cfg.to_dict()).items() if same_algo or not k.startswith("agent.")}
    theirs = {k: v for k, v in flatten(other).items() if same_algo or not k.startswith("agent.")}
    # a key the committed run lacks is an option added since: it ran before the option existed
    return all(key in _IGNORED or key == "algo" or key not in theirs for key, _, _ in diff(mine, theirs))


def committed_runs(cfg: ExperimentConfig, step: int, roots: list[Path] | None = None) -> list[CommittedRuns]:
    """Runs under ``<root>/*/runs/`` on this task and setting with an evaluation at ``step``, per algo."""
    found: dict[str, list[float]] = {}
    for root in roots if roots is not None else _roots():
        for meta_path in sorted(root.glob("*/runs/*/*/*/seed_*/run.json")):
            try:
                meta = json.loads(meta_path.read_text())
            except (OSError, ValueError):
                continue
            config = meta.get("config") if isinstance(meta, dict) else None
            if not isinstance(config, dict) or config.get("env", {}).get("task") != cfg.env.task:
                continue
            algo = str(meta.get("algo"))
            if not _same_setting(cfg, config, same_algo=algo == cfg.algo):
                continue
            value = _eval_at(meta_path.parent / "eval.csv", step)
            if value is not None:
                found.setdefault(algo, []).append(value)
    order = sorted(found, key=lambda a: (a != cfg.algo, a))
    return [CommittedRuns(algo, tuple(found[algo])) for algo in order]


def reference_lines(cfg: ExperimentConfig, env_steps: int, last_eval: float | None) -> list[str]:
    """The closing lines of a finished run: its return beside the references."""
    episodes = max(1, cfg.run.eval_episodes)
    seed = eval_seed(cfg.run.seed, cfg.env.eval_seed_offset, 0, env_steps)
    ret = "-" if last_eval is None else f"{last_eval:.1f}"
    refs = [f"uniform random actions {policy_return(cfg, 'random', episodes, seed):.1f}"]
    probe = md_envs.make(cfg.env.task, obs_type=cfg.env.obs or None)
    if isinstance(probe.action_space, gym.spaces.Box):  # doing nothing, the floor a policy must beat
        refs.append(f"zero actions {policy_return(cfg, 'zero', episodes, seed):.1f}")
    if hasattr(probe.unwrapped, "expert_action"):
        refs.append(f"scripted expert {policy_return(cfg, 'expert', episodes, seed):.1f}")
    probe.close()
    lines = [f"learned: evaluation return {ret} at {env_steps} env steps ({episodes} episode"
             f"{'s' if episodes > 1 else ''}); over as many episodes: {', '.join(refs)}"]
    committed = committed_runs(cfg, env_steps)
    if committed:
        lines.append(f"committed runs of this setting at {env_steps} env steps (results/): "
                     + "; ".join(c.describe() for c in committed))
    return lines
