"""The run-level config: which env, how much replay, how long to train, how often to evaluate and save.

The agent's own config (network sizes, learning rates) is its ``ConfigClass``; ``ExperimentConfig`` holds
both, and is what ``md-bench run`` saves as ``run.json["config"]``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from md_bench.config import from_dict, to_dict
from md_bench.errors import UserError
from md_bench.training.cpu_presets import CPU_PRESETS, SUITE_PRESETS

__all__ = [
    "PRESETS",
    "EnvConfig",
    "ExperimentConfig",
    "ReplayConfig",
    "RunConfig",
    "describe_protocol",
    "make_config",
    "reference_preset",
    "resolve_config",
    "suite_preset",
]

#: Agent size presets, then the CPU-sized run presets of md_bench.training.cpu_presets (built on one of them).
PRESETS = ("tiny", "small", "dmc", "paper", *CPU_PRESETS)


@dataclass(frozen=True)
class EnvConfig:
    """The environment a run trains and evaluates on."""

    task: str = "three_ring"  # suite task name (walker_walk, three_ring, ...) or a registered Gymnasium id
    obs: str = ""  # observation type: pixels | proprio (DMC) | state (Three-Ring); '' = the task's default
    num_envs: int = 1  # environments stepped in lockstep by one policy call (V3-23 DMC used 4)
    eval_seed_offset: int = 10_000  # evaluation envs are seeded from seed + this offset
    #: Three-Ring: fixed start angles [deg] of the evaluation episodes (episode k starts at angle k mod n;
    #: one evaluation of n episodes sees every start once); () = the env's random starts. Its episodes'
    #: ring figures go to eval_episodes.jsonl (the study's reliable reach, docs/study.md).
    eval_angles: tuple[float, ...] = ()


@dataclass(frozen=True)
class ReplayConfig:
    """Uniform replay over fixed-length windows (DreamerV3)."""

    capacity: int = 1_000_000  # policy steps kept (oldest dropped first)
    batch_size: int = 16
    batch_length: int = 64
    store: str = "memory"  # memory: RAM arrays + chunk files | disk: memory-mapped files in replay/


@dataclass(frozen=True)
class RunConfig:
    """Budget, schedule and bookkeeping; ``steps`` and ``*_every`` count env steps (frames after repeat)."""

    steps: int = (
        1_000_000  # budget in env steps (frames after action repeat; 1M = 500k policy steps at repeat 2)
    )
    seed: int = 0
    device: str = "auto"  # auto | cpu | cuda | cuda:N
    train_ratio: float = 512.0  # replayed steps per policy step: updates per policy step = ratio / (B * T)
    prefill: int = 1024  # policy steps of uniformly random actions before the first update (V3-23)
    pretrain: int = 0  # updates made once when the prefill ends, before the agent acts (V2 DMC: 100)
    eval_every: int = 10_000  # env steps between evaluations with the mode policy
    eval_episodes: int = 10
    checkpoint_every: int = 50_000  # env steps between checkpoints (one is also written at the end)
    log_every: int = 100  # updates between metrics.jsonl rows
    starts_every: int = 0  # updates between snapshots of decoded imagination starts (starts/*.npz); 0 = off
    starts_sample: int = 256  # imagination starts per snapshot
    tensorboard: bool = True
    progress: bool = True  # a bar on a terminal (stderr); off one, a line every 5% or minute either way
    video_every: int = 0  # evaluations between videos of the first evaluation episode (videos/); 0 = off
    video_format: str = "gif"  # gif (Pillow) | mp4 (needs imageio-ffmpeg)
    openloop_every: int = 0  # evaluations between world-model open-loop videos (pixel envs); 0 = off
    openloop_context: int = 5  # observed frames before the open-loop prediction starts
    openloop_horizon: int = 45  # imagined frames after the context (the true actions are fed)
    openloop_samples: int = 4  # replay windows side by side in one open-loop video
    deterministic: bool = False  # torch.use_deterministic_algorithms on CUDA (slower); CPU is already
    wandb: bool = False  # also log to Weights & Biases (needs wandb); the W&B run id is kept in the run dir
    wandb_project: str = "md-bench"
    wandb_entity: str = ""  # W&B entity (team); '' = your default entity


@dataclass(frozen=True)
class ExperimentConfig:
    """Everything a run depends on; saved with the run and compared on resume."""

    algo: str = "md"
    preset: str = "tiny"
    env: EnvConfig = field(default_factory=EnvConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    run: RunConfig = field(default_factory=RunConfig)
    agent: Any = None

    def validate(self) -> None:
        """Check invariants once, when the config is built, not deep inside training."""
        checks = [
            (self.run.steps > 0, "run.steps must be positive"),
            (0 <= self.run.seed < 2**32, f"run.seed (--seed) must be in 0..2**32-1, got {self.run.seed}"),
            (self.env.eval_seed_offset >= 0, "env.eval_seed_offset must be >= 0"),
            (
                self.run.starts_every >= 0 and self.run.starts_sample >= 1,
                "run.starts_every must be >= 0 (0 = off) and run.starts_sample >= 1",
            ),
            (self.run.train_ratio >= 0, "run.train_ratio must be >= 0"),
            (self.run.prefill >= 1, "run.prefill must be >= 1 (the first update needs data)"),
            (self.run.pretrain >= 0, "run.pretrain must be >= 0"),
            (
                self.run.eval_every > 0 and self.run.checkpoint_every > 0,
                "run.eval_every and run.checkpoint_every must be positive",
            ),
            (self.run.eval_episodes >= 0, "run.eval_episodes must be >= 0"),
            (self.run.log_every > 0, "run.log_every must be positive"),
            (self.env.num_envs >= 1, "env.num_envs must be >= 1"),
            (
                self.replay.batch_size >= 1 and self.replay.batch_length >= 2,
                "replay.batch_size >= 1 and replay.batch_length >= 2",
            ),
            (
                self.replay.capacity // max(1, self.env.num_envs) >= self.replay.batch_length,
                "replay.capacity must hold at least one batch_length window per env (env.num_envs)",
            ),
            (
                self.replay.store in ("memory", "disk"),
                f"unknown replay.store {self.replay.store!r}; allowed: memory, disk",
            ),
            (
                self.run.video_every >= 0 and self.run.openloop_every >= 0,
                "run.video_every and run.openloop_every must be >= 0 (0 = off)",
            ),
            (
                self.run.video_format in ("gif", "mp4"),
                f"unknown run.video_format {self.run.video_format!r}; allowed: gif, mp4",
            ),
            (
                min(self.run.openloop_context, self.run.openloop_horizon, self.run.openloop_samples) >= 1,
                "run.openloop_context, run.openloop_horizon and run.openloop_samples must be >= 1",
            ),
        ]
        for ok, message in checks:
            if not ok:
                raise UserError(message)
        if self.run.video_format == "mp4" and self.run.video_every:
            from md_bench.training.video import check_format

            check_format("mp4")
        if self.run.wandb:
            from md_bench.training.wandb_logger import require_login

            require_login()
        _check_obs(self.env)
        if hasattr(self.agent, "validate"):
            self.agent.validate()
        device = self.run.device
        if not (device in ("auto", "cpu", "cuda") or device.startswith("cuda:")):
            raise UserError(f"unknown device {device!r}; allowed: auto, cpu, cuda, cuda:N")

    def to_dict(self) -> dict[str, Any]:
        """Plain data for run.json."""
        return to_dict(self)

    def with_resolved_precision(self, saved: dict[str, Any] | None = None) -> ExperimentConfig:
        """A copy with ``agent.precision: auto`` replaced by what it means on ``run.device``.

        A run saves (and a resume compares) the resolved value, so run.json says which precision ran. With
        ``saved`` (the config a run directory recorded), ``auto`` means the precision that run started with,
        so a run resumes in its own precision on any machine (a bf16 GPU run on a CPU, an fp32 run saved
        before ``auto`` existed on a GPU); an explicit fp32/bf16 is never replaced.
        """
        if getattr(self.agent, "precision", None) != "auto":
            return self
        from md_bench.nn.precision import COMPUTE_PRECISIONS, resolve_precision

        before = ((saved or {}).get("agent") or {}).get("precision")
        if before in COMPUTE_PRECISIONS:
            precision = before
        else:
            precision = resolve_precision("auto", self.run.device)
        return dataclasses.replace(self, agent=dataclasses.replace(self.agent, precision=precision))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ExperimentConfig:
        """Rebuild from run.json data; the agent section is typed by ``algo``."""
        data = dict(data)
        agent_data = data.pop("agent", None) or {}
        from md_bench import agents

        base = from_dict(cls, data)
        _, config_cls = agents.get(base.algo)
        return dataclasses.replace(base, agent=from_dict(config_cls, agent_data, prefix="agent."))


_RUN_PRESETS: dict[str, dict[str, Any]] = {
    # CPU tests and smoke runs: small batches, frequent evaluation, one eval episode.
    "tiny": dict(
        replay=ReplayConfig(capacity=100_000, batch_size=8, batch_length=32),
        run=RunConfig(
            steps=20_000,
            train_ratio=128.0,
            prefill=256,
            eval_every=2_000,
            eval_episodes=1,
            checkpoint_every=5_000,
            log_every=20,
        ),
    ),
    # DreamerV3 "small" (the V3-23 DMC default size) with the paper's schedule.
    "small": dict(replay=ReplayConfig(), run=RunConfig()),
    # DreamerV3's DMC configuration (V3-23 dmc_vision); the run values come from the algo's SCHEDULE.
    "dmc": dict(replay=ReplayConfig(), run=RunConfig()),
    # The paper's hyperparameter table (Appendix E): batch 16 x 64, train ratio 512, 1M env steps.
    "paper": dict(replay=ReplayConfig(), run=RunConfig()),
}


def _check_obs(env: EnvConfig) -> None:
    import md_envs

    try:
        spec = md_envs.find_task(env.task)
    except md_envs.UnknownEnvError:
        return  # a raw Gymnasium id: its own constructor checks its options
    if env.obs and env.obs not in spec.obs_types:
        raise UserError(
            f"unknown observation type {env.obs!r} for {spec.task}; allowed: {', '.join(spec.obs_types)}"
        )


def _check_env_name(task: str) -> None:
    import gymnasium

    import md_envs

    try:
        md_envs.find_task(task)
    except md_envs.UnknownEnvError as error:
        if task not in gymnasium.registry:
            raise UserError(str(error)) from None


def reference_preset(algo: str) -> str:
    """The preset of ``algo``'s own reference configuration (its config class's ``REFERENCE_PRESET``)."""
    from md_bench import agents

    _, config_cls = agents.get(algo)
    return str(getattr(config_cls, "REFERENCE_PRESET", "paper"))


def make_config(algo: str, preset: str, task: str) -> ExperimentConfig:
    """The preset's full config for ``algo`` on ``task`` (before command-line overrides).

    Every preset but ``tiny`` (the CPU smoke schedule, one for all algos) then takes the algo's own run
    schedule, its config class's ``SCHEDULE`` overrides (batch, train ratio, prefill, pretraining updates),
    so DreamerV2 trains on V2's schedule and DreamerV3 on V3's; ``--set`` overrides still come after. A
    CPU preset (``dmc-proprio-cpu``, md_bench.training.cpu_presets) takes its agent size preset's networks
    and sets its own observation, schedule and learning rates instead, for the algos it was sized for.
    """
    if preset not in _RUN_PRESETS and preset not in CPU_PRESETS:
        raise UserError(f"unknown preset {preset!r}; allowed: {', '.join(PRESETS)}")
    from md_bench import agents
    from md_bench.config import apply_overrides

    _, config_cls = agents.get(algo)
    _check_env_name(task)
    cpu = CPU_PRESETS.get(preset)
    size = cpu.agent_preset if cpu else preset  # the agent size preset and its run/replay defaults
    parts = _RUN_PRESETS[size]
    cfg = ExperimentConfig(
        algo=algo,
        preset=preset,
        env=EnvConfig(task=task),
        replay=parts["replay"],
        run=parts["run"],
        agent=config_cls.preset(size),
    )
    if cpu is not None:  # docs/dmc_proprio_cpu.md: its schedule for the algos it was sized for; for any
        # other algo the suite's budget and evaluation with the algo's own reference schedule
        own = None if _cpu_preset_sized_for(config_cls) else tuple(getattr(config_cls, "SCHEDULE", ()))
        cfg = apply_overrides(cfg, cpu.overrides(has_md=hasattr(cfg.agent, "md"), own_schedule=own))
    elif preset != "tiny":
        cfg = apply_overrides(cfg, getattr(config_cls, "SCHEDULE", ()))
    cfg.validate()
    return cfg


def _cpu_preset_sized_for(config_cls: type) -> bool:
    """A CPU preset's schedule and rates were sized for DreamerV3, Mind Dreamer and their variants/arms."""
    from md_bench.agents.dreamerv3 import DreamerV3Config
    from md_bench.agents.mind_dreamer import MindDreamerConfig
    from md_bench.agents.oracle_starts import DreamerV3StartsConfig

    return config_cls is DreamerV3Config or issubclass(config_cls, (MindDreamerConfig, DreamerV3StartsConfig))


def suite_preset(suite: str | None) -> str | None:
    """The run preset a sweep over ``suite`` uses when no --preset is given (None: the usual default)."""
    return SUITE_PRESETS.get(suite or "")


def describe_protocol(cfg: ExperimentConfig) -> str:
    """One line: the preset and the run schedule a run trains on (printed by the sweep's --dry-run)."""
    replay, run = cfg.replay, cfg.run
    per_step = run.train_ratio / (replay.batch_size * replay.batch_length)
    every = f", one every {1 / per_step:g} policy steps" if 0 < per_step < 1 else ""
    cpu = CPU_PRESETS.get(cfg.preset)
    if cpu is not None:
        note = cpu.note if _cpu_preset_sized_for(type(cfg.agent)) else cpu.own_note
    else:
        note = getattr(type(cfg.agent), "PRESET_NOTES", {}).get(cfg.preset)
    preset = f"{cfg.preset} = {note}" if note else cfg.preset
    return (f"preset {preset}; batch {replay.batch_size} x {replay.batch_length}, train ratio "
            f"{run.train_ratio:g} = {per_step:g} updates per policy step{every}; prefill {run.prefill} "
            f"policy steps, {run.pretrain} pretraining updates; {run.steps} env steps")


def resolve_config(
    algo: str, preset: str, task: str, overrides: list[str] | tuple[str, ...] = ()
) -> ExperimentConfig:
    """The config a run uses: the preset's, then ``key=value`` overrides in order (what a run saves)."""
    from md_bench.config import apply_overrides

    return apply_overrides(make_config(algo, preset, task), overrides)
