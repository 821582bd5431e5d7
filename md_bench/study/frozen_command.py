"""``md-bench study frozen``: parsing, checks and progress for md_bench.study.frozen."""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path
from typing import Any

__all__ = ["register_frozen", "run_frozen"]

#: The largest count any size option takes (as elsewhere in md-bench: a typo, not a plan, beyond it).
_MOST = 10_000


def register_frozen(which: Any) -> None:
    """Add ``md-bench study frozen`` to the study's subcommands."""
    from md_bench.study import frozen

    p = which.add_parser(
        "frozen",
        help="the objective on a frozen model: where maximising Psi with G leads (issue 25, item 5)",
        description="Per seed: a fixed replay (random plus scripted episodes that cross the gateways, state "
        "observations), an md agent (preset tiny, dmc-proprio-cpu learning rates) trained offline on it with "
        "replay-only imagination starts, then everything but G frozen, G re-initialised and trained by its "
        "own loss from fixed ring-1 anchors. Writes frozen.csv, frozen.md and frozen.png/.pdf: where G's "
        "outputs decode and Psi over binned replay posteriors (docs/study.md, 'The objective on a frozen "
        "model').",
    )
    p.add_argument("--level", default="medium", metavar="LEVEL", help="Three-Ring level (default medium)")
    p.add_argument("--seeds", default="0,1,2", metavar="N|A,B",
                   help="a count (3 = seeds 0..2) or a comma list (default 0,1,2)")
    p.add_argument("--updates", type=int, default=2000, metavar="N",
                   help="offline md updates per seed, batch 16 x 32 (default 2000)")
    p.add_argument("--gen-steps", type=int, default=300, metavar="M",
                   help="G steps on the frozen model per seed (default 300)")
    p.add_argument("--random-episodes", type=int, default=frozen.RANDOM_EPISODES, metavar="N",
                   help=f"random-action episodes in each replay (default {frozen.RANDOM_EPISODES})")
    p.add_argument("--expert-episodes", type=int, default=frozen.EXPERT_EPISODES, metavar="N",
                   help=f"scripted episodes that cross the gateways (default {frozen.EXPERT_EPISODES})")
    p.add_argument("--episode-steps", type=int, default=frozen.EPISODE_STEPS, metavar="N",
                   help=f"steps per episode (default {frozen.EPISODE_STEPS})")
    p.add_argument("--anchors", type=int, default=frozen.ANCHORS, metavar="N",
                   help=f"fixed ring-1 anchors of G (default {frozen.ANCHORS})")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="output folder (default results/three_ring/frozen/<level>)")
    p.add_argument("--analyse-only", action="store_true",
                   help="train nothing; rewrite the tables and figure from the seed<k>.npz files in --out")
    p.set_defaults(func=run_frozen)


def _settings(args: argparse.Namespace) -> Any:
    """The checked settings (every mistake one UserError line, before anything is made)."""
    from md_bench.errors import UserError
    from md_bench.launch.plan import parse_seeds
    from md_bench.study.frozen import LENGTH, FrozenSettings
    from md_bench.study.three_ring import LEVELS

    if args.level not in LEVELS:
        raise UserError(f"unknown --level {args.level!r}; allowed: {', '.join(LEVELS)}")
    seeds = parse_seeds(args.seeds)
    limits = {"--updates": (args.updates, 10), "--gen-steps": (args.gen_steps, 1),
              "--random-episodes": (args.random_episodes, 0), "--expert-episodes": (args.expert_episodes, 0),
              "--episode-steps": (args.episode_steps, 1), "--anchors": (args.anchors, 1)}
    for flag, (value, least) in limits.items():
        if not least <= value <= _MOST:
            raise UserError(f"{flag} must be in {least}..{_MOST}, got {value}")
    episodes = args.random_episodes + args.expert_episodes
    if episodes * (args.episode_steps + 1) < LENGTH:
        raise UserError(f"the replay needs at least {LENGTH} rows for one batch window; "
                        f"{episodes} episodes of {args.episode_steps} steps give "
                        f"{episodes * (args.episode_steps + 1)}")
    return FrozenSettings(args.level, tuple(seeds), args.updates, args.gen_steps, args.random_episodes,
                          args.expert_episodes, args.episode_steps, args.anchors)


def _command(s: Any, out: Path) -> str:
    """The canonical command of these outputs."""
    args = ["md-bench", "study", "frozen", "--level", s.level, "--seeds", ",".join(map(str, s.seeds)) +
            ("," if len(s.seeds) == 1 else ""), "--updates", str(s.updates), "--gen-steps", str(s.gen_steps)]
    from md_bench.study import frozen

    for flag, value, default in (("--random-episodes", s.random_episodes, frozen.RANDOM_EPISODES),
                                 ("--expert-episodes", s.expert_episodes, frozen.EXPERT_EPISODES),
                                 ("--episode-steps", s.episode_steps, frozen.EPISODE_STEPS),
                                 ("--anchors", s.anchors, frozen.ANCHORS)):
        if value != default:
            args += [flag, str(value)]
    return shlex.join([*args, "--out", str(out)])


def run_frozen(args: argparse.Namespace) -> int:
    """Train and measure each seed (saved as it finishes), then write the tables and the figure."""
    import md_envs
    from md_bench.errors import UserError
    from md_bench.paths import check_output_dir
    from md_bench.study.frozen import run_seed
    from md_bench.study.frozen_report import read_seeds, save_seed, write_outputs
    from md_bench.study.three_ring import LEVELS

    settings = _settings(args)
    out = args.out or Path("results/three_ring/frozen") / settings.level
    check_output_dir(out, "--out")
    say = lambda line: print(line, flush=True)  # noqa: E731 - progress lines, off a terminal too
    if not args.analyse_only:
        for seed in settings.seeds:
            start = time.monotonic()
            result = run_seed(settings, seed, say)
            path = save_seed(out, result, time.monotonic() - start)
            say(f"frozen: seed {seed} done in {(time.monotonic() - start) / 60:.1f} min; saved {path}")
    results, wall = read_seeds(out, list(settings.seeds))
    missing = [s for s in settings.seeds if s not in {r.row["seed"] for r in results}]
    if missing:
        raise UserError(f"{out}: no saved results for seed(s) {', '.join(map(str, missing))} "
                        "(run without --analyse-only first)")
    stale = [r.row["seed"] for r in results if (r.row["level"], r.row["updates"], r.row["gen_steps"]) !=
             (settings.level, settings.updates, settings.gen_steps)]
    if stale:
        raise UserError(f"{out}: seed(s) {', '.join(map(str, stale))} were saved with other settings "
                        "(--level, --updates or --gen-steps differ); give those or another --out")
    env = md_envs.make(LEVELS[settings.level].task, obs_type="state")
    geometry = env.unwrapped.geometry
    env.close()
    for path in write_outputs(out, results, geometry, _command(settings, out), wall):
        say(f"  wrote {path}")
    print(next(line for line in (out / "frozen.md").read_text().splitlines() if line.startswith("Psi's")),
          file=sys.stdout)
    return 0
