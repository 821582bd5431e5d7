"""Run presets sized by measurement for a suite on a 2-core CPU (``--preset dmc-proprio-cpu``).

Unlike ``tiny`` / ``small`` / ``dmc`` / ``paper``, such a preset is not an agent size of its own: it takes
an agent size preset (``tiny``), sets the observation, the run schedule and the learning rates for every
algo it admits, and is the preset a sweep over its suite uses when ``--preset`` is not given. Each value
and its reason, and every departure from DreamerV3's setting, are in docs/dmc_proprio_cpu.md.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["CPU_PRESETS", "MECH_EVAL_ANGLES", "SUITE_PRESETS", "THREE_RING_MECH", "CpuPreset"]


@dataclass(frozen=True)
class CpuPreset:
    """A named run preset: an agent size preset plus settings, for the algos listed."""

    name: str
    suite: str  # the suite it was sized for (a sweep over it uses this preset by default)
    agent_preset: str  # the agent size preset it builds on (MD's extra networks scale with it)
    obs: str  # the observation type of its runs
    #: The budget, evaluation, checkpoint and log settings of every run of the preset, whatever the algo.
    run_settings: tuple[str, ...]
    #: The schedule (batch, train ratio, prefill, pretraining) and learning rates of the algos it was sized
    #: for; any other algo keeps its own reference schedule (its config class's ``SCHEDULE``) and learning
    #: rates instead: a baseline joins the suite at its own protocol, on the same networks and budget.
    settings: tuple[str, ...]
    md_settings: tuple[str, ...]  # ... and for Mind Dreamer's ``agent.md`` block (md and its variants)
    note: str  # one line for the sweep's --dry-run
    own_note: str  # the --dry-run line of an algo at its own schedule

    def overrides(self, has_md: bool, own_schedule: tuple[str, ...] | None = None) -> list[str]:
        """The overrides of a run of this preset, in order (``has_md``: the agent has an ``md`` block).

        ``own_schedule``: the algo is not one the preset was sized for; it keeps that schedule and its own
        learning rates and takes only ``run_settings`` from the preset.
        """
        schedule = own_schedule
        if schedule is None:
            schedule = (*self.settings, *(self.md_settings if has_md else ()))
        return [f"env.obs={self.obs}", *self.run_settings, *schedule]


#: DreamerV3's V3-23 learning rates (1e-4 world model, 3e-5 actor and critic) raised 6x and 6.7x for the
#: 8x narrower ``tiny`` networks; MD's generator follows the world model, its relay functions, U and the
#: epistemic head the critic (their defaults equal those two).
_WM_LR, _AC_LR = "6e-4", "2e-4"

DMC_PROPRIO_CPU = CpuPreset(
    name="dmc-proprio-cpu",
    suite="dmc-proprio-cpu",
    agent_preset="tiny",
    obs="proprio",
    run_settings=(
        "replay.capacity=1000000",
        "run.steps=50000",
        "run.eval_every=5000",
        "run.eval_episodes=5",
        "run.checkpoint_every=10000",
        "run.log_every=100",
        "run.progress=false",
        "run.tensorboard=false",
    ),
    settings=(
        "replay.batch_size=16",
        "replay.batch_length=32",
        "run.train_ratio=128",
        "run.prefill=1024",
        "run.pretrain=0",
        f"agent.world_model.optim.lr={_WM_LR}",
        f"agent.actor_critic.actor_optim.lr={_AC_LR}",
        f"agent.actor_critic.critic_optim.lr={_AC_LR}",
    ),
    md_settings=(
        f"agent.md.generator.optim.lr={_WM_LR}",
        f"agent.md.relay_optim.lr={_AC_LR}",
        f"agent.md.critic_optim.lr={_AC_LR}",
    ),
    note="CPU-sized DMC proprio (docs/dmc_proprio_cpu.md): tiny networks, learning rates 6x (world model) / "
    "6.7x (actor, critic) V3-23's, train ratio 1/4 of its 512",
    own_note="CPU-sized DMC proprio (docs/dmc_proprio_cpu.md), this algo at its own reference schedule and "
    "learning rates on tiny networks (not yet run: no measured time or learning)",
)

#: Evaluation starts [deg] of three-ring-mech: 8 angles, none on a gateway (22.5 / 202.5) or an axis.
MECH_EVAL_ANGLES = (10.0, 55.0, 100.0, 145.0, 190.0, 235.0, 280.0, 325.0)

THREE_RING_MECH = CpuPreset(
    name="three-ring-mech",
    suite="three-ring-mech",
    agent_preset="tiny",
    obs="state",
    run_settings=(
        "run.device=cpu",
        "run.steps=30000",
        "run.eval_every=1000",
        "run.eval_episodes=8",
        f"env.eval_angles={','.join(f'{a:g}' for a in MECH_EVAL_ANGLES)}",
        "run.checkpoint_every=5000",
        "run.log_every=100",
        "run.progress=false",
        "run.tensorboard=false",
    ),
    # dmc-proprio-cpu's schedule and rates, with a prefill of two whole 500-step episodes: the post-prefill
    # clock of first hits then starts on an episode boundary (md_bench/study/reach.py)
    settings=(*(item for item in DMC_PROPRIO_CPU.settings if not item.startswith("run.prefill=")),
              "run.prefill=1000"),
    md_settings=DMC_PROPRIO_CPU.md_settings,
    note="Three-Ring mechanism experiment (docs/study.md, issue 25): state obs, tiny networks, the "
    "dmc-proprio-cpu schedule and learning rates, prefill 1000 (2 episodes), fixed-start evaluations "
    "every 1k",
    own_note="Three-Ring mechanism experiment, this algo at its own reference schedule and learning rates on "
    "tiny networks (not sized for it)",
)

CPU_PRESETS: dict[str, CpuPreset] = {p.name: p for p in (DMC_PROPRIO_CPU, THREE_RING_MECH)}

#: The preset a sweep over a suite uses when no --preset is given.
SUITE_PRESETS: dict[str, str] = {preset.suite: preset.name for preset in CPU_PRESETS.values()}
