"""Probe environments: tiny tasks with known optimal returns, for learning tests that run in seconds.

``SignMatchEnv`` (``md_envs/SignMatch-v0``)
    Observation: ``float32 (2,)``, the sign s_t in {-1, +1} drawn uniformly each step, and the episode's
    progress t / length. Action: ``Box(-1, 1, (1,))``. Reward: ``a_t * s_t`` arrives with the next
    observation, so the optimal policy (a = s) earns ``length`` per episode and a uniformly random one
    earns 0 in expectation. Episodes last ``length`` steps and end by truncation. It needs a reward model
    that reads the action and an actor that learns from it: cutting either breaks it.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

__all__ = ["SignMatchEnv"]


class SignMatchEnv(gym.Env):
    """Match the sign of the observation with the action (see the module docstring)."""

    metadata = {"render_modes": ["ansi"]}
    action_repeat = 1

    def __init__(self, length: int = 20, obs_type: str = "state", render_mode: str | None = None):
        from md_envs.errors import UnknownEnvError

        if obs_type != "state":
            raise UnknownEnvError("observation type for sign_match", obs_type, ["state"])
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise UnknownEnvError("render_mode for sign_match", str(render_mode), ["ansi", "None"])
        self.render_mode = render_mode  # Gymnasium's convention: every env takes render_mode
        self.length = length
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self._t, self._sign = 0, 1.0

    def _obs(self) -> np.ndarray:
        return np.array([self._sign, self._t / self.length], np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode with a fresh random sign."""
        super().reset(seed=seed)
        self._t = 0
        self._sign = float(self.np_random.choice([-1.0, 1.0]))
        return self._obs(), {}

    def step(self, action):
        """Reward the match between the action and the current sign, then draw the next sign."""
        action = float(np.clip(np.asarray(action, np.float32).reshape(-1)[0], -1.0, 1.0))
        reward = action * self._sign
        self._t += 1
        self._sign = float(self.np_random.choice([-1.0, 1.0]))
        return self._obs(), reward, False, self._t >= self.length, {}

    def render(self) -> str | None:
        """``ansi``: the sign to match and the step, as text (the env has no image)."""
        if self.render_mode != "ansi":
            return None
        return f"sign {self._sign:+.0f}, step {self._t}/{self.length}"
