"""The relay landscape over the known manifold: V, U, I and Psi of a checkpoint on a grid of true positions.

The paper's case study says MD's generator finds "transition gateways at the rings' boundaries where V_RUF
is high". Three-Ring's geometry is known, so that sentence can be looked at directly: the observation of a
ball at any position is exact (the state vector, or the env's own painter for pixels), so a grid of
positions is encoded into RSSM states and every head of the checkpoint is evaluated there.

How a position becomes a state (a choice the paper has no counterpart for): the observation of the ball
at rest there is observed ``SETTLE`` times from the initial state with zero actions (``is_first`` on the
first), taking the posterior's mode rather than a sample each step, so the map is deterministic and the
deterministic state h has seen a ball that stays put.

This is the one module of the study that imports torch, and only inside ``compute_landscape``: the maps are
saved as a small ``landscape.npz`` in the run directory, which the tables and figures read (so
``--analyse-only`` needs no checkpoint once the file exists).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from md_envs.three_ring.geometry import RingGeometry

__all__ = [
    "ANCHOR_ANGLES_DEG",
    "GATEWAY_RADIUS",
    "GRID",
    "LANDSCAPE_FILE",
    "SETTLE",
    "Landscape",
    "compute_landscape",
    "gateway_distance",
    "landscape_of",
    "landscape_rows",
    "read_landscape",
    "ring_mask",
    "write_landscape",
]

LANDSCAPE_FILE = "landscape.npz"
#: Grid points per side over the field (4.7 cm apart over [-0.94, 0.94] m: five across a ring).
GRID = 41
#: Observations of the resting ball before its state is read (see the module docstring).
SETTLE = 5
#: Angles [deg] of the anchors s of Psi(s, s'), all on ring 1's centre line: at gateway 1->2 (22.5 with
#: every level), a quarter, a half and three quarters of a turn further round.
ANCHOR_ANGLES_DEG = (22.5, 112.5, 202.5, 292.5)
#: A point is "at a gateway" within this distance [m] of a gateway's centre (half a ring's width).
GATEWAY_RADIUS = 0.12


@dataclass(frozen=True)
class Landscape:
    """The maps of one checkpoint over a ``[G, G]`` grid (row i at ``ys[i]``, column j at ``xs[j]``)."""

    algo: str
    env_step: int  # of the checkpoint
    xs: np.ndarray  # [G] metres
    ys: np.ndarray  # [G] metres
    maps: dict[str, np.ndarray]  # name -> [G, G]: "V", and for MD "U", "I", "Psi@<angle>" per anchor
    anchors: np.ndarray  # [A, 2] metres (empty without Psi)

    def positions(self) -> np.ndarray:
        """[G, G, 2] grid positions in metres."""
        x, y = np.meshgrid(self.xs, self.ys)
        return np.stack([x, y], axis=-1)


def ring_mask(positions: np.ndarray, geometry: RingGeometry) -> np.ndarray:
    """True where a position lies on the rings (between the inner and the outer wall)."""
    r = np.hypot(positions[..., 0], positions[..., 1])
    return (r >= geometry.wall_radii[0]) & (r <= geometry.wall_radii[-1])


def gateway_distance(positions: np.ndarray, geometry: RingGeometry) -> np.ndarray:
    """Distance [m] of positions ``[..., 2]`` to the nearest gateway centre (on its wall, at its angle)."""
    gates = np.array([[geometry.wall_radii[g + 1] * math.cos(a), geometry.wall_radii[g + 1] * math.sin(a)]
                      for g, a in enumerate(geometry.gateway_angles)])
    p = np.asarray(positions, dtype=np.float64)[..., None, :]
    return np.min(np.linalg.norm(p - gates, axis=-1), axis=-1)


def _grid_observations(env: Any, positions: np.ndarray) -> np.ndarray:
    """Observations of a ball at rest at each position [N, 2]: the state vector, or the painted top view."""
    base = env.unwrapped
    if base.obs_type == "state":  # the env's _observe: [x / half, y / half, vx / scale, vy / scale]
        obs = np.zeros((len(positions), 4), np.float32)
        obs[:, :2] = np.clip(positions / base.geometry.field_half_size, -1.0, 1.0)
        return obs
    return np.stack([base._painter.draw(float(x), float(y)) for x, y in positions])


def compute_landscape(run_dir: Path, grid: int = GRID, settle: int = SETTLE) -> Landscape | None:
    """Evaluate the run's latest checkpoint on the grid; None when the run has no checkpoint."""
    import torch

    from md_bench.study.checkpoints import load_run_agent

    loaded = load_run_agent(Path(run_dir))
    if loaded is None:  # a done run's checkpoint/ is its final one
        return None
    agent, cfg, env = loaded.agent, loaded.cfg, loaded.env
    geometry = env.unwrapped.geometry
    half = geometry.wall_radii[-1]
    xs = ys = np.linspace(-half, half, grid)
    x, y = np.meshgrid(xs, ys)
    points = np.stack([x.ravel(), y.ravel()], axis=-1)
    c1 = geometry.centre_radii[0]
    anchors = np.array([[c1 * math.cos(math.radians(a)), c1 * math.sin(math.radians(a))]
                        for a in ANCHOR_ANGLES_DEG])
    with torch.no_grad():
        feat = _encode(agent, torch.as_tensor(_grid_observations(env, np.concatenate([points, anchors]))),
                       settle)
        grid_feat, anchor_feat = feat[: len(points)], feat[len(points):]
        maps = {"V": agent.ac.critics["extr"](grid_feat).pred().float()}
        if hasattr(agent, "score"):  # Mind Dreamer and its variants
            maps["U"] = agent.uncertainty(grid_feat).pred().float()
            maps["I"] = agent.epistemic(grid_feat).pred().float()
            psi = agent.score(anchor_feat[:, None], grid_feat[None])  # [A, N]
            maps.update({f"Psi@{a:g}": psi[k] for k, a in enumerate(ANCHOR_ANGLES_DEG)})
    env.close()
    shaped = {name: value.cpu().numpy().reshape(grid, grid).astype(np.float32)
              for name, value in maps.items()}
    return Landscape(cfg.algo, loaded.env_steps, xs, ys, shaped,
                     anchors if hasattr(agent, "score") else np.zeros((0, 2)))


def _encode(agent: Any, obs: Any, settle: int) -> Any:
    """RSSM features [N, F] of observations held for ``settle`` steps from the initial state (mode z)."""
    import torch
    import torch.nn.functional as F

    from md_bench.nn.rssm import LatentState

    rssm, n = agent.wm.rssm, obs.shape[0]
    carry = agent.init_policy_state(n)
    latent, action = carry.latent, torch.zeros_like(carry.action)
    embed = agent.wm.encode(obs.to(agent.device))
    for step in range(settle):
        first = torch.full((n,), step == 0, dtype=torch.bool, device=agent.device)
        post, _ = rssm.obs_step(latent, action, embed, first)
        mode = F.one_hot(post.logits.argmax(-1), post.logits.shape[-1]).to(post.stoch.dtype)
        latent = LatentState(post.deter, mode, post.logits)
    return latent.feat()


def write_landscape(path: Path, land: Landscape) -> None:
    """Save a landscape as one small npz (float32 maps)."""
    from md_bench.atomic import save_npz_atomic

    arrays = {f"map_{name}": value for name, value in land.maps.items()}
    save_npz_atomic(Path(path), algo=np.array(land.algo), env_step=np.array(land.env_step),
                    xs=land.xs.astype(np.float32), ys=land.ys.astype(np.float32),
                    anchors=land.anchors.astype(np.float32), **arrays)


def read_landscape(path: Path) -> Landscape:
    """Load what ``write_landscape`` saved."""
    with np.load(path) as data:
        maps = {key[4:]: data[key] for key in data.files if key.startswith("map_")}
        return Landscape(str(data["algo"]), int(data["env_step"]), data["xs"].astype(np.float64),
                         data["ys"].astype(np.float64), maps, data["anchors"].astype(np.float64))


def landscape_of(run_dir: Path, env_steps: int) -> Landscape | None:
    """The run's landscape at its final checkpoint (``env_steps``), from ``landscape.npz`` or computed.

    A saved file of another step is replaced by one computed from the checkpoint; without a checkpoint the
    saved file is used as it is, and None comes back when there is neither (committed runs carry the file).
    """
    path = Path(run_dir) / LANDSCAPE_FILE
    if path.exists():
        land = read_landscape(path)
        if land.env_step == env_steps:
            return land
    try:
        land = compute_landscape(run_dir)
    except Exception as error:  # e.g. a checkpoint written by another md-bench version's agent
        detail = str(error).strip().splitlines()[0] if str(error).strip() else ""
        print(f"landscape: {run_dir}: its checkpoint cannot be evaluated here ({type(error).__name__}: "
              f"{detail}); {'the saved map is used' if path.exists() else 'no map for this run'}")
        land = None
    if land is None:
        return read_landscape(path) if path.exists() else None
    write_landscape(path, land)
    return read_landscape(path)  # the tables come from the saved file (float32 grid), whoever computed it


def landscape_rows(land: Landscape, geometry: RingGeometry) -> list[dict[str, Any]]:
    """Per map: where it peaks on the rings, how far that is from a gateway, and its gateway contrast.

    ``gateway_z``: (mean within ``GATEWAY_RADIUS`` of a gateway - mean elsewhere on the rings) / std on
    the rings; > 0 means the map is higher at the gateways than elsewhere.
    """
    positions = land.positions()
    on_rings = ring_mask(positions, geometry)
    near = (gateway_distance(positions, geometry) <= GATEWAY_RADIUS) & on_rings
    rows = []
    for name, values in land.maps.items():
        v = np.where(on_rings, values.astype(np.float64), np.nan)
        peak = np.unravel_index(np.nanargmax(v), v.shape)
        at = positions[peak]
        spread = float(np.nanstd(v))
        contrast = (np.nanmean(v[near]) - np.nanmean(v[on_rings & ~near])) / spread if spread > 0 else 0.0
        rows.append({
            "map": name, "peak_x": round(float(at[0]), 4), "peak_y": round(float(at[1]), 4),
            "peak_ring": int(geometry.ring_of(at)), "peak_gateway_distance": round(
                float(gateway_distance(at, geometry)), 4), "gateway_z": round(float(contrast), 4),
            "min": float(np.nanmin(v)), "max": float(np.nanmax(v)),
        })
    return rows
