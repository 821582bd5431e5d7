"""DreamerV3 with oracle imagination starts on Three-Ring: the upper bound for any start-state generator.

Mind Dreamer's claim is that starting imagination away from the replay's crowded regions, at the gateways
between rings, speeds up discovery (paper, Sec. "Visualizing ACI": "By sampling s_0 ~ p_gen, MD teleports
imagination to the boundary ruptures"). These arms ask what the *best possible* placement buys, with no
generator in the way, on the same backbone and seeds as DreamerV3:

- ``dreamerv3_oracle``: a share (``oracle.fraction``) of each update's imagination starts are replay
  posteriors whose true ball position lies within ``oracle.radius`` of a gateway centre (either side of
  the wall, so just past it into the next ring too), and the replay favours windows that contain such
  rows (``oracle.window_fraction`` of each batch). If this gains nothing, no generator can help here.
- ``dreamerv3_coverage``: the same share of starts drawn from the batch's posteriors with probability
  inversely proportional to how many of the batch's rows share their position bin: coverage of the field
  without targeting the gateways.

Both read the true position off the state observation (``obs[..., :2]`` is (x, y) / the field's half
size), so they need ``--obs state``, and the ring geometry of the level off the env itself (``bind_env``,
which the training loop calls once: the levels differ, e.g. easy and medium align both gateways at 22.5
deg); they are study instruments, not agents for other envs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from md_bench.agents.dreamerv3 import DreamerV3, DreamerV3Config
from md_bench.errors import UserError

__all__ = [
    "MODES", "DreamerV3CoverageConfig", "DreamerV3Starts", "DreamerV3StartsConfig", "OracleConfig",
    "gateway_rows",
]

MODES = ("gateway", "coverage")


@dataclass
class OracleConfig:
    """Where the oracle arms put imagination starts (docs/study.md, "The oracle ladder")."""

    mode: str = "gateway"  # gateway: starts near the gateways; coverage: uniform over position bins
    fraction: float = 0.5  # share of each update's B x T imagination starts replaced (the issue: 25-50%)
    window_fraction: float = 0.25  # gateway: share of each batch's replay windows around gateway rows
    radius: float = 0.12  # [m] a row is "at a gateway" within this of a gateway centre (half a ring width)
    bin_size: float = 0.12  # [m] coverage: side of the square position bins


def gateway_rows(positions: np.ndarray | torch.Tensor, geometry: Any, radius: float) -> Any:
    """True where positions ``[..., 2]`` [m] lie within ``radius`` of a gateway centre (on its wall)."""
    lib = torch if isinstance(positions, torch.Tensor) else np
    near = None
    for g, angle in enumerate(geometry.gateway_angles):
        wall = geometry.wall_radii[g + 1]
        d = lib.hypot(positions[..., 0] - wall * math.cos(angle), positions[..., 1] - wall * math.sin(angle))
        near = (d <= radius) if near is None else near | (d <= radius)
    return near


@dataclass
class DreamerV3StartsConfig(DreamerV3Config):
    """DreamerV3 plus where its imagination starts come from (``oracle``)."""

    oracle: OracleConfig = field(default_factory=OracleConfig)

    def validate(self) -> None:
        """DreamerV3's checks plus the oracle's ranges."""
        super().validate()
        o = self.oracle
        if o.mode not in MODES:
            raise UserError(f"agent.oracle.mode must be one of {', '.join(MODES)}, got {o.mode!r}")
        if not (0.0 <= o.fraction <= 1.0 and 0.0 <= o.window_fraction <= 1.0):
            raise UserError("agent.oracle.fraction and agent.oracle.window_fraction must lie in [0, 1]")
        if not (o.radius > 0 and o.bin_size > 0):
            raise UserError("agent.oracle.radius and agent.oracle.bin_size must be > 0")


@dataclass
class DreamerV3CoverageConfig(DreamerV3StartsConfig):
    """``dreamerv3_coverage``: the same agent with ``oracle.mode=coverage``."""

    oracle: OracleConfig = field(default_factory=lambda: OracleConfig(mode="coverage"))


class DreamerV3Starts(DreamerV3):
    """DreamerV3 whose imagination starts are partly chosen by true position (see the module docstring)."""

    def __init__(self, cfg: DreamerV3StartsConfig, obs_space: Any, act_space: Any,
                 device: torch.device | str):
        shape = tuple(getattr(obs_space, "shape", ()) or ())
        if len(shape) != 1 or shape[0] < 2:
            raise UserError("the oracle-start arms read the ball's position off Three-Ring's state "
                            f"observation; run them with --obs state (got an observation of shape {shape})")
        super().__init__(cfg, obs_space, act_space, device)
        self.oracle = cfg.oracle
        self.start_rng = torch.Generator().manual_seed(0)  # its state travels in the checkpoint
        self.geometry: Any = None  # the level's RingGeometry, from bind_env
        self.half = 1.0  # the field's half size [m]: state obs (x, y) are positions / this

    def bind_env(self, env: Any) -> None:
        """Take the ring geometry of the env it trains on (the training loop calls this once)."""
        geometry = getattr(getattr(env, "unwrapped", env), "geometry", None)
        if geometry is None or not hasattr(geometry, "gateway_angles"):
            raise UserError("the oracle-start arms need a Three-Ring env (its ring geometry says where the "
                            f"gateways are); got {type(getattr(env, 'unwrapped', env)).__name__}")
        self.geometry, self.half = geometry, float(geometry.field_half_size)

    def _geometry(self) -> Any:
        if self.geometry is None:
            raise RuntimeError("bind_env(env) must be called before the oracle arms sample starts")
        return self.geometry

    @property
    def replay_favour(self) -> tuple[Any, float] | None:
        """(row predicate, share of windows) for the replay's favoured sampling; None for coverage."""
        o, geometry, half = self.oracle, self._geometry(), self.half
        if o.mode != "gateway" or o.window_fraction == 0:
            return None
        return (lambda obs: gateway_rows(np.asarray(obs, np.float64)[..., :2] * half, geometry, o.radius),
                o.window_fraction)

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """World-model step, then actor and critic from the B x T posteriors, oracle starts mixed in."""
        out, metrics = self.world_model_step(batch)
        start = out.post.detach().map(lambda x: x.flatten(0, 1))
        start_cont = 1.0 - batch["is_terminal"].float().flatten()
        positions = batch["obs"][..., :2].flatten(0, 1).float().cpu() * self.half
        pick, slots = self._oracle_rows(positions)
        generated = torch.zeros_like(start_cont, dtype=torch.bool)
        if pick.numel():
            slots, pick = slots.to(self.device), pick.to(self.device)
            start = start.map(lambda x: x.index_copy(0, slots, x[pick]))
            start_cont = start_cont.index_copy(0, slots, start_cont[pick])
            generated[slots] = True
        _, ac_metrics = self.policy_step(start, start_cont, generated)
        metrics.update(ac_metrics)
        metrics["oracle/rows_at_gateway"] = gateway_rows(positions, self._geometry(),
                                                         self.oracle.radius).float().mean()
        metrics["oracle/starts_replaced"] = generated.float().mean().cpu()
        self.updates += 1
        return metrics

    def _oracle_rows(self, positions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(rows to copy, start slots they replace) for one batch's flattened positions [N, 2]."""
        n = positions.shape[0]
        k = int(round(self.oracle.fraction * n))
        empty = torch.zeros(0, dtype=torch.long)
        if k == 0:
            return empty, empty
        if self.oracle.mode == "gateway":
            weights = gateway_rows(positions, self._geometry(), self.oracle.radius).double()
        else:
            cell = torch.floor(positions / self.oracle.bin_size).long()
            _, bins, counts = torch.unique(cell, dim=0, return_inverse=True, return_counts=True)
            weights = 1.0 / counts[bins].double()
        if float(weights.sum()) == 0:
            return empty, empty
        pick = torch.multinomial(weights, k, replacement=True, generator=self.start_rng)
        slots = torch.randperm(n, generator=self.start_rng)[:k]
        return pick, slots

    def get_extra_state(self) -> dict[str, Any]:
        """DreamerV3's extra state plus the start sampler's RNG (resumes draw the same starts)."""
        return {**super().get_extra_state(), "start_rng": self.start_rng.get_state()}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`get_extra_state`."""
        super().set_extra_state(state)
        if "start_rng" in state:
            self.start_rng.set_state(state["start_rng"])

