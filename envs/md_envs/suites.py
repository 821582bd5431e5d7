"""The one place where suites and their tasks are defined.

A *task* is what a run trains on (``walker_walk``, ``three_ring``); a *suite* is a named list of tasks
(``dmc20``, ``three-ring``). Each task maps to a registered Gymnasium id plus the observation types it
offers and its action repeat, so the training loop can count env steps (frames after action repeat).
"""

from __future__ import annotations

from dataclasses import dataclass

from md_envs.errors import UnknownEnvError

__all__ = [
    "DMC20",
    "DMC_PROPRIO_CPU",
    "SUITES",
    "THREE_RING_EPISODE_LENGTH",
    "THREE_RING_LEVELS",
    "TaskSpec",
    "ThreeRingLevel",
    "all_tasks",
    "find_task",
    "suite_tasks",
]

NAMESPACE = "md_envs"

#: Steps of a Three-Ring episode (ThreeRingEnv's default episode_length, and its specs' max_episode_steps).
THREE_RING_EPISODE_LENGTH = 500

#: The 20 DeepMind Control vision tasks of the paper's tables.
DMC20: tuple[str, ...] = (
    "acrobot_swingup",
    "cartpole_balance",
    "cartpole_balance_sparse",
    "cartpole_swingup",
    "cartpole_swingup_sparse",
    "cheetah_run",
    "cup_catch",
    "finger_spin",
    "finger_turn_easy",
    "finger_turn_hard",
    "hopper_hop",
    "hopper_stand",
    "pendulum_swingup",
    "quadruped_run",
    "quadruped_walk",
    "reacher_easy",
    "reacher_hard",
    "walker_run",
    "walker_stand",
    "walker_walk",
)

#: CPU-sized DMC evidence from proprio observations (docs/dmc_proprio_cpu.md): the three tasks that the
#: published DreamerV3 proprio curves learn by 50k env steps far above what trivial policies score there.
DMC_PROPRIO_CPU: tuple[str, ...] = ("cup_catch", "finger_spin", "reacher_easy")


@dataclass(frozen=True)
class TaskSpec:
    """One trainable task: where it is registered and how it is observed."""

    suite: str
    task: str
    gym_id: str
    obs_types: tuple[str, ...]
    action_repeat: int

    @property
    def default_obs(self) -> str:
        """The observation type used when none is asked for (the first listed)."""
        return self.obs_types[0]


@dataclass(frozen=True)
class ThreeRingLevel:
    """A Three-Ring difficulty level: ``ThreeRingEnv`` arguments under a task name and two registered ids.

    Calibrated so that uniformly random actions reach ring 2 in about ``ring2_rate`` of 500-step episodes
    (docs/three_ring.md, "Difficulty levels", measured by ``benchmarks/bench_three_ring.py --check``).
    """

    name: str  # easy | medium | hard
    task: str  # the suite task (three_ring_easy, ...)
    pixels_id: str  # the Gymnasium id with pixel observations (also takes obs_type="state")
    state_id: str  # the Gymnasium id with state observations
    kwargs: tuple[tuple[str, object], ...]  # ThreeRingEnv keyword arguments (empty: the defaults)
    ring2_rate: float  # measured share of random-action episodes that reach ring 2
    ring3_rate: float  # ... and ring 3

    def env_kwargs(self) -> dict[str, object]:
        """The ``ThreeRingEnv`` keyword arguments of this level."""
        return dict(self.kwargs)


#: The difficulty levels of the Three-Ring case study, easiest first; ``hard`` is the default env.
#: Rates: 5,000 episodes (seeds 0..4999) of uniform random actions from uniform start angles, measured by
#: ``benchmarks/bench_three_ring.py --check --episodes 5000`` (docs/three_ring.md, "Difficulty levels").
THREE_RING_LEVELS: dict[str, ThreeRingLevel] = {
    level.name: level
    for level in (
        ThreeRingLevel(
            "easy", "three_ring_easy", f"{NAMESPACE}/ThreeRing-Easy-v0",
            f"{NAMESPACE}/ThreeRingState-Easy-v0",
            (("attractor_stiffness", 1.0), ("gateway_width", 0.48), ("gateway_angles_deg", (22.5, 22.5))),
            ring2_rate=461 / 5000, ring3_rate=36 / 5000,
        ),
        ThreeRingLevel(
            "medium", "three_ring_medium", f"{NAMESPACE}/ThreeRing-Medium-v0",
            f"{NAMESPACE}/ThreeRingState-Medium-v0",
            (("attractor_stiffness", 2.0), ("gateway_angles_deg", (22.5, 22.5))),
            ring2_rate=95 / 5000, ring3_rate=3 / 5000,
        ),
        ThreeRingLevel(
            "hard", "three_ring", f"{NAMESPACE}/ThreeRing-v0", f"{NAMESPACE}/ThreeRingState-v0", (),
            ring2_rate=0 / 5000, ring3_rate=0 / 5000,
        ),
    )
}


def _dmc_spec(task: str) -> TaskSpec:
    return TaskSpec("dmc20", task, f"{NAMESPACE}/dmc-{task}-v0", ("pixels", "proprio"), 2)


SUITES: dict[str, tuple[TaskSpec, ...]] = {
    "dmc20": tuple(_dmc_spec(t) for t in DMC20),
    "three-ring": (
        TaskSpec("three-ring", "three_ring", f"{NAMESPACE}/ThreeRing-v0", ("pixels", "state"), 1),
        TaskSpec(
            "three-ring", "three_ring_sparse", f"{NAMESPACE}/ThreeRingSparse-v0", ("pixels", "state"), 1
        ),
        *(
            TaskSpec("three-ring", level.task, level.pixels_id, ("pixels", "state"), 1)
            for level in THREE_RING_LEVELS.values()
            if level.kwargs
        ),
    ),
    # Probe tasks with known optimal returns, for learning tests (see md_envs.probes).
    "probes": (TaskSpec("probes", "sign_match", f"{NAMESPACE}/SignMatch-v0", ("state",), 1),),
    # DMC20 tasks again, from proprio only, at the DMC protocol's action repeat 2; find_task still resolves
    # their names to dmc20 (the first suite listing them), so their run directories stay under dmc20/.
    "dmc-proprio-cpu": tuple(
        TaskSpec("dmc-proprio-cpu", t, f"{NAMESPACE}/dmc-{t}-v0", ("proprio",), 2) for t in DMC_PROPRIO_CPU
    ),
}


def all_tasks() -> tuple[TaskSpec, ...]:
    """Every task of every suite, in suite order."""
    return tuple(spec for specs in SUITES.values() for spec in specs)


def suite_tasks(suite: str) -> tuple[TaskSpec, ...]:
    """The tasks of one suite; an unknown suite raises UnknownEnvError."""
    if suite not in SUITES:
        raise UnknownEnvError("suite", suite, SUITES)
    return SUITES[suite]


def find_task(name: str) -> TaskSpec:
    """Resolve a task name (``walker_walk``, ``dmc_walker_walk``, ``dmc20/walker_walk``) or its id."""
    for spec in all_tasks():
        if name in (spec.task, spec.gym_id, f"{spec.suite}/{spec.task}") or (
            spec.suite == "dmc20" and name == f"dmc_{spec.task}"
        ):
            return spec
    raise UnknownEnvError("env", name, [s.task for s in all_tasks()] + ["any registered Gymnasium id"])
