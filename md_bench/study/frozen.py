"""The objective on a frozen model (issue 25, item 5): where maximising Psi with G leads.

The paper says G finds "transition gateways at the rings' boundaries where V_RUF is high". In a training
run that claim is tangled with RL dynamics (the policy, the critics and G all move at once). Here it is
asked of the objective alone, per seed:

1. **A fixed replay** on one level, state observations: ``RANDOM_EPISODES`` uniform-random episodes (what a
   prefill sees: almost all ring 1) plus ``EXPERT_EPISODES`` scripted ones from evenly spaced start angles
   that cross the gateways. The scripted expert alone goes straight through and then holds still, so all
   its ring-2/3 rows would sit at the gateways (easy and medium align both at 22.5 deg) and "ring 2" could
   not be told apart from "gateway"; so each scripted episode runs the expert until the ball first reaches
   its target ring (2 and 3 alternately) and then tours that ring's centre line for the rest of the
   episode, which puts rows all round rings 2 and 3.
2. **An MD agent trained offline** on it with its own ``update()`` (preset tiny, the dmc-proprio-cpu
   learning rates, batch 16 x 32) with ``gen_fraction=0``: imagination starts from replay only, so G does
   not shape the policy or the critics. The losses' flattening (last 10% of updates against the 10% before)
   and the relay networks' R^2 against their own hindsight targets say how far it got.
3. **Everything but G frozen**: G is re-initialised (with fresh cross/elite pools) and trained for a number
   of steps by the agent's own ``_generator_step`` (contrast + L_mf, exactly as in training) from a fixed set
   of ring-1 anchors, the replay posteriors of ring-1 rows spread over angles; its replay negatives come
   from all replay posteriors. Only the anchor draw is replaced (``_fixed_anchors``); every parameter outside
   G is checked unchanged afterwards.
4. **Measured**: where G's outputs decode (rings, gateways, off the rings, distance from the anchor), and
   Psi(anchor, s') averaged over the anchors at the replay posteriors, binned by true position
   (``BIN`` m), with per-ring means and the gateway contrast of :func:`landscape_rows`.

Torch is imported inside the functions that need it; the measures are numpy.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

from md_bench.study.landscape import (
    BIN,
    GATEWAY_RADIUS,
    Landscape,
    binned_map,
    gateway_distance,
    landscape_rows,
    ring_mask,
    ring_stats,
)
from md_envs.three_ring.geometry import RingGeometry

__all__ = [
    "ANCHORS",
    "BIN",
    "EPISODE_STEPS",
    "EXPERT_EPISODES",
    "LOSSES",
    "RANDOM_EPISODES",
    "FrozenSettings",
    "SeedResult",
    "binned_map",
    "classify_psi",
    "decode_fractions",
    "flattening",
    "gateway_area_share",
    "ring_bin_means",
    "run_seed",
    "where_sentence",
]

#: Uniform-random episodes per seed: the ring-1 dynamics a prefill sees (at medium about 2% of them reach
#: ring 2), and the bulk of the replay, as in a training run's early replay.
RANDOM_EPISODES = 16
#: Scripted episodes per seed: enough start angles (0, 90, 180, 270 deg) that every ring-1 quarter leads to
#: a crossing, two touring ring 2 and two ring 3, yet few enough that ring 1 stays most of the replay.
EXPERT_EPISODES = 4
#: Steps per episode (the env's episode length).
EPISODE_STEPS = 500
#: Fixed ring-1 anchors of G (replay posteriors), spread evenly over angle.
ANCHORS = 64
#: Noise draws of G per anchor when its outputs are decoded.
DRAWS = 8
#: Batch of the offline updates (B x T), as dmc-proprio-cpu's.
BATCH, LENGTH = 16, 32
#: Replay batches whose hindsight pairs measure the relay networks' R^2.
R2_BATCHES = 8
#: The losses whose flattening is reported (metrics keys of MindDreamer.update).
LOSSES = ("loss/world_model", "loss/reward", "loss/critic", "loss/rvf", "loss/ruf", "loss/uncertainty",
          "loss/epistemic")
#: A loss has flattened when its last-10% mean is within this fraction of the 10% before.
FLAT_TOLERANCE = 0.05
#: A gateway contrast z (or ring contrast) below this is "nowhere distinct".
DISTINCT = 0.5
#: G's outputs are "at the gateways" when they lie there this many times more often than area predicts.
ENRICHED = 2.0
#: Gain of the tour's radial correction [action per metre] and its velocity damping [per m/s].
_TOUR_GAIN, _TOUR_DAMP = 40.0, 2.0


@dataclass(frozen=True)
class FrozenSettings:
    """One invocation's sizes."""

    level: str = "medium"
    seeds: tuple[int, ...] = (0, 1, 2)
    updates: int = 2000
    gen_steps: int = 300
    random_episodes: int = RANDOM_EPISODES
    expert_episodes: int = EXPERT_EPISODES
    episode_steps: int = EPISODE_STEPS
    anchors: int = ANCHORS


@dataclass
class SeedResult:
    """What one seed measured: the CSV row, and the arrays the figure draws."""

    row: dict[str, Any]
    decoded: np.ndarray  # [A * DRAWS, 2] metres: G's outputs after maximisation
    anchor_xy: np.ndarray  # [A, 2] true positions of the anchors
    psi_map: np.ndarray  # [G, G] binned Psi (NaN: no rows)
    xs: np.ndarray  # [G] bin centres
    losses: dict[str, np.ndarray]  # per-update training losses


# --- the fixed replay ----------------------------------------------------------------------------------


def _tour_action(obs: np.ndarray, geometry: RingGeometry) -> np.ndarray:
    """Push counter-clockwise along the current ring's centre line (radial error corrected, damped)."""
    from md_envs.three_ring.env import VELOCITY_SCALE

    x, y = float(obs[0]) * geometry.field_half_size, float(obs[1]) * geometry.field_half_size
    vx, vy = float(obs[2]) * VELOCITY_SCALE, float(obs[3]) * VELOCITY_SCALE
    r = max(math.hypot(x, y), 1e-9)
    cos_t, sin_t = x / r, y / r
    centre = geometry.centre_radii[int(geometry.ring_of((x, y))) - 1]
    radial = _TOUR_GAIN * (centre - r) - _TOUR_DAMP * (vx * cos_t + vy * sin_t)
    ax, ay = radial * cos_t - sin_t, radial * sin_t + cos_t
    scale = max(1.0, abs(ax), abs(ay))
    return np.array([ax / scale, ay / scale], dtype=np.float32)


def _rollout(env: Any, obs: np.ndarray, policy: Callable[[np.ndarray], np.ndarray]) -> dict[str, np.ndarray]:
    """One episode in the replay convention: o_t, a_t taken at o_t, the reward that came with o_t, flags."""
    rows: dict[str, list[Any]] = {k: [] for k in ("obs", "action", "reward", "is_first", "is_last",
                                                   "is_terminal")}
    reward, first, last, terminal = 0.0, True, False, False
    while True:
        action = policy(obs)
        for key, value in zip(rows, (obs, action, reward, first, last, terminal), strict=True):
            rows[key].append(value)
        if last:
            break
        obs, reward, terminal, truncated, _ = env.step(action)
        first, last = False, bool(terminal or truncated)
    return {k: np.asarray(v, dtype=np.float32 if k in ("obs", "action", "reward") else bool)
            for k, v in rows.items()}


def replay_episodes(env: Any, seed: int, random_episodes: int,
                    expert_episodes: int) -> list[dict[str, np.ndarray]]:
    """The fixed replay of one seed (module docstring, step 1); the env's episode length sets the steps."""
    base = env.unwrapped
    geometry = base.geometry
    rng = np.random.default_rng([seed, 0])
    episodes = []
    for _ in range(random_episodes):
        obs, _ = env.reset(seed=int(rng.integers(2**31)))
        episodes.append(_rollout(env, obs, lambda o: rng.uniform(-1.0, 1.0, 2).astype(np.float32)))
    for i in range(expert_episodes):
        angle = 2 * math.pi * i / expert_episodes
        obs, _ = env.reset(seed=int(rng.integers(2**31)), options={"angle": angle})
        target = 2 + i % 2
        reached = [False]

        def scripted(o: np.ndarray, target: int = target, reached: list[bool] = reached) -> np.ndarray:
            reached[0] = reached[0] or int(geometry.ring_of(o[:2] * geometry.field_half_size)) >= target
            return _tour_action(o, geometry) if reached[0] else base.expert_action().astype(np.float32)

        episodes.append(_rollout(env, obs, scripted))
    return episodes


def _fill_replay(episodes: list[dict[str, np.ndarray]], env: Any, seed: int) -> Any:
    """A one-stream ``Replay`` holding the episodes back to back (windows may span a start, as in runs)."""
    from md_bench.training.replay import Replay

    rows = sum(len(ep["reward"]) for ep in episodes)
    space, act = env.observation_space, env.action_space
    replay = Replay(rows, 1, space.shape, space.dtype, act.shape, act.dtype, seed=seed)
    for ep in episodes:
        for t in range(len(ep["reward"])):
            replay.add(0, {k: v[t] for k, v in ep.items()})
    return replay


# --- the agent ---------------------------------------------------------------------------------------


def agent_config(task: str) -> Any:
    """The agent: md, preset tiny, dmc-proprio-cpu's learning rates, batch 16 x 32, gen_fraction 0."""
    from md_bench.config import apply_overrides
    from md_bench.training.config import make_config
    from md_bench.training.cpu_presets import DMC_PROPRIO_CPU

    rates = [s for s in (*DMC_PROPRIO_CPU.settings, *DMC_PROPRIO_CPU.md_settings) if ".lr=" in s]
    cfg = make_config("md", "tiny", task)
    cfg = apply_overrides(cfg, ["env.obs=state", f"replay.batch_size={BATCH}",
                                f"replay.batch_length={LENGTH}", *rates, "agent.md.gen_fraction=0.0"])
    cfg.validate()
    return cfg


def train_offline(agent: Any, replay: Any, updates: int, say: Callable[[str], Any]) -> dict[str, np.ndarray]:
    """``updates`` of the agent's own ``update()`` on the fixed replay; the per-update ``LOSSES``."""
    import torch

    history: dict[str, list[float]] = {k: [] for k in LOSSES}
    start, every = time.monotonic(), max(1, updates // 10)
    for u in range(updates):
        batch = replay.sample(BATCH, LENGTH)
        metrics = agent.update({k: torch.as_tensor(v) for k, v in batch.items()})
        for key in LOSSES:
            history[key].append(float(metrics[key]) if key in metrics else math.nan)
        if (u + 1) % every == 0 or u + 1 == updates:
            rate = (time.monotonic() - start) / (u + 1)
            last = {k.split("/")[1]: v[-1] for k, v in history.items()}
            say(f"  update {u + 1}/{updates}: {rate:.2f} s/update, ETA {rate * (updates - u - 1) / 60:.1f} "
                f"min; losses: world model {last['world_model']:.3f}, critic {last['critic']:.3f}, "
                f"rvf {last['rvf']:.3f}, ruf {last['ruf']:.3f}")
    return {k: np.asarray(v) for k, v in history.items()}


def flattening(series: np.ndarray) -> float:
    """(mean of the last 10% - mean of the 10% before) / |mean of the 10% before|; NaN when too short."""
    series = np.asarray(series, np.float64)
    n = max(1, len(series) // 10)
    if len(series) < 2 * n or not len(series):
        return math.nan
    last, before = series[-n:].mean(), series[-2 * n:-n].mean()
    return float((last - before) / abs(before)) if before != 0 else math.nan


def relay_r2(agent: Any, replay: Any, seed: int) -> dict[str, float]:
    """R^2 of V_RVF and V_RUF (online networks and slow copies) against the hindsight targets they learn.

    The targets are ``_relay_step``'s: k-horizon relabelled pairs of replay batches with the slow value
    critic's (RVF) and slow U's (RUF) bootstrap; batches come from their own generator (training's draws are
    untouched). R^2 = 1 - SSE / SST over the valid pairs of ``R2_BATCHES`` batches.
    """
    import torch

    from md_bench.nn.relay import hindsight_pairs, relay_targets

    md, ac = agent.cfg.md, agent.ac.cfg
    rng = np.random.default_rng([seed, 1])
    pairs: dict[str, list[list[np.ndarray]]] = {}
    with torch.no_grad():
        for _ in range(R2_BATCHES):
            batch = {k: torch.as_tensor(v) for k, v in replay.sample(BATCH, LENGTH, rng=rng).items()}
            out, _ = agent.world_model_step(batch, learn=False)
            feat = out.post.feat()
            b, t, j = hindsight_pairs(BATCH, LENGTH, md.k, md.relay_pairs, device=agent.device)
            flags = batch["is_first"].bool(), batch["is_terminal"].bool()
            streams = (("rvf", batch["reward"].float(), agent.ac.slow_critics["extr"], ac.discount),
                       ("ruf", out.kl.float(), agent.uncertainty_slow, ac.discount ** 2))
            for name, signal, slow, discount in streams:
                ret, valid = relay_targets(signal, slow(feat).pred().float(), *flags, b, t, j, discount)
                keep = valid.bool()
                nets = (("online", getattr(agent, name)), ("slow", getattr(agent, f"{name}_target")))
                for source, net in nets:
                    pred = net(feat[b, t], feat[b, t + j]).pred().float()
                    pairs.setdefault(f"{name}_{source}", []).append([ret[keep].numpy(), pred[keep].numpy()])
    out_r2 = {}
    for key, parts in pairs.items():
        y = np.concatenate([p[0] for p in parts]).astype(np.float64)
        p = np.concatenate([p[1] for p in parts]).astype(np.float64)
        sst = float(((y - y.mean()) ** 2).sum()) if y.size else 0.0
        out_r2[f"r2_{key}"] = 1.0 - float(((y - p) ** 2).sum()) / sst if sst > 0 else math.nan
    return out_r2


# --- the frozen model: G alone -------------------------------------------------------------------------


def _reset_generator(agent: Any) -> None:
    """A freshly initialised G with a fresh optimiser and empty cross-batch and elite pools."""
    from md_bench.nn.generator import Generator
    from md_bench.nn.optim import Optimizer
    from md_bench.nn.pools import ElitePool, FifoPool

    md, rssm, feat = agent.cfg.md, agent.wm.rssm, agent.wm.feat_dim
    generator = Generator(rssm.deter_dim, rssm.cfg.stoch, rssm.cfg.classes, md.generator)
    agent.generator = generator.to(agent.device)
    agent.gen_opt = Optimizer(agent.generator.parameters(), md.generator.optim)
    agent.cross_pool = FifoPool(md.cross_pool, feat).to(agent.device)
    agent.elite_pool = ElitePool(md.elite_pool, feat, keep_anchors=md.elite_rescore).to(agent.device)


@contextmanager
def _fixed_anchors(agent: Any, anchors: Any) -> Iterator[list[int]]:
    """Make the first ``_anchors`` draw of each generator step return ``anchors``.

    Later draws of the step (the replay negatives) sample as usual. The yielded counter (the caller resets
    it before each step) counts the step's draws.
    """
    calls = [0]
    sample = type(agent)._anchors

    def pick(flat: Any, n: int) -> Any:
        calls[0] += 1
        if calls[0] == 1:
            if n != agent.cfg.md.anchors:  # the step's first draw is no longer its anchors: refuse to guess
                raise RuntimeError(f"_generator_step's first _anchors draw asked for {n} states, not the "
                                   f"{agent.cfg.md.anchors} anchors; frozen.py needs updating")
            return anchors
        return sample(agent, flat, n)

    agent._anchors = pick
    try:
        yield calls
    finally:
        del agent._anchors


def _frozen_state(agent: Any) -> dict[str, Any]:
    """Copies of every parameter and buffer outside G and the pools (what must not move)."""
    skip = ("generator.", "cross_pool.", "elite_pool.")
    named = [*agent.named_parameters(), *agent.named_buffers()]
    return {k: v.detach().clone() for k, v in named if not k.startswith(skip)}


def maximise(agent: Any, anchors: Any, negatives: Any, steps: int,
             say: Callable[[str], Any]) -> dict[str, Any]:
    """Re-initialise G, run ``steps`` of the agent's ``_generator_step`` from fixed anchors; only G moves."""
    import torch

    before = _frozen_state(agent)
    _reset_generator(agent)
    history: dict[str, list[float]] = {"loss/contrast": [], "md/psi_generated": [], "loss/manifold": []}
    every = max(1, steps // 5)
    with _fixed_anchors(agent, anchors) as calls:
        for s in range(steps):
            calls[0] = 0
            metrics = agent._generator_step(negatives)
            for key in history:
                history[key].append(float(metrics[key]))
            if (s + 1) % every == 0 or s + 1 == steps:
                say(f"  G step {s + 1}/{steps}: contrast {history['loss/contrast'][-1]:.3f}, "
                    f"Psi of G's states {history['md/psi_generated'][-1]:.3f}")
    after = _frozen_state(agent)
    frozen = before.keys() == after.keys() and all(torch.equal(before[k], after[k]) for k in before)
    return {"frozen": bool(frozen), **{k: np.asarray(v) for k, v in history.items()}}


def _pick_anchors(positions: np.ndarray, is_first: np.ndarray, n: int, geometry: RingGeometry) -> np.ndarray:
    """Indices of ``n`` distinct ring-1 rows (on the annulus, no episode start) nearest even angles."""
    rings = geometry.ring_of(positions)
    candidates = np.flatnonzero((rings == 1) & ~is_first & ring_mask(positions, geometry))
    if candidates.size < n:
        from md_bench.errors import UserError

        raise UserError(f"the replay has {candidates.size} ring-1 rows, fewer than --anchors {n}")
    angle = np.arctan2(positions[candidates, 1], positions[candidates, 0])
    chosen: list[int] = []
    free = np.ones(candidates.size, bool)
    for k in range(n):
        off = np.abs(np.angle(np.exp(1j * (angle - (-math.pi + 2 * math.pi * (k + 0.5) / n)))))
        off[~free] = np.inf
        best = int(np.argmin(off))
        free[best] = False
        chosen.append(int(candidates[best]))
    return np.asarray(chosen)


# --- measures (numpy) ------------------------------------------------------------------------------


def gateway_area_share(geometry: RingGeometry, grid: int = 1001) -> float:
    """Share of the rings' area within ``GATEWAY_RADIUS`` of a gateway centre (a fine grid's count)."""
    half = geometry.field_half_size
    x, y = np.meshgrid(np.linspace(-half, half, grid), np.linspace(-half, half, grid))
    points = np.stack([x, y], -1)
    on = ring_mask(points, geometry)
    near = on & (gateway_distance(points, geometry) <= GATEWAY_RADIUS)
    return float(near.sum() / on.sum())


def decode_fractions(decoded: np.ndarray, anchor_xy: np.ndarray, geometry: RingGeometry,
                     area_share: float | None = None) -> dict[str, float]:
    """Where positions ``decoded`` [N, 2] (m) lie; ``anchor_xy`` [N, 2] is each one's anchor.

    ``ring_k``: share on ring k's annulus; ``off_rings``: share inside the inner wall or beyond the outer one
    (no ball can be there; the four sum to 1); ``off_field``: share outside the square field;
    ``gateway``: share of the on-ring ones within ``GATEWAY_RADIUS`` of a gateway, beside ``gateway_area``,
    that region's share of the ring area (what uniform outputs would give), and their ratio ``enrichment``.
    """
    decoded = np.asarray(decoded, np.float64)
    on = ring_mask(decoded, geometry)
    rings = geometry.ring_of(decoded)
    share = gateway_area_share(geometry) if area_share is None else area_share
    near = on & (gateway_distance(decoded, geometry) <= GATEWAY_RADIUS)
    gateway = float(near.sum() / on.sum()) if on.any() else math.nan
    out = {f"ring_{k}": float((on & (rings == k)).mean()) for k in (1, 2, 3)}
    out.update(off_rings=float((~on).mean()),
               off_field=float((np.abs(decoded) > geometry.field_half_size).any(-1).mean()),
               gateway=gateway, gateway_area=share, enrichment=gateway / share if share > 0 else math.nan,
               median_anchor_distance=float(np.median(np.linalg.norm(decoded - anchor_xy, axis=-1))))
    return out


def ring_bin_means(psi_map: np.ndarray, xs: np.ndarray, geometry: RingGeometry) -> dict[str, float]:
    """:func:`ring_stats` of a Psi map with its keys as the frozen tables name them (``psi_ring_k``)."""
    stats = ring_stats(psi_map, xs, geometry)
    return {(f"psi_{k}" if k in ("ring_1", "ring_2", "ring_3") else k): v for k, v in stats.items()}


def classify_psi(row: dict[str, Any]) -> str:
    """Where one seed's Psi maximiser lies: "gateways", "ring k", or "nowhere distinct".

    Gateways: the argmax bin within ``GATEWAY_RADIUS`` of a gateway and gateway z >= ``DISTINCT``; else the
    best ring when the rings' contrast (range of ring means / on-ring std) reaches ``DISTINCT``.
    """
    if row["peak_gateway_distance"] <= GATEWAY_RADIUS and row["gateway_z"] >= DISTINCT:
        return "gateways"
    if row["ring_contrast"] >= DISTINCT and row["best_ring"]:
        return f"ring {row['best_ring']}"
    return "nowhere distinct"


def classify_outputs(row: dict[str, Any]) -> str:
    """Where most of one seed's G outputs decode: "gateways" (enriched ``ENRICHED``x), a ring, or off."""
    if math.isfinite(row["g_enrichment"]) and row["g_enrichment"] >= ENRICHED:
        return "gateways"
    shares = {"ring 1": row["g_ring_1"], "ring 2": row["g_ring_2"], "ring 3": row["g_ring_3"],
              "off the rings": row["g_off_rings"]}
    return max(shares, key=lambda k: shares[k])


def _majority(labels: list[str]) -> str:
    best = max(set(labels), key=lambda x: (labels.count(x), x))
    return best if labels.count(best) * 2 > len(labels) else "nowhere distinct (the seeds disagree)"


def where_sentence(rows: list[dict[str, Any]]) -> str:
    """The sentence on where the maximiser lies, from the per-seed rows (majority over seeds)."""
    psi = [r["psi_class"] for r in rows]
    gen = [r["g_class"] for r in rows]
    peaks = "; ".join(f"seed {r['seed']}: argmax bin in ring {r['peak_ring']}, "
                      f"{r['peak_gateway_distance']:.2f} m from the nearest gateway, gateway z "
                      f"{r['gateway_z']:+.2f}, ring contrast "
                      f"{r['ring_contrast']:.2f}" for r in rows)
    outputs = "; ".join(f"seed {r['seed']}: ring 1/2/3 {r['g_ring_1']:.0%}/{r['g_ring_2']:.0%}/"
                        f"{r['g_ring_3']:.0%}, off the rings {r['g_off_rings']:.0%}, at a gateway "
                        f"{r['g_gateway']:.0%} of the on-ring ones against an area share of "
                        f"{r['g_gateway_area']:.0%}" for r in rows)
    return (f"Psi's maximiser over binned replay posteriors lies **{_majority(psi)}** "
            f"(per seed: {', '.join(psi)}; {peaks}), and G's outputs after {rows[0]['gen_steps']} steps "
            f"decode mostly **{_majority(gen)}** (per seed: {', '.join(gen)}; {outputs}).")


# --- one seed --------------------------------------------------------------------------------------


def run_seed(settings: FrozenSettings, seed: int, say: Callable[[str], Any]) -> SeedResult:
    """Steps 1-4 of the module docstring for one seed (deterministic given the seed, on the CPU)."""
    import torch

    import md_envs
    from md_bench.agents.mind_dreamer import MindDreamer
    from md_bench.study.checkpoints import posteriors_of, split_episodes
    from md_bench.study.three_ring import LEVELS

    torch.manual_seed(seed)
    task = LEVELS[settings.level].task
    env = md_envs.make(task, obs_type="state", episode_length=settings.episode_steps)
    try:
        geometry = env.unwrapped.geometry
        half = geometry.field_half_size
        episodes = replay_episodes(env, seed, settings.random_episodes, settings.expert_episodes)
        replay = _fill_replay(episodes, env, seed)
        stream = {k: np.concatenate([ep[k] for ep in episodes]) for k in episodes[0]}
        xy = stream["obs"][:, :2].astype(np.float64) * half
        rings = geometry.ring_of(xy)
        index = _pick_anchors(xy, stream["is_first"], settings.anchors, geometry)  # before any training
        cfg = agent_config(task)
        agent = MindDreamer(cfg.agent, env.observation_space, env.action_space, "cpu")
        say(f"frozen: seed {seed}: {len(replay)} replay rows; {settings.updates} offline updates")
        losses = train_offline(agent, replay, settings.updates, say)
        r2 = relay_r2(agent, replay, seed)
        agent.eval()
        post = posteriors_of(agent, split_episodes(stream))  # each episode observed from its start
        anchors = post.map(lambda x: x[torch.as_tensor(index)])
        say(f"frozen: seed {seed}: G re-initialised; {settings.gen_steps} steps from {settings.anchors} "
            "ring-1 anchors, everything else frozen")
        result = maximise(agent, anchors, post, settings.gen_steps, say)
        with torch.no_grad():
            many = anchors.map(lambda x: x.repeat_interleave(DRAWS, 0))
            decoded = agent.wm.decode(agent.generator(many)).pred().float().numpy()[:, :2] * half
            anchor_feat = anchors.feat()
            feat = post.feat()
            psi = torch.cat([agent.score(anchor_feat[:, None], feat[None, i:i + 256]).mean(0)
                             for i in range(0, feat.shape[0], 256)]).numpy()
    finally:
        env.close()
    anchor_xy = np.repeat(xy[index], DRAWS, axis=0)
    psi_map, xs = binned_map(psi, xy, half)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a gateway region without rows gives NaN
        (peak,) = landscape_rows(Landscape("md", 0, xs, xs, {"Psi": psi_map}, np.zeros((0, 2))), geometry)
    row: dict[str, Any] = {"level": settings.level, "seed": seed, "updates": settings.updates,
                           "gen_steps": settings.gen_steps, "replay_rows": len(replay),
                           **{f"replay_ring_{k}": int((rings == k).sum()) for k in (1, 2, 3)}}
    for key, series in losses.items():
        row[f"flat_{key.split('/')[1]}"] = flattening(series)
    changes = [row[f"flat_{k.split('/')[1]}"] for k in LOSSES]
    row["losses_flattened"] = int(sum(abs(c) <= FLAT_TOLERANCE for c in changes if math.isfinite(c)))
    row.update(r2)
    row["frozen_ok"] = result["frozen"]
    row["contrast_first"] = float(result["loss/contrast"][0])
    row["contrast_last"] = float(result["loss/contrast"][-1])
    row["psi_gen_first"] = float(result["md/psi_generated"][0])
    row["psi_gen_last"] = float(result["md/psi_generated"][-1])
    row.update({f"g_{k}": v for k, v in decode_fractions(decoded, anchor_xy, geometry).items()})
    row.update(ring_bin_means(psi_map, xs, geometry))
    row.update({k: peak[k] for k in ("peak_x", "peak_y", "peak_ring", "peak_gateway_distance", "gateway_z")})
    row["psi_bin_min"], row["psi_bin_max"] = peak["min"], peak["max"]
    row["psi_class"], row["g_class"] = classify_psi(row), classify_outputs(row)
    return SeedResult(row, decoded, xy[index], psi_map, xs, losses)
