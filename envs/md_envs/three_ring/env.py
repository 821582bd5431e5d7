"""The Gymnasium environment of the Three-Ring case study (paper, Sec. "Visualizing ACI")."""

from __future__ import annotations

import math
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from md_envs.errors import UnknownEnvError
from md_envs.suites import THREE_RING_EPISODE_LENGTH
from md_envs.three_ring.expert import expert_action
from md_envs.three_ring.geometry import GATEWAY_WIDTH, RingGeometry
from md_envs.three_ring.physics import ATTRACTOR_STIFFNESS, DT, RingDynamics
from md_envs.three_ring.render import Painter

__all__ = [
    "DEFAULT_EPISODE_LENGTH",
    "OBS_SIZE",
    "OBS_TYPES",
    "RENDER_SIZE",
    "RING_REWARDS",
    "SPARSE_RING_REWARDS",
    "VELOCITY_SCALE",
    "ThreeRingEnv",
]

#: Reward per step [1/step] while the ball is in ring 1, 2, 3 (dense variant).
RING_REWARDS = (0.1, 0.4, 1.0)
#: Reward per step in ring 1, 2, 3 of the sparse variant: only the outer ring pays.
SPARSE_RING_REWARDS = (0.0, 0.0, 1.0)
#: Speed [m/s] that the state observation maps to 1 (clipped beyond). With the largest force, sqrt(2) x 2.4 N
#: of action plus 1.2 N of pull, drag bounds the speed by 4.6 N x 0.05 s / (1 - exp(-0.5)) = 0.59 m/s.
VELOCITY_SCALE = 0.6
#: Steps per episode unless told otherwise (25 s of simulated time).
DEFAULT_EPISODE_LENGTH = THREE_RING_EPISODE_LENGTH  # md_envs.suites: the specs say it too
#: Side [px] of the pixel observation and of ``render()`` frames.
OBS_SIZE, RENDER_SIZE = 64, 256
OBS_TYPES = ("pixels", "state")


class ThreeRingEnv(gymnasium.Env):
    """A ball on three coaxial rings, each a local attractor; higher rings pay more.

    ## Description
    The paper's synthetic Three-Ring manifold (Sec. "Visualizing ACI: The Three-Ring Manifold Case
    Study"), seen from the top. A pymunk ball (radius 0.07 m, mass 1 kg) moves on a 2 m x 2 m field with
    four static circular walls at radii 0.22, 0.46, 0.70 and 0.94 m; ring k is the annulus between walls
    k-1 and k (width 0.24 m, centre lines at 0.34, 0.58 and 0.82 m). Rings connect only through two
    gateways, by default 0.24 m openings in walls 1 and 2 at 22.5 deg (ring 1 -> 2) and 202.5 deg
    (ring 2 -> 3), on opposite sides, so ring 3 is reached only by travelling half-way round ring 2. The
    ring the ball's centre lies in pulls it toward its centre line with a radial spring (by default
    10 N/m, i.e. 1.2 N at the ring's edge); linear drag (rate 10 /s) damps the motion. Leaving a ring
    means pushing against that pull at a gateway: by default, under i.i.d. uniform random actions the edge
    is about 5.5 standard deviations of the radial spread away, so they essentially never leave ring 1,
    while a directed push (up to 2.4 N per action component) passes. The easier levels lower the pull and
    widen and align the gateways so that random actions do leave, rarely (``Arguments``).

    ## Action space
    ``Box(-1, 1, (2,), float32)``: the force on the ball along +x and +y, in units of 2.4 N. Values outside
    [-1, 1] are clipped.

    ## Observation space
    - ``obs_type="pixels"`` (default): ``Box(0, 255, (64, 64, 3), uint8)``, the top view of the whole field
      (row 0 at y = +1 m). Floors are coloured by ring, walls light grey, the ball red.
    - ``obs_type="state"``: ``Box(-1, 1, (4,), float32)``, ``[x / 1 m, y / 1 m, vx / 0.6 m/s,
      vy / 0.6 m/s]``, clipped to [-1, 1] (the walls keep |x|, |y| <= 0.86 m; speeds stay under 0.59 m/s).

    ## Rewards
    Per step, by the ring the ball is in after the step: 0.1 (ring 1), 0.4 (ring 2), 1.0 (ring 3).
    With ``sparse=True`` only ring 3 pays: 0, 0, 1.0.

    ## Starting state
    The ball rests on ring 1's centre line (radius 0.34 m) at an angle drawn uniformly from [0, 2 pi)
    with ``self.np_random``; ``reset(options={"angle": a})`` fixes the angle [rad].

    ## Episode end
    No termination (``terminated`` is always False). The episode is truncated after ``episode_length``
    steps (0.05 s each). ``info`` holds ``ring`` (int, 1..3), ``position`` (float32 ``(2,)``, metres) and
    ``first_reach`` (int64 ``(3,)``: the step of the episode at which ring 1, 2, 3 was first reached, -1 if
    not yet; ring 1 is 0 at reset).

    ## Arguments
    - ``obs_type``: ``"pixels"`` or ``"state"``.
    - ``sparse``: pay only in ring 3.
    - ``episode_length``: steps per episode.
    - ``render_mode``: None or ``"rgb_array"`` (``render()`` returns a 256 x 256 x 3 uint8 frame).
    - Difficulty (the defaults are ``md_envs/ThreeRing-v0``, the level ``hard``; the ``-Easy`` and
      ``-Medium`` ids change them, docs/three_ring.md "Difficulty levels"):
      - ``attractor_stiffness`` [N/m]: the radial spring of every ring; the pull at a ring's edge, 0.12 m
        from its centre line, is 0.12 m times this (1.2 N by default). Lower is easier to leave.
      - ``gateway_width`` [m]: arc length of each opening on its wall's circle; the opening angle seen
        from the axis is ``gateway_width / wall radius`` rad (0.24 m: 30 deg on wall 1, 19.6 deg on wall 2).
      - ``gateway_angles_deg`` [deg, counter-clockwise from +x]: centres of the openings in wall 1
        (ring 1 -> 2) and wall 2 (ring 2 -> 3); ``(22.5, 202.5)`` puts them on opposite sides, equal angles
        put the second right behind the first.

    ``env.unwrapped.geometry`` (a ``RingGeometry``) describes the field for plots, with ``ring_of`` and
    ``to_pixel`` helpers; ``env.expert_action()`` is the scripted expert's action for the current state.

    ## Version history
    - v0: first version. The difficulty arguments came later with defaults that keep these dynamics
      bit for bit, so ``ThreeRing-v0`` and its siblings stay v0; the ``-Easy`` / ``-Medium`` ids start at v0.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": round(1.0 / DT)}
    action_repeat = 1
    """Env frames per agent step (the training loop reads it through ``get_wrapper_attr``)."""

    def __init__(
        self,
        obs_type: str = "pixels",
        sparse: bool = False,
        episode_length: int = DEFAULT_EPISODE_LENGTH,
        render_mode: str | None = None,
        attractor_stiffness: float = ATTRACTOR_STIFFNESS,
        gateway_width: float = GATEWAY_WIDTH,
        gateway_angles_deg: tuple[float, float] = (22.5, 202.5),
    ):
        if obs_type not in OBS_TYPES:
            raise UnknownEnvError("observation type for three_ring", obs_type, OBS_TYPES)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise UnknownEnvError("render mode for three_ring", render_mode, self.metadata["render_modes"])
        if int(episode_length) != episode_length or episode_length < 1:
            raise ValueError(f"episode_length must be a positive integer, got {episode_length!r}")
        self.obs_type = obs_type
        self.sparse = bool(sparse)
        self.episode_length = int(episode_length)
        self.render_mode = render_mode
        if len(gateway_angles_deg) != 2:
            raise ValueError(f"gateway_angles_deg takes 2 angles (walls 1 and 2), got {gateway_angles_deg!r}")
        self.geometry = RingGeometry(
            gateway_angles=tuple(math.radians(float(a)) for a in gateway_angles_deg),
            gateway_width=float(gateway_width),
        )
        self.attractor_stiffness = float(attractor_stiffness)
        self.rewards = SPARSE_RING_REWARDS if self.sparse else RING_REWARDS
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        if obs_type == "pixels":
            self.observation_space = spaces.Box(0, 255, (OBS_SIZE, OBS_SIZE, 3), np.uint8)
        else:
            self.observation_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
        self._dynamics = RingDynamics(self.geometry, self.attractor_stiffness)
        self._painter = Painter(self.geometry, OBS_SIZE) if obs_type == "pixels" else None
        self._render_painter: Painter | None = None
        self._inv_half = 1.0 / self.geometry.field_half_size
        self._state = (0.0, 0.0, 0.0, 0.0)
        self._ring = 1
        self._t = 0
        self._first_reach = np.array([0, -1, -1], dtype=np.int64)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a new episode on ring 1's centre line (see the class docstring)."""
        super().reset(seed=seed)
        options = options or {}
        angle = float(options.get("angle", self.np_random.uniform(0.0, 2 * math.pi)))
        radius = self.geometry.centre_radii[0]
        x, y = radius * math.cos(angle), radius * math.sin(angle)
        self._dynamics.reset(x, y)
        self._state = (x, y, 0.0, 0.0)
        self._ring = self._dynamics.ring(x, y)
        self._t = 0
        self._first_reach[:] = -1
        self._first_reach[self._ring - 1] = 0
        return self._observe(), self._info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Push the ball for one step of 0.05 s; reward by the ring it ends in."""
        ax = min(max(float(action[0]), -1.0), 1.0)
        ay = min(max(float(action[1]), -1.0), 1.0)
        self._state = self._dynamics.step(ax, ay)
        self._t += 1
        ring = self._ring = self._dynamics.ring(self._state[0], self._state[1])
        if self._first_reach[ring - 1] < 0:
            self._first_reach[ring - 1] = self._t
        truncated = self._t >= self.episode_length
        info = self._info()
        if truncated:  # per-episode figures the training loop logs to episodes.jsonl
            info["episode_stats"] = {
                "ring_max": int(np.max(np.nonzero(self._first_reach >= 0)[0]) + 1),
                "ring2_step": int(self._first_reach[1]),
                "ring3_step": int(self._first_reach[2]),
            }
        return self._observe(), self.rewards[ring - 1], False, truncated, info

    def render(self) -> np.ndarray | None:
        """The current top view at 256 x 256 for ``render_mode="rgb_array"``; None without a render mode."""
        if self.render_mode is None:
            return None
        if self._render_painter is None:
            self._render_painter = Painter(self.geometry, RENDER_SIZE)
        return self._render_painter.draw(self._state[0], self._state[1])

    def expert_action(self) -> np.ndarray:
        """The scripted expert's action for the current state (see ``expert_action``)."""
        x, y, vx, vy = self._state
        return expert_action((x, y), (vx, vy), self.geometry)

    def _observe(self) -> np.ndarray:
        x, y, vx, vy = self._state
        if self._painter is not None:
            return self._painter.draw(x, y)
        s, w = self._inv_half, 1.0 / VELOCITY_SCALE
        return np.array(
            [
                min(max(x * s, -1.0), 1.0),
                min(max(y * s, -1.0), 1.0),
                min(max(vx * w, -1.0), 1.0),
                min(max(vy * w, -1.0), 1.0),
            ],
            dtype=np.float32,
        )

    def _info(self) -> dict[str, Any]:
        return {
            "ring": self._ring,
            "position": np.array(self._state[:2], dtype=np.float32),
            "first_reach": self._first_reach.copy(),
        }
