"""The Three-Ring case study's budgets: what each sweep trains, for how long, with which observations.

The paper (Sec. "Visualizing ACI: The Three-Ring Manifold Case Study") gives no budget, observation size or
train ratio for the case study; each budget below is one documented choice, and ``--set`` overrides any of
its run settings. ``cpu`` was sized from a measured DreamerV3 ``tiny`` update on the state observation
(docs/study.md, "Sizing the cpu budget").
"""

from __future__ import annotations

from dataclasses import dataclass

from md_bench.errors import UserError
from md_envs.suites import THREE_RING_LEVELS, ThreeRingLevel

__all__ = [
    "ALGO_NAMES",
    "BUDGETS",
    "DEFAULT_ALGOS",
    "DEFAULT_DIFFICULTY",
    "LEVELS",
    "REFERENCE_ALGO",
    "TASK",
    "StudyBudget",
    "get_budget",
    "parse_difficulty",
]

#: The suite task of the default level, ``hard`` (dense rewards 0.1 / 0.4 / 1.0 per step by ring).
TASK = "three_ring"
#: The difficulty levels, easiest first: each trains on its own task (``three_ring_easy``, ...; the env's
#: stiffness and gateways differ, docs/three_ring.md "Difficulty levels"); ``hard`` is ``three_ring``.
LEVELS: dict[str, ThreeRingLevel] = THREE_RING_LEVELS
#: Levels trained when ``--difficulty`` is not given.
DEFAULT_DIFFICULTY = ("hard",)
#: Algorithms of the study by default; ``--algos`` replaces the list.
DEFAULT_ALGOS = ("md", "dreamerv3")
#: How tables and figures name the study's algorithms (other algos appear under their id).
ALGO_NAMES = {"md": "Mind Dreamer", "dreamerv3": "DreamerV3"}
#: The baseline of the speed-up ratios: each other algo's ratio is this algo's hitting time over its own.
REFERENCE_ALGO = "dreamerv3"


@dataclass(frozen=True)
class StudyBudget:
    """One budget of the study: the runs' preset, observation and run settings, and the sweep's shape."""

    name: str
    description: str  # one line, printed under the tables
    preset: str  # agent and run preset (md_bench.training.config.PRESETS)
    obs: str  # Three-Ring observation: state (x, y, vx, vy) or pixels (64 x 64 top view)
    steps: int  # env steps per run (action repeat 1: env steps = policy steps)
    seeds: int  # seeds per algo unless --seeds says otherwise
    run_settings: tuple[str, ...]  # overrides on top of the preset (replay.*, run.*)
    jobs: int | None  # runs at a time on one machine (None: the launcher's default, one per GPU or core)
    snapshots: int = 4  # training snapshots of imagination starts in starts.png

    def overrides(self) -> list[str]:
        """The ``key=value`` overrides every run of this budget is resolved with."""
        return [f"env.obs={self.obs}", f"run.steps={self.steps}", *self.run_settings]


_QUIET = ("run.progress=false", "run.tensorboard=false")
BUDGETS: dict[str, StudyBudget] = {
    budget.name: budget
    for budget in (
        StudyBudget(
            name="smoke",
            description="seconds per run: 1,000 env steps of state observations, 175 updates (tests only)",
            preset="tiny",
            obs="state",
            steps=1_000,
            seeds=2,
            run_settings=(
                "run.device=cpu", "replay.batch_size=4", "replay.batch_length=16", "run.prefill=300",
                "run.train_ratio=16", "run.eval_every=1000", "run.eval_episodes=1",
                "run.checkpoint_every=1000", "run.log_every=25", "run.starts_every=50", *_QUIET,
            ),
            jobs=2,
        ),
        StudyBudget(
            name="cpu",
            description="about 15 min per run on a shared core: 15,000 env steps (30 episodes) of state "
            "observations, tiny preset, batch 8 x 32, train ratio 40 (2,187 updates)",
            preset="tiny",
            obs="state",
            steps=15_000,
            seeds=5,
            run_settings=(
                "run.device=cpu", "replay.batch_size=8", "replay.batch_length=32", "run.prefill=1000",
                "run.train_ratio=40", "run.eval_every=5000", "run.eval_episodes=2",
                "run.checkpoint_every=5000", "run.log_every=50", "run.starts_every=250", *_QUIET,
            ),
            jobs=2,
        ),
        StudyBudget(
            name="mech",
            description="the mechanism experiment (issue 25; preset three-ring-mech, docs/study.md): 30,000 "
            "env steps (60 episodes) of state observations, tiny networks, batch 16 x 32, train ratio 128 "
            "(7,250 updates), the dmc-proprio-cpu learning rates, the mode policy evaluated every 1,000 env "
            "steps from 8 fixed start angles",
            preset="three-ring-mech",
            obs="state",
            steps=30_000,
            seeds=10,
            run_settings=("run.starts_every=500",),
            jobs=2,
        ),
        StudyBudget(
            name="full",
            description="paper-like, for GPUs: 200,000 env steps (400 episodes) of 64 x 64 pixels, paper "
            "preset, batch 16 x 64, train ratio 512",
            preset="paper",
            obs="pixels",
            steps=200_000,
            seeds=5,
            run_settings=(
                "run.prefill=2500", "run.eval_every=10000", "run.eval_episodes=5",
                "run.checkpoint_every=20000", "run.starts_every=5000", "run.progress=false",
            ),
            jobs=None,
        ),
    )
}


def get_budget(name: str) -> StudyBudget:
    """The budget called ``name``; UserError naming the budgets otherwise."""
    if name not in BUDGETS:
        raise UserError(f"unknown budget {name!r}; allowed: {', '.join(BUDGETS)}")
    return BUDGETS[name]


def parse_difficulty(text: str | None) -> list[str]:
    """``easy,medium`` as levels in easy-to-hard order; UserError naming the levels otherwise."""
    names = [name.strip() for name in (text or "").split(",") if name.strip()]
    unknown = [name for name in names if name not in LEVELS]
    if unknown or not names:
        raise UserError(f"--difficulty takes a comma list of levels from {', '.join(LEVELS)}, got {text!r}")
    return [name for name in LEVELS if name in names]
