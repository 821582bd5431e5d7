"""Three-Ring env speed on one core, and the figures of docs/three_ring.md.

    python benchmarks/bench_three_ring.py                 # steps/s, state and pixels (median of repeats)
    python benchmarks/bench_three_ring.py --make          # the same through md_envs.make (with wrappers)
    python benchmarks/bench_three_ring.py --check         # random policy vs scripted expert: ring reach rates
    python benchmarks/bench_three_ring.py --check --difficulty easy --episodes 1000   # one level
    python benchmarks/bench_three_ring.py --figure docs/img/three_ring.png

Steps/s are for uniform random actions (drawn per episode in one batch), counting every
step and the reset at each episode start, so the reset cost is amortised over an episode.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time

import numpy as np

from md_envs.suites import THREE_RING_LEVELS
from md_envs.three_ring import ThreeRingEnv
from md_envs.three_ring.reach import POLICIES, random_reach


def _pin_one_core() -> str:
    if not hasattr(os, "sched_setaffinity"):
        return "not pinned"
    core = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {core})
    return f"pinned to core {core}"


def steps_per_second(
    obs_type: str, steps: int, repeats: int, made: bool = False, seed: int = 0
) -> list[float]:
    """Steps/s of ``repeats`` runs of ``steps`` env steps each, resets included.

    ``made``: through ``md_envs.make`` (Gymnasium's wrappers included) instead of the bare env.
    """
    if made:
        import md_envs

        env = md_envs.make("three_ring", obs_type=obs_type)
    else:
        env = ThreeRingEnv(obs_type=obs_type)
    length = env.unwrapped.episode_length
    rng = np.random.default_rng(seed)
    rates = []
    for _ in range(repeats):
        done, episode = 0, 0
        start = time.perf_counter()
        while done < steps:
            env.reset(seed=seed + episode)
            episode += 1
            for action in rng.uniform(-1.0, 1.0, (length, 2)).astype(np.float32):
                env.step(action)
            done += length
        rates.append(done / (time.perf_counter() - start))
    return rates


def _binomial_ci(hits: int, n: int) -> str:
    """Wilson 95% interval of a rate, in percent."""
    z, p = 1.96, hits / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return f"[{100 * max(0.0, centre - half):.1f}, {100 * min(1.0, centre + half):.1f}]%"


def reach_check(episodes: int, expert_seeds: int, levels: list[str]) -> None:
    """Print, per difficulty level, how often random actions and the expert reach rings 2 and 3, and when.

    Random actions (``md_envs.three_ring.reach``): uniform on [-1, 1]^2, and a normal with std 1 clipped to
    the box (closer to an untrained Gaussian actor); each from uniform start angles (the calibrated figure)
    and, the worst case, starting right at the ring 1 -> 2 gateway.
    """
    for name in levels:
        level = THREE_RING_LEVELS[name]
        kwargs = level.env_kwargs()
        env = ThreeRingEnv(obs_type="state", **kwargs)
        settings = ", ".join(f"{k}={v}" for k, v in kwargs.items()) or "the defaults"
        print(f"level {name} ({level.state_id}: {settings})")
        print(f"  random actions: {episodes} episodes ({episodes * env.episode_length} steps) per row, "
              f"seeds 0..{episodes - 1}")
        for policy in POLICIES:
            for start in ("uniform start", "start at gateway 1->2"):
                angle = env.geometry.gateway_angles[0] if start.startswith("start at") else None
                count = random_reach(episodes, 0, policy, angle, **kwargs)
                print(
                    f"    {policy:14s} {start:22s}: ring 2 in {count.ring2} ({100 * count.ring2_rate:.1f}% "
                    f"{_binomial_ci(count.ring2, episodes)}), ring 3 in {count.ring3} "
                    f"({100 * count.ring3_rate:.1f}% {_binomial_ci(count.ring3, episodes)}); largest radius "
                    f"{count.max_radius:.3f} m"
                )
        expert = np.zeros((expert_seeds, 3), dtype=np.int64)
        returns = np.zeros(expert_seeds)
        for seed in range(expert_seeds):
            env.reset(seed=seed)
            truncated = False
            while not truncated:
                _, reward, _, truncated, info = env.step(env.expert_action())
                returns[seed] += reward
            expert[seed] = info["first_reach"]
        print(f"  expert: {expert_seeds} episodes, seeds 0..{expert_seeds - 1}, "
              f"mean return {returns.mean():.1f}")
        for ring in (2, 3):
            hit = expert[:, ring - 1]
            ok = hit[hit >= 0]
            print(
                f"    ring {ring}: reached in {len(ok)}/{expert_seeds}; first hitting step "
                f"median {np.median(ok):.0f}, min {ok.min()}, max {ok.max()}"
            )


def figure(path: str) -> None:
    """Save the field with its geometry, one expert trajectory, and the 64 x 64 observation."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    env = ThreeRingEnv(obs_type="pixels", render_mode="rgb_array")
    obs, info = env.reset(seed=3, options={"angle": 1.2 * np.pi})
    frame = env.render()
    positions = [info["position"]]
    truncated = False
    while not truncated:
        obs, _, _, truncated, info = env.step(env.expert_action())
        positions.append(info["position"])
        if info["ring"] == 3 and len(positions) == info["first_reach"][2] + 1:
            last_obs = obs
    geometry, size = env.geometry, frame.shape[0]
    trail = geometry.to_pixel(np.array(positions), size)
    fig, axes = plt.subplots(1, 2, figsize=(10, 5), gridspec_kw={"width_ratios": [1, 1]})
    axes[0].imshow(frame)
    axes[0].plot(trail[:, 0], trail[:, 1], color="white", lw=1.0, label="expert trajectory")
    gates = np.array(
        [
            r * np.array([np.cos(a), np.sin(a)])
            for r, a in zip(geometry.wall_radii[1:3], geometry.gateway_angles, strict=True)
        ]
    )
    axes[0].plot(
        *geometry.to_pixel(gates, size).T, "x", color="cyan", ms=8, mew=2, label="gateways 1->2, 2->3"
    )
    hits = [int(info["first_reach"][ring - 1]) for ring in (2, 3)]
    axes[0].plot(
        *trail[hits].T, "o", ms=7, mfc="none", mec="yellow", label=f"rings 2, 3 reached at steps {hits}"
    )
    axes[0].set_title("render (256 x 256) with geometry.to_pixel trajectory")
    axes[0].legend(loc="lower right", fontsize=8)
    axes[1].imshow(last_obs, interpolation="nearest")
    axes[1].set_title("pixel observation (64 x 64) on entering ring 3")
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    fig.savefig(path, dpi=100)
    print(f"saved {path}")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--steps", type=int, default=20_000, help="env steps per repeat")
    parser.add_argument("--repeats", type=int, default=5, help="repeats; the median is reported")
    parser.add_argument("--make", action="store_true", help="time md_envs.make('three_ring') instead")
    parser.add_argument("--check", action="store_true", help="random vs expert ring reach rates instead")
    parser.add_argument("--episodes", type=int, default=1000, help="random-action episodes per --check row")
    parser.add_argument("--difficulty", default=",".join(THREE_RING_LEVELS),
                        help="comma list of levels for --check (default: all, easy,medium,hard)")
    parser.add_argument("--figure", metavar="PATH", help="save the docs figure to PATH instead")
    args = parser.parse_args()
    if args.figure:
        figure(args.figure)
        return
    if args.check:
        levels = [name.strip() for name in args.difficulty.split(",") if name.strip()]
        unknown = [name for name in levels if name not in THREE_RING_LEVELS]
        if unknown or not levels:
            parser.error(f"--difficulty takes levels from {', '.join(THREE_RING_LEVELS)}, "
                         f"got {args.difficulty!r}")
        reach_check(episodes=args.episodes, expert_seeds=100, levels=levels)
        return
    what = "md_envs.make('three_ring')" if args.make else "bare ThreeRingEnv"
    print(f"Three-Ring, {what}, {_pin_one_core()}, {args.repeats} x {args.steps} steps, 500-step episodes")
    for obs_type in ("state", "pixels"):
        rates = steps_per_second(obs_type, args.steps, args.repeats, made=args.make)
        print(
            f"  {obs_type:6s}: median {statistics.median(rates):8.0f} steps/s  (runs: "
            + ", ".join(f"{r:.0f}" for r in rates)
            + ")"
        )


if __name__ == "__main__":
    main()
