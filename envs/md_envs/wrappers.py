"""Generic Gymnasium wrappers shared by the md_envs suites: action repeat and action normalisation."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

__all__ = ["ActionRepeat", "NormalizeAction"]


class ActionRepeat(gym.Wrapper):
    """Repeat each agent action for ``action_repeat`` env frames and sum their rewards.

    Stops early at ``terminated`` or ``truncated``: stepping a dm_control env past its last frame makes it
    reset silently, so the episode end has to surface on the agent step where it happened. The
    ``action_repeat`` attribute (``env.get_wrapper_attr("action_repeat")``) tells the training loop the
    repeat; ``info["frames"]`` is the number of frames this step really took (fewer than the repeat when the
    episode ended early: a 1000-frame episode at repeat 3 is 333 full steps and one of 1 frame, so counting
    the repeat would give 1002). The info dict is otherwise that of the last frame.
    """

    def __init__(self, env: gym.Env, action_repeat: int):
        if not isinstance(action_repeat, (int, np.integer)) or action_repeat < 1:
            raise ValueError(f"action_repeat must be a positive integer, got {action_repeat!r}")
        super().__init__(env)
        self.action_repeat = int(action_repeat)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """Step ``action_repeat`` frames (fewer if the episode ends) and return the summed reward."""
        total, frames = 0.0, 0
        while frames < self.action_repeat:
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            frames += 1
            if terminated or truncated:
                break
        return obs, total, terminated, truncated, {**info, "frames": frames}


class NormalizeAction(gym.ActionWrapper):
    """Expose a ``Box(-1, 1, float32)`` action space and map it affinely onto the env's finite bounds.

    Agents squash their actions into [-1, 1]; some tasks have other bounds (dm_control's quadruped joints
    range over [-1, 1.1] and [-0.8, 0.8]). Actions are clipped to [-1, 1] first. Where the bounds already are
    [-1, 1] the action is passed through unchanged (as float64), so no rounding is added.
    """

    def __init__(self, env: gym.Env):
        space = env.action_space
        if not isinstance(space, gym.spaces.Box):
            raise TypeError(f"NormalizeAction needs a Box action space, got {space}")
        if not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
            raise ValueError(f"NormalizeAction needs finite action bounds, got {space}")
        super().__init__(env)
        self._low = space.low.astype(np.float64)
        self._high = space.high.astype(np.float64)
        self._identity = bool(np.all(self._low == -1.0) and np.all(self._high == 1.0))
        self.action_space = gym.spaces.Box(-1.0, 1.0, space.shape, np.float32)

    def action(self, action: Any) -> np.ndarray:
        """Map an action in [-1, 1] to the wrapped env's bounds: low + (a + 1) / 2 * (high - low)."""
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        if self._identity:
            return action
        return self._low + (action + 1.0) * 0.5 * (self._high - self._low)
