"""The study's precondition: whether the world model knows Three-Ring's structure before any comparison.

Mind Dreamer's argument (paper, Introduction: "the world model's manifold discovery outpaces the policy's
sparse-reward optimization") needs a world model that already knows what lies past the gateways: a reward
head that pays more in ring 2 than in ring 1, a critic that values ring 2 above ring 1, and dynamics that
carry a pushed ball through a gateway. Where that does not hold, no generator can help, and a comparison
of hitting times says nothing about the mechanism. This module measures it for one checkpoint:

- **ring means** of the reward head and of the critic V over *replay posteriors* (the states the heads
  were trained on), binned by the ball's true ring (state observations carry the exact position), with
  95% cluster-bootstrap intervals over episodes (rows of one episode are not independent), and the same
  over posteriors of scripted-expert episodes from fixed start angles (every ring, whatever the replay
  holds);
- **open-loop pushes**: from every replayed ring-1 state within ``GATEWAY_RADIUS`` of gateway 1->2, the
  world model imagines ``PUSH_STEPS`` steps of a full outward push (no observations), and the decoded
  position's ring at the end is compared with the true physics from the same position and velocity.

It passes when ring 2's mean exceeds ring 1's for the reward head and for V with the interval of the
difference above 0, both on replay posteriors (with ring-2 rows from at least ``MIN_EPISODES`` episodes:
one visit's rows give a zero-width interval) and on the expert's states (the heads generalise over the
ring, not only over the states they saw), at least ``PUSH_PASS`` of the pushes the true physics carries
into ring 2 also land in ring 2 in the model, and at most ``WALL_PASS`` of the pushes a closed wall stops
go through it in the model. Replay without ring-2 rows fails it: the model cannot know.
Torch is imported lazily; everything else is numpy.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from md_bench.study.landscape import GATEWAY_RADIUS

__all__ = [
    "as_dict",
    "EXPERT_ANGLES_DEG",
    "PUSH_PASS",
    "PUSH_STEPS",
    "WALL_ANGLE_DEG",
    "WALL_PASS",
    "Precondition",
    "RingMeans",
    "check_run",
    "cluster_ring_means",
]

#: Steps of the open-loop push: from rest on ring 1's centre line a full outward push at gateway 1->2
#: crosses wall 1 after 10 steps at every level, and 15 is the imagination horizon.
PUSH_STEPS = 15
#: Share of the physically successful pushes the model must also carry into ring 2 ("most cases").
PUSH_PASS = 0.5
#: A ring's replay interval needs rows from this many episodes (one visit's rows give a zero-width one).
MIN_EPISODES = 2
#: At most this many pushes of each kind (gateway, wall), evenly spaced over the replay's candidates.
MAX_PUSHES = 200
#: Largest share of the wall pushes (outward where wall 1 is closed) the model may carry into ring 2.
WALL_PASS = 0.2
#: A ring-1 state is "at a closed wall" this far round [deg] from gateway 1->2's centre, or further.
WALL_ANGLE_DEG = 60.0
#: Start angles [deg] of the scripted-expert episodes observed through the world model.
EXPERT_ANGLES_DEG = (0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0)
#: Steps of each expert episode (it reaches ring 3 well within this from any start).
EXPERT_STEPS = 300


@dataclass(frozen=True)
class RingMeans:
    """A head's mean per ring over a set of states, with cluster-bootstrap 95% intervals."""

    mean: tuple[float, float, float]  # NaN where a ring has no rows
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    rows: tuple[int, int, int]
    episodes: tuple[int, int, int]  # episodes with at least one row in the ring
    diff21: tuple[float, float, float]  # ring 2 - ring 1: (estimate, lo, hi)
    diff32: tuple[float, float, float]  # ring 3 - ring 2


@dataclass
class Precondition:
    """One checkpoint's precondition figures and verdict."""

    run: str
    algo: str
    task: str
    env_step: int
    updates: int
    replay_rows: int
    reward: dict[str, RingMeans]  # "replay" / "expert"
    value: dict[str, RingMeans]
    push_starts: int  # replayed ring-1 states near gateway 1->2
    push_true: int  # of them, pushes the physics carries into ring 2
    push_model: int  # of those, pushes the model also carries into ring 2
    push_model_any: int  # pushes the model carries into ring 2, whatever the physics does
    wall_starts: int = 0  # replayed ring-1 states at least ``WALL_ANGLE_DEG`` round from gateway 1->2
    wall_true: int = 0  # of them, pushes the physics keeps in ring 1 (the wall stops the ball)
    wall_model: int = 0  # of those, pushes the model wrongly carries past the wall
    checks: dict[str, bool] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        """All checks hold."""
        return bool(self.checks) and all(self.checks.values())


def cluster_ring_means(values: np.ndarray, rings: np.ndarray, episode: np.ndarray, boot: int = 2000,
                       seed: int = 0) -> RingMeans:
    """Per-ring means of ``values`` [N] and percentile intervals from resampling whole episodes.

    ``rings`` [N] in 1..3 and ``episode`` [N] (ids) come with each row; one draw of episodes serves every
    ring and both differences, so the intervals of a difference account for its two means' correlation.
    """
    values, rings = np.asarray(values, np.float64), np.asarray(rings)
    _, ep = np.unique(np.asarray(episode), return_inverse=True)
    n_ep = int(ep.max()) + 1 if len(ep) else 0
    sums = np.zeros((n_ep, 3))
    counts = np.zeros((n_ep, 3))
    for k in range(3):
        mask = rings == k + 1
        np.add.at(sums[:, k], ep[mask], values[mask])
        np.add.at(counts[:, k], ep[mask], 1.0)
    with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rings (no rows) stay NaN
        mean = sums.sum(0) / counts.sum(0)
        rng = np.random.default_rng(seed)
        draws = rng.integers(0, max(n_ep, 1), size=(boot, n_ep))
        boot_means = sums[draws].sum(1) / counts[draws].sum(1)  # [boot, 3]
        lo, hi = np.nanpercentile(boot_means, 2.5, 0), np.nanpercentile(boot_means, 97.5, 0)

    def diff(a: int, b: int) -> tuple[float, float, float]:
        d = boot_means[:, b] - boot_means[:, a]
        d = d[np.isfinite(d)]
        if not np.isfinite(mean[a]) or not np.isfinite(mean[b]) or not d.size:
            return (math.nan, math.nan, math.nan)
        return (float(mean[b] - mean[a]), float(np.percentile(d, 2.5)), float(np.percentile(d, 97.5)))

    def trio(x: Any) -> tuple[float, float, float]:
        return tuple(float(v) for v in np.broadcast_to(x, 3))  # type: ignore[return-value]

    return RingMeans(trio(mean), trio(lo), trio(hi), tuple(int(c) for c in counts.sum(0)),  # type: ignore[arg-type]
                     tuple(int(c) for c in (counts > 0).sum(0)), diff(0, 1), diff(1, 2))  # type: ignore[arg-type]


def _heads(agent: Any, state: Any) -> tuple[np.ndarray, np.ndarray]:
    """(reward head, critic V) predictions at states [N]."""
    import torch

    with torch.no_grad():
        feat = state.feat()
        reward = agent.wm.reward(feat).pred().float().cpu().numpy()
        value = agent.ac.critics["extr"](feat).pred().float().cpu().numpy()
    return reward, value


def _expert_episodes(env: Any, steps: int = EXPERT_STEPS) -> list[dict[str, np.ndarray]]:
    """Scripted-expert episodes from ``EXPERT_ANGLES_DEG`` as replay-format rows."""
    episodes = []
    for angle in EXPERT_ANGLES_DEG:
        obs, _ = env.reset(seed=0, options={"angle": math.radians(angle)})
        rows: dict[str, list[Any]] = {"obs": [], "action": [], "is_first": [], "reward": []}
        for t in range(steps):
            action = env.unwrapped.expert_action().astype(np.float32)
            rows["obs"].append(obs)
            rows["action"].append(action)
            rows["is_first"].append(t == 0)
            obs, reward, _, _, _ = env.step(action)
            rows["reward"].append(reward)
        episodes.append({k: np.asarray(v) for k, v in rows.items()})
    return episodes


def _outward(positions: np.ndarray) -> np.ndarray:
    """A full outward push at each position: the radial direction scaled so its larger component is 1."""
    radial = positions / np.maximum(np.linalg.norm(positions, axis=-1, keepdims=True), 1e-9)
    return (radial / np.abs(radial).max(-1, keepdims=True)).astype(np.float32)


def _push_model(agent: Any, start: Any, actions: np.ndarray, half: float, geometry: Any) -> np.ndarray:
    """Ring of the decoded position after ``PUSH_STEPS`` imagined steps of constant ``actions`` [N, 2]."""
    import torch

    with torch.no_grad():
        state, act = start, torch.as_tensor(actions)
        for _ in range(PUSH_STEPS):
            state = agent.wm.rssm.img_step(state, agent.wm.action_input(act))
        decoded = agent.wm.decode(state).pred().float().cpu().numpy()
    return geometry.ring_of(decoded[:, :2] * half)


def _push_true(obs: np.ndarray, actions: np.ndarray, env: Any) -> np.ndarray:
    """Ring after ``PUSH_STEPS`` true steps from each observed position and velocity under ``actions``."""
    from md_envs.three_ring.env import VELOCITY_SCALE
    from md_envs.three_ring.physics import RingDynamics

    base = env.unwrapped
    dynamics = RingDynamics(base.geometry, base.attractor_stiffness)
    half = base.geometry.field_half_size
    rings = np.zeros(len(obs), np.int64)
    for i, (o, a) in enumerate(zip(obs, actions, strict=True)):
        dynamics.reset(float(o[0]) * half, float(o[1]) * half)
        dynamics.set_velocity(float(o[2]) * VELOCITY_SCALE, float(o[3]) * VELOCITY_SCALE)
        for _ in range(PUSH_STEPS):
            x, y, _, _ = dynamics.step(float(a[0]), float(a[1]))
        rings[i] = dynamics.ring(x, y)
    return rings


def check_run(run_dir: Path, checkpoint: Path | None = None, boot: int = 2000) -> Precondition | None:
    """The precondition of a run's checkpoint (default ``checkpoint/``); None without one.

    Needs state observations (the true position is read off them) and the run's memory-store replay chunks
    up to the checkpoint (``replay/``): a ``UserError`` says so otherwise.
    """
    import torch

    from md_bench.errors import UserError
    from md_bench.study.checkpoints import load_run_agent, posteriors_of, replay_streams, split_episodes

    loaded = load_run_agent(Path(run_dir), checkpoint)
    if loaded is None:
        return None
    torch.manual_seed(0)  # the imagined pushes sample z: one fixed draw, so a check reproduces
    agent, cfg, env = loaded.agent, loaded.cfg, loaded.env
    try:
        base = env.unwrapped
        if getattr(base, "obs_type", None) != "state":
            raise UserError(f"{run_dir}: the precondition check reads true positions off state observations; "
                            f"this run observes {cfg.env.obs or 'pixels'}")
        streams = replay_streams(loaded, Path(run_dir), "the precondition check")
        geometry, half = base.geometry, base.geometry.field_half_size
        episodes = [ep for s in streams for ep in split_episodes(s)]
        result = Precondition(
            run=str(run_dir), algo=cfg.algo, task=cfg.env.task, env_step=loaded.env_steps,
            updates=int(loaded.state["counters"].get("updates", 0)),
            replay_rows=int(sum(len(ep["reward"]) for ep in episodes)), reward={}, value={},
            push_starts=0, push_true=0, push_model=0, push_model_any=0)
        sources = {"replay": episodes, "expert": _expert_episodes(env)}
        for name, eps in sources.items():
            post = posteriors_of(agent, eps)
            obs = np.concatenate([ep["obs"] for ep in eps])
            rings = geometry.ring_of(obs[:, :2].astype(np.float64) * half)
            ep_id = np.concatenate([np.full(len(ep["reward"]), i) for i, ep in enumerate(eps)])
            reward, value = _heads(agent, post)
            result.reward[name] = cluster_ring_means(reward, rings, ep_id, boot)
            result.value[name] = cluster_ring_means(value, rings, ep_id, boot)
            if name == "replay":
                near = _near_gateway(obs[:, :2].astype(np.float64) * half, rings, geometry)
                index = np.flatnonzero(near)
                if index.size:
                    true, model = _pushes(agent, post, obs, index, env)
                    result.push_starts = int(true.size)
                    result.push_true = int((true >= 2).sum())
                    result.push_model = int(((true >= 2) & (model >= 2)).sum())
                    result.push_model_any = int((model >= 2).sum())
                wall = np.flatnonzero(_at_wall(obs[:, :2].astype(np.float64) * half, rings, geometry))
                if wall.size:
                    true, model = _pushes(agent, post, obs, wall, env)
                    result.wall_starts = int(true.size)
                    result.wall_true = int((true == 1).sum())
                    result.wall_model = int(((true == 1) & (model >= 2)).sum())
    finally:
        env.close()
    result.checks = {"replay holds ring-2 rows": result.reward["replay"].rows[1] > 0}
    for head, table in (("reward head", result.reward), ("critic V", result.value)):
        replay, expert = table["replay"], table["expert"]
        name = f"{head}: ring 2 > ring 1 on replay (>= {MIN_EPISODES} ring-2 episodes, CI above 0)"
        result.checks[name] = replay.episodes[1] >= MIN_EPISODES and _above_zero(replay.diff21)
        result.checks[f"{head}: ring 2 > ring 1 on expert episodes (CI above 0)"] = _above_zero(expert.diff21)
    result.checks.update({
        f"open-loop push at gateway 1->2 lands in ring 2 in >= {PUSH_PASS:.0%} of true crossings":
            result.push_true > 0 and result.push_model >= PUSH_PASS * result.push_true,
        f"open-loop push at a closed wall stays in ring 1 in >= {1 - WALL_PASS:.0%} of true stops":
            result.wall_true > 0 and result.wall_model <= WALL_PASS * result.wall_true,
    })
    return result


def _pushes(agent: Any, post: Any, obs: np.ndarray, index: np.ndarray,
            env: Any) -> tuple[np.ndarray, np.ndarray]:
    """(true ring, model ring) after a full outward push from the replay rows ``index``."""
    index = _spread(index, MAX_PUSHES)
    geometry, half = env.unwrapped.geometry, env.unwrapped.geometry.field_half_size
    actions = _outward(obs[index, :2].astype(np.float64))
    model = _push_model(agent, post.map(lambda x: x[index]), actions, half, geometry)
    return _push_true(obs[index], actions, env), model


def _spread(index: np.ndarray, most: int) -> np.ndarray:
    """At most ``most`` entries of ``index``, evenly spaced (all of them when there are fewer)."""
    if index.size <= most:
        return index
    return index[np.linspace(0, index.size - 1, most).round().astype(np.int64)]


def _at_wall(positions: np.ndarray, rings: np.ndarray, geometry: Any) -> np.ndarray:
    """Ring-1 positions at least ``WALL_ANGLE_DEG`` round from gateway 1->2 (wall 1 closed outward)."""
    angle = np.arctan2(positions[:, 1], positions[:, 0]) - geometry.gateway_angles[0]
    off = np.degrees(np.abs(np.angle(np.exp(1j * angle))))
    return (rings == 1) & (off >= WALL_ANGLE_DEG)


def _above_zero(diff: tuple[float, float, float]) -> bool:
    return bool(np.isfinite(diff[1]) and diff[1] > 0)


def _near_gateway(positions: np.ndarray, rings: np.ndarray, geometry: Any) -> np.ndarray:
    """Ring-1 positions within ``GATEWAY_RADIUS`` of gateway 1->2's centre (on wall 1)."""
    angle, radius = geometry.gateway_angles[0], geometry.wall_radii[1]
    centre = np.array([radius * math.cos(angle), radius * math.sin(angle)])
    return (rings == 1) & (np.linalg.norm(positions - centre, axis=-1) <= GATEWAY_RADIUS)


def as_dict(result: Precondition) -> dict[str, Any]:
    """Everything of a result as strict JSON-ready data: lists for tuples, None for NaN (an empty ring)."""
    data = asdict(result)
    data["passed"] = result.passed
    return _strict(data)


def _strict(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _strict(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_strict(v) for v in value]
    return value


def _cell(means: RingMeans, k: int) -> str:
    if not math.isfinite(means.mean[k]):
        return "- (no rows)"
    return f"{means.mean[k]:.3f} [{means.lo[k]:.3f}, {means.hi[k]:.3f}] ({means.rows[k]} rows)"


def _diff_cell(diff: tuple[float, float, float]) -> str:
    return "-" if not math.isfinite(diff[0]) else f"{diff[0]:+.3f} [{diff[1]:+.3f}, {diff[2]:+.3f}]"


def format_precondition(result: Precondition) -> str:
    """A markdown block: the ring means, the pushes and each check with its verdict."""
    lines = [f"### {result.run}: {result.algo} on {result.task} at env step {result.env_step} "
             f"({result.updates} updates, {result.replay_rows} replay rows)", "",
             "| head | states | ring 1 | ring 2 | ring 3 | ring 2 - ring 1 | ring 3 - ring 2 |",
             "|---|---|---|---|---|---|---|"]
    for head, table in (("reward head", result.reward), ("critic V", result.value)):
        for source, means in table.items():
            lines.append(f"| {head} | {source} | " + " | ".join(_cell(means, k) for k in range(3))
                         + f" | {_diff_cell(means.diff21)} | {_diff_cell(means.diff32)} |")
    lines += ["", f"Open-loop pushes ({PUSH_STEPS} imagined steps of a full outward push): at gateway "
              f"1->2, {result.push_model} of the {result.push_true} the physics carries into ring 2 also "
              f"land there in the model ({result.push_starts} starts; {result.push_model_any} land in ring 2 "
              f"in the model in all); at closed walls, the model carries {result.wall_model} of the "
              f"{result.wall_true} the wall stops into ring 2 ({result.wall_starts} starts).", ""]
    lines += [f"- [{'x' if ok else ' '}] {name}" for name, ok in result.checks.items()]
    lines += ["", f"**{'PASS' if result.passed else 'FAIL'}**: "
              + ("the world model and critic know the structure MD's generator needs."
                 if result.passed else "the premise does not hold at this checkpoint."), ""]
    return "\n".join(lines)
