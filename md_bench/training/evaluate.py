"""Evaluation episodes on a separate env instance, reproducible from the weights and one seed.

Episode ``k`` resets the env with ``seed + k`` and reseeds torch with ``seed + k`` inside a forked RNG, so
(1) an evaluation is a function of the weights and the seed alone (``md-bench eval`` repeats the run's own
evaluation from its checkpoint), (2) the first ``n`` episodes do not depend on how many follow, and
(3) evaluating never moves the training RNG, so turning evaluations or videos on or off does not change
training.
"""

from __future__ import annotations

from typing import NamedTuple

import gymnasium as gym
import numpy as np
import torch

__all__ = ["EvalResult", "eval_seed", "evaluate", "evaluate_episodes", "render_frame", "to_tensor"]


class EvalResult(NamedTuple):
    """Returns and lengths (agent steps) per episode; ``frames`` [T, H, W, 3] uint8 of the recorded ones.

    ``stats``: per episode, the env's own ``episode_stats`` of its last step (Three-Ring: ring_max,
    ring2_step, ring3_step) and the reset options it started from; empty dicts for envs without them.
    """

    returns: list[float]
    lengths: list[int]
    frames: list[np.ndarray]
    seed: int
    stats: tuple[dict, ...] | list[dict] = ()


def eval_seed(run_seed: int, eval_seed_offset: int, resumes: int, env_steps: int) -> int:
    """The seed of the loop's evaluation at ``env_steps`` (also recorded in eval.csv)."""
    return run_seed + eval_seed_offset + 1000 * resumes + env_steps


def to_tensor(array: np.ndarray, device: torch.device) -> torch.Tensor:
    """Numpy -> torch on ``device`` without changing the dtype (uint8 images stay uint8)."""
    return torch.as_tensor(array).to(device, non_blocking=True)


def render_frame(env: gym.Env, obs: np.ndarray) -> np.ndarray | None:
    """A video frame: the env's ``render()`` where it has a render mode, else an image observation."""
    if getattr(env, "render_mode", None) == "rgb_array":
        frame = env.render()
        if frame is not None:
            return np.asarray(frame, np.uint8)
    if obs.ndim == 3 and obs.dtype == np.uint8:
        return obs
    return None


@torch.no_grad()
def evaluate_episodes(
    agent,
    env: gym.Env,
    episodes: int,
    seed: int,
    device: torch.device,
    mode: bool = True,
    record: int = 0,
    reset_options: list[dict] | None = None,
) -> EvalResult:
    """``episodes`` full episodes with the mode (or sampled) policy; frames of the first ``record`` kept.

    ``reset_options``: episode ``k`` resets with ``reset_options[k % len]`` (e.g. Three-Ring's fixed start
    angles, so every evaluation sees the same starts); the seed still drives everything else.
    """
    returns, lengths, frames, stats = [], [], [], []
    devices = [device] if device.type == "cuda" else []
    with torch.random.fork_rng(devices=devices):
        for k in range(episodes):
            torch.manual_seed(seed + k)
            options = dict(reset_options[k % len(reset_options)]) if reset_options else None
            obs, _ = env.reset(seed=seed + k, options=options)
            info: dict = {}
            state = agent.init_policy_state(1)
            is_first, total, steps, done = True, 0.0, 0, False
            while not done:
                if k < record:
                    frame = render_frame(env, obs)
                    if frame is not None:
                        frames.append(frame)
                action, state = agent.act(
                    to_tensor(obs[None], device), to_tensor(np.array([is_first]), device), state, mode=mode
                )
                obs, reward, terminated, truncated, info = env.step(action[0].cpu().numpy())
                total += float(reward)
                steps += 1
                is_first, done = False, terminated or truncated
            if k < record:
                frame = render_frame(env, obs)
                if frame is not None:
                    frames.append(frame)
            returns.append(total)
            lengths.append(steps)
            stats.append({**(options or {}), **dict(info.get("episode_stats", {}))})
    return EvalResult(returns, lengths, frames, seed, stats)


def evaluate(
    agent, env: gym.Env, episodes: int, seed: int, device: torch.device, mode: bool = True
) -> list[float]:
    """Returns of ``episodes`` full episodes (see :func:`evaluate_episodes`)."""
    return evaluate_episodes(agent, env, episodes, seed, device, mode).returns
