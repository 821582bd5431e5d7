"""The relay landscape over the known manifold: V, U, I and Psi of a checkpoint, by true ball position.

The paper's case study says MD's generator finds "transition gateways at the rings' boundaries where V_RUF
is high". Three-Ring's geometry is known, so that sentence can be looked at directly. Two ways of turning a
position into a state (``Landscape.source``):

- ``replay`` (the default wherever the run kept its replay and observes state): every replay row up to the
  checkpoint is observed from its episode's start, as in training, and each head is evaluated at the
  posterior; the values are averaged over ``BIN`` x ``BIN`` m bins of the row's true position (read off the
  state observation). These are the states the heads were trained on (issue 25, item 6); bins no row
  visited stay empty (NaN).
- ``held`` (pixels, or runs whose replay is gone): the observation of the ball at rest at each point of a
  ``GRID`` x ``GRID`` grid is observed ``SETTLE`` times from the initial state with zero actions, taking the
  posterior's mode, so h has seen a ball that stays put: a state no episode produces, kept for those runs.

Before any peak or z-score, each map's per-ring means, their between-ring variance and range say whether
the map tells the rings apart at all (:func:`ring_stats`).

This is the one module of the study that imports torch, and only inside ``compute_landscape``: the maps are
saved as a small ``landscape.npz`` in the run directory, which the tables and figures read (so
``--analyse-only`` needs no checkpoint once the file exists).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from md_envs.three_ring.geometry import RingGeometry

__all__ = [
    "ANCHOR_ANGLES_DEG",
    "BIN",
    "GATEWAY_RADIUS",
    "GRID",
    "LANDSCAPE_FILE",
    "SETTLE",
    "SOURCES",
    "Landscape",
    "binned_map",
    "compute_landscape",
    "gateway_distance",
    "landscape_of",
    "landscape_rows",
    "read_landscape",
    "ring_mask",
    "ring_stats",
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
#: Side [m] of the position bins of replay posteriors (about 2.4 bins across a ring).
BIN = 0.1
#: How positions become states: replay posteriors binned by position, or a ball held at rest.
SOURCES = ("replay", "held")


@dataclass(frozen=True)
class Landscape:
    """The maps of one checkpoint over a ``[G, G]`` grid (row i at ``ys[i]``, column j at ``xs[j]``)."""

    algo: str
    env_step: int  # of the checkpoint
    xs: np.ndarray  # [G] metres
    ys: np.ndarray  # [G] metres
    maps: dict[str, np.ndarray]  # name -> [G, G]: "V", and for MD "U", "I", "Psi@<angle>" per anchor
    anchors: np.ndarray  # [A, 2] metres (empty without Psi)
    source: str = "held"  # one of SOURCES (files written before the replay source say nothing: held)
    counts: np.ndarray | None = None  # [G, G] replay rows per bin (replay source)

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


def compute_landscape(run_dir: Path, grid: int = GRID, settle: int = SETTLE,
                      source: str = "auto") -> Landscape | None:
    """Evaluate the run's latest checkpoint by position; None when the run has no checkpoint.

    ``source``: ``replay``, ``held`` or ``auto`` (replay where the run observes state and kept its replay
    chunks, else held; see the module docstring).
    """
    from md_bench.errors import UserError
    from md_bench.study.checkpoints import load_run_agent, replay_streams

    if source not in (*SOURCES, "auto"):
        allowed = ", ".join(("auto", *SOURCES))
        raise UserError(f"landscape source {source!r} is not allowed; choose one of: {allowed}")
    loaded = load_run_agent(Path(run_dir))
    if loaded is None:  # a done run's checkpoint/ is its final one
        return None
    try:
        streams = None
        if source != "held" and getattr(loaded.env.unwrapped, "obs_type", None) == "state":
            try:
                streams = replay_streams(loaded, Path(run_dir), "the replay landscape")
            except UserError:
                if source == "replay":
                    raise
        elif source == "replay":
            raise UserError(f"{run_dir}: the replay landscape reads true positions off state observations; "
                            f"this run observes {loaded.cfg.env.obs or 'pixels'}")
        if streams is not None:
            return _replay_landscape(loaded, streams)
        return _held_landscape(loaded, grid, settle)
    finally:
        loaded.env.close()


def _anchor_points(geometry: RingGeometry) -> np.ndarray:
    """[A, 2] metres: ring 1's centre line at ``ANCHOR_ANGLES_DEG``."""
    c1 = geometry.centre_radii[0]
    return np.array([[c1 * math.cos(math.radians(a)), c1 * math.sin(math.radians(a))]
                     for a in ANCHOR_ANGLES_DEG])


def _head_maps(agent: Any, feat: Any, anchor_feat: Any) -> dict[str, Any]:
    """V, and for Mind Dreamer U, I and Psi(anchor, .) per anchor, at features [N, F] (torch, no grad)."""
    import torch

    maps = {"V": agent.ac.critics["extr"](feat).pred().float()}
    if hasattr(agent, "score"):  # Mind Dreamer and its variants
        maps["U"] = agent.uncertainty(feat).pred().float()
        maps["I"] = agent.epistemic(feat).pred().float()
        chunks = [agent.score(anchor_feat[:, None], part[None]).float() for part in feat.split(8192)]
        psi = torch.cat(chunks, 1)  # [A, N]
        maps.update({f"Psi@{a:g}": psi[k] for k, a in enumerate(ANCHOR_ANGLES_DEG)})
    return maps


def _replay_landscape(loaded: Any, streams: list[dict[str, np.ndarray]]) -> Landscape:
    """Heads at every replay posterior, averaged per ``BIN`` of true position; anchors: ring-1 rows."""
    import torch

    from md_bench.study.checkpoints import posteriors_of, split_episodes

    agent, geometry = loaded.agent, loaded.env.unwrapped.geometry
    half = geometry.field_half_size
    episodes = [ep for s in streams for ep in split_episodes(s)]
    positions = np.concatenate([ep["obs"] for ep in episodes])[:, :2].astype(np.float64) * half
    ring_one = np.flatnonzero(geometry.ring_of(positions) == 1)
    targets = _anchor_points(geometry)
    nearest = [int(ring_one[np.argmin(np.linalg.norm(positions[ring_one] - t, axis=1))]) for t in targets]
    with torch.no_grad(), torch.random.fork_rng():
        torch.manual_seed(0)  # the posteriors sample z: one fixed draw, so a map reproduces
        feat = posteriors_of(agent, episodes).feat()
        maps = _head_maps(agent, feat, feat[torch.as_tensor(nearest)])
    shaped, xs = {}, np.zeros(0)
    for name, value in maps.items():
        shaped[name], xs = binned_map(value.cpu().numpy(), positions, half)
    counts = bin_counts(positions, half)
    anchors = positions[nearest] if hasattr(agent, "score") else np.zeros((0, 2))
    return Landscape(loaded.cfg.algo, loaded.env_steps, xs, xs,
                     {k: v.astype(np.float32) for k, v in shaped.items()}, anchors, "replay", counts)


def _held_landscape(loaded: Any, grid: int, settle: int) -> Landscape:
    """Heads at a ball held at rest on a ``grid`` x ``grid`` grid of positions (the ``held`` source)."""
    import torch

    agent, cfg, env = loaded.agent, loaded.cfg, loaded.env
    geometry = env.unwrapped.geometry
    half = geometry.wall_radii[-1]
    xs = ys = np.linspace(-half, half, grid)
    x, y = np.meshgrid(xs, ys)
    points = np.stack([x.ravel(), y.ravel()], axis=-1)
    anchors = _anchor_points(geometry)
    with torch.no_grad():
        feat = _encode(agent, torch.as_tensor(_grid_observations(env, np.concatenate([points, anchors]))),
                       settle)
        maps = _head_maps(agent, feat[: len(points)], feat[len(points):])
    shaped = {name: value.cpu().numpy().reshape(grid, grid).astype(np.float32)
              for name, value in maps.items()}
    return Landscape(cfg.algo, loaded.env_steps, xs, ys, shaped,
                     anchors if hasattr(agent, "score") else np.zeros((0, 2)))


def _edges(half: float, size: float) -> np.ndarray:
    return np.linspace(-half, half, int(round(2 * half / size)) + 1)


def binned_map(values: np.ndarray, positions: np.ndarray, half: float,
               size: float = BIN) -> tuple[np.ndarray, np.ndarray]:
    """Mean of ``values`` [N] per ``size`` x ``size`` bin of ``positions`` [N, 2] over [-half, half]^2.

    Returns (map [G, G] with row i at y bin i and NaN in bins without rows, bin centres [G]).
    """
    edges = _edges(half, size)
    positions = np.asarray(positions, np.float64)
    args = (positions[:, 1], positions[:, 0])
    sums, _, _ = np.histogram2d(*args, bins=[edges, edges], weights=np.asarray(values, np.float64))
    counts, _, _ = np.histogram2d(*args, bins=[edges, edges])
    with np.errstate(invalid="ignore", divide="ignore"):
        values_map = np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)
    return values_map, 0.5 * (edges[:-1] + edges[1:])


def bin_counts(positions: np.ndarray, half: float, size: float = BIN) -> np.ndarray:
    """Rows per bin [G, G] of :func:`binned_map`'s grid."""
    edges = _edges(half, size)
    positions = np.asarray(positions, np.float64)
    counts, _, _ = np.histogram2d(positions[:, 1], positions[:, 0], bins=[edges, edges])
    return counts.astype(np.int64)


def ring_stats(values_map: np.ndarray, xs: np.ndarray, geometry: RingGeometry) -> dict[str, float]:
    """Per ring, the mean over its grid points or bins with values (centre on the ring), and their spread.

    ``between_var``: the variance of the (up to) three ring means; ``ring_range``: their max - min;
    ``ring_contrast``: that range over the std of all on-ring values (0 when the rings do not differ);
    ``best_ring``: the ring with the highest mean. ``values_map`` [G, G] lies on ``xs`` in both axes.
    """
    x, y = np.meshgrid(xs, xs)
    centres = np.stack([x, y], -1)
    on = ring_mask(centres, geometry) & np.isfinite(values_map)
    rings = geometry.ring_of(centres)
    means = [float(values_map[on & (rings == k)].mean()) if (on & (rings == k)).any() else math.nan
             for k in (1, 2, 3)]
    finite = [m for m in means if math.isfinite(m)]
    spread = float(np.std(values_map[on])) if on.any() else 0.0
    ring_range = max(finite) - min(finite) if finite else math.nan
    out = {f"ring_{k}": means[k - 1] for k in (1, 2, 3)}
    out.update({f"bins_ring_{k}": int((on & (rings == k)).sum()) for k in (1, 2, 3)})
    out.update(between_var=float(np.var(finite)) if finite else math.nan, ring_range=ring_range,
               ring_contrast=ring_range / spread if spread > 0 else 0.0,
               best_ring=int(np.nanargmax(means)) + 1 if finite else 0)
    return out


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
    extra = {"counts": land.counts.astype(np.int64)} if land.counts is not None else {}
    save_npz_atomic(Path(path), algo=np.array(land.algo), env_step=np.array(land.env_step),
                    xs=land.xs.astype(np.float32), ys=land.ys.astype(np.float32),
                    anchors=land.anchors.astype(np.float32), source=np.array(land.source), **extra, **arrays)


def read_landscape(path: Path) -> Landscape:
    """Load what ``write_landscape`` saved."""
    with np.load(path) as data:
        maps = {key[4:]: data[key] for key in data.files if key.startswith("map_")}
        source = str(data["source"]) if "source" in data.files else "held"
        counts = data["counts"] if "counts" in data.files else None
        return Landscape(str(data["algo"]), int(data["env_step"]), data["xs"].astype(np.float64),
                         data["ys"].astype(np.float64), maps, data["anchors"].astype(np.float64), source,
                         counts)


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
    """Per map: whether it tells the rings apart, then where it peaks and its gateway contrast.

    First the source and :func:`ring_stats`' ring means, between-ring variance and range (a map whose rings
    do not differ has no peak worth reading); then the highest point on the rings, its distance to a
    gateway and ``gateway_z``: (mean within ``GATEWAY_RADIUS`` of a gateway - mean elsewhere on the rings)
    / std on the rings; > 0 means the map is higher at the gateways than elsewhere.
    """
    with warnings.catch_warnings():  # replay bins: a gateway region no row visited is NaN, said as NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        return _landscape_rows(land, geometry)


def _landscape_rows(land: Landscape, geometry: RingGeometry) -> list[dict[str, Any]]:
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
        stats = ring_stats(values.astype(np.float64), land.xs, geometry)
        rows.append({
            "map": name, "source": land.source,
            **{k: float(stats[k]) for k in ("ring_1", "ring_2", "ring_3", "between_var", "ring_range")},
            "peak_x": round(float(at[0]), 4), "peak_y": round(float(at[1]), 4),
            "peak_ring": int(geometry.ring_of(at)), "peak_gateway_distance": round(
                float(gateway_distance(at, geometry)), 4), "gateway_z": round(float(contrast), 4),
            "min": float(np.nanmin(v)), "max": float(np.nanmax(v)),
        })
    return rows
