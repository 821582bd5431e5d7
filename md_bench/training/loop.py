"""One training run: act, store, update at the train ratio, evaluate, log and checkpoint; resume exactly.

Step units: ``env_steps`` counts env frames after action repeat (the paper's and DreamerV3's x-axis);
``policy_steps`` counts policy decisions that stepped an env. Updates are owed as
``floor((policy_steps - prefill) * train_ratio / (B * T))``, a function of the counters alone, so the
number of updates is exact across resumes.
"""

from __future__ import annotations

import math
import os
import platform
import random
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import torch

import md_envs
from md_bench import agents
from md_bench.errors import UserError
from md_bench.provenance import code_version, resume_entry
from md_bench.training.checkpoint import find_resumable, promote_old, save_checkpoint
from md_bench.training.config import ExperimentConfig
from md_bench.training.env_pool import EnvPool, env_seeds
from md_bench.training.evaluate import eval_seed, evaluate_episodes, to_tensor
from md_bench.training.guard_notes import guard_notes_of_file
from md_bench.training.openloop import openloop_frames
from md_bench.training.progress import Progress, note
from md_bench.training.replay import Replay
from md_bench.training.run_dir import (
    RESUMABLE_KEYS,
    RunDir,
    check_same_config,
    curves,
    default_run_dir,
    save_npz_atomic,
    suite_and_task,
)
from md_bench.training.video import log_video, write_video

__all__ = [
    "RESUMABLE_KEYS",
    "Interrupted",
    "RunFailed",
    "RunResult",
    "check_same_config",
    "default_run_dir",
    "preflight",
    "resolve_device",
    "train",
]


class RunFailed(Exception):
    """The run stopped on an error it recorded in run.json (e.g. a non-finite loss)."""


@dataclass
class RunResult:
    """How ``train`` ended."""

    path: Path
    status: str  # done | running (stopped by a signal, resumable)
    env_steps: int
    last_eval: float | None = None
    resumed_from: int | None = None
    message: str = ""
    guard_notes: list[str] = field(default_factory=list)  # guards out of range at the end (guard_notes.py)


@dataclass
class _Counters:
    env_steps: int = 0
    policy_steps: int = 0
    updates: int = 0
    episodes: int = 0
    next_eval: int = 0
    next_checkpoint: int = 0
    resumes: int = 0
    last_eval: float | None = None
    last_eval_step: int = -1
    evaluations: int = 0  # evaluations done (videos every run.video_every of them)
    extra: dict[str, Any] = field(default_factory=dict)


def resolve_device(name: str) -> torch.device:
    """``auto`` means CUDA when visible, else CPU; asking for CUDA without one is a user error."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise UserError(f"device {name!r} asked for, but torch sees no CUDA device; use --device cpu or auto")
    return torch.device(name)


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for package in ("md-bench", "torch", "numpy", "gymnasium", "shimmy", "dm-control", "mujoco", "pymunk"):
        try:
            out[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            out[package] = "not installed"
    return out


class Interrupted(KeyboardInterrupt):
    """A stop signal the run could not act on by checkpointing (``signal``: its name)."""

    def __init__(self, name: str):
        super().__init__(name)
        self.signal = name


class _StopFlag:
    """SIGTERM, SIGUSR1 and a first Ctrl-C ask the loop to checkpoint and stop between steps.

    A signal held while the process started (``md_bench.launch.interrupts.StartupSignals``, found as the
    handler this one replaces) counts as received. A second Ctrl-C raises KeyboardInterrupt and sets
    ``forced``, so whatever error that causes inside a half-written checkpoint reads as the interrupt.
    """

    def __init__(self) -> None:
        self.signal: str | None = None
        self.forced = False
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> _StopFlag:
        signals = [signal.SIGTERM, signal.SIGINT] + ([signal.SIGUSR1] if hasattr(signal, "SIGUSR1") else [])
        for sig in signals:
            try:
                self._previous[sig] = signal.signal(sig, self._handle)
            except ValueError:  # not in the main thread: no handlers
                continue
            held = getattr(self._previous[sig], "pending", None)
            if held and self.signal is None:
                self.signal = signal.Signals(held[0]).name
            if held:
                held.clear()
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signal is not None and signum == signal.SIGINT:
            self.forced = True
            raise KeyboardInterrupt
        self.signal = signal.Signals(signum).name
        note(f"md-bench: {self.signal}: stopping after this update, writing a checkpoint")  # at once

    def __exit__(self, *exc: Any) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


class _Trainer:
    def __init__(self, cfg: ExperimentConfig, run: RunDir, say: Callable[[str], Any]):
        self.cfg, self.run, self.say = cfg, run, say
        self.device = resolve_device(cfg.run.device)
        self.counters = _Counters(next_eval=cfg.run.eval_every, next_checkpoint=cfg.run.checkpoint_every)
        seed = cfg.run.seed
        if cfg.run.deterministic:
            _deterministic_algorithms()
        random.seed(seed)
        np.random.seed(seed % 2**32)
        torch.manual_seed(seed)  # seeds every CUDA device too
        self.make_env = lambda: md_envs.make(cfg.env.task, obs_type=cfg.env.obs or None)
        probe = self.make_env()
        self.obs_space, self.act_space = probe.observation_space, probe.action_space
        self.action_repeat = md_envs.action_repeat(probe)
        self.eval_env = make_eval_env(cfg, probe, video=cfg.run.video_every > 0)
        self.fps = float(self.eval_env.metadata.get("render_fps") or 30)
        agent_cls, _ = agents.get(cfg.algo)
        self.agent = agent_cls(cfg.agent, self.obs_space, self.act_space, self.device)
        self.replay = Replay(
            cfg.replay.capacity,
            cfg.env.num_envs,
            self.obs_space.shape,
            self.obs_space.dtype,
            self.act_space.shape,
            self.act_space.dtype,
            seed=seed,
            store=cfg.replay.store,
            directory=run.replay,
            slack=self.replay_slack(),
        )
        if hasattr(self.agent, "bind_env"):  # agents that read the env itself (the oracle arms' geometry)
            self.agent.bind_env(probe)
        favour = getattr(self.agent, "replay_favour", None)  # the oracle arms' gateway windows
        if favour is not None:
            self.replay.favour(*favour)
        self.act_space.seed(seed)
        self.metric_sums: dict[str, list[torch.Tensor]] = {}
        self.meta: dict[str, Any] = {}
        self.previous_counts = np.zeros(cfg.env.num_envs, np.int64)  # replay counts checkpoint.old needs

    def replay_slack(self) -> int:
        """Rows one stream can receive between two checkpoints (the disk store keeps that many spare).

        One row per policy step, plus a reset row after each episode end (at most one per step).
        """
        cfg = self.cfg
        steps = -(-cfg.run.checkpoint_every // (self.action_repeat * cfg.env.num_envs)) + 1
        return 2 * steps + 1

    # --- state ------------------------------------------------------------------------------------------

    def _rng_state(self) -> dict[str, Any]:
        """Every RNG state as tensors, tuples, lists and ints (what ``weights_only=True`` loads)."""
        name, key, pos, has_gauss, gauss = np.random.get_state()
        return {
            "python": random.getstate(),
            "numpy": {"name": str(name), "key": torch.from_numpy(key.astype(np.int64)), "pos": int(pos),
                      "has_gauss": int(has_gauss), "gauss": float(gauss)},
            "torch": torch.get_rng_state(),
            "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
            "action_space": _plain(self.act_space.np_random.bit_generator.state),
        }

    def _set_rng_state(self, rng: dict[str, Any]) -> None:
        random.setstate(tuple(rng["python"]))
        state = rng["numpy"]
        if isinstance(state, dict):  # else an older checkpoint's numpy tuple (loaded only when trusted)
            key = np.asarray(state["key"], dtype=np.int64).astype(np.uint32)
            state = (state["name"], key, state["pos"], state["has_gauss"], state["gauss"])
        np.random.set_state(state)
        torch.set_rng_state(rng["torch"])
        if rng["cuda"] and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(rng["cuda"])
        self.act_space.np_random.bit_generator.state = rng["action_space"]

    def checkpoint(self) -> None:
        """Save everything a resume needs, then record it in run.json (which a resume checks against)."""
        self.replay.flush(self.run.replay)
        for log in self.logs.values():  # on disk before their sizes go into the checkpoint
            log.sync()
        c = self.counters
        state = {
            "counters": {k: getattr(c, k) for k in c.__dataclass_fields__},
            "replay": self.replay.state_dict(),
            "logs": self.run.log_sizes(),
        }
        save_checkpoint(self.run, self.agent.state_dict(), self._rng_state(), state)
        self.replay.prune(self.run.replay, self.previous_counts)  # checkpoint.old still needs its rows
        self.previous_counts = self.replay.counts.copy()
        self.meta.update(env_steps=c.env_steps, checkpoint_env_steps=c.env_steps, updates=c.updates,
                         episodes=c.episodes, last_eval=c.last_eval)
        self.run.write_meta(self.meta)

    def restore(self, meta: dict[str, Any]) -> int | None:
        """Load the newest checkpoint that reads and that the logs agree with; None for a fresh start.

        A fresh start is refused if run.json records steps; a torn log falls back to checkpoint.old/ or is
        refused (``find_resumable``).
        """
        found = find_resumable(self.run, map_location=self.device)
        if found is None:
            self.run.check_checkpoint(meta)
            self.run.truncate_logs({})
            self.replay.clear(self.run.replay)
            return None
        if found.problem is not None:
            self.say(f"md-bench: {promote_old(self.run, found)}")
        ckpt = found.checkpoint
        self.agent.load_state_dict(ckpt["agent"])
        self._set_rng_state(ckpt["rng"])
        self.replay.restore(self.run.replay, ckpt["state"]["replay"])
        self.previous_counts = self.replay.counts.copy()
        self.counters = _Counters(**ckpt["state"]["counters"])
        self.counters.resumes += 1
        self.run.truncate_logs(ckpt["state"]["logs"])
        return self.counters.env_steps

    # --- the loop -------------------------------------------------------------------------------------------

    def updates_owed(self) -> int:
        cfg = self.cfg
        past_prefill = self.counters.policy_steps - cfg.run.prefill
        if past_prefill < 0:
            return 0
        ratio = int(past_prefill * cfg.run.train_ratio // (cfg.replay.batch_size * cfg.replay.batch_length))
        return cfg.run.pretrain + ratio  # run.pretrain updates once when the prefill ends (V2)

    def env_seeds(self) -> list[int]:
        return env_seeds(self.cfg.run.seed, self.counters.resumes, self.cfg.env.num_envs)

    def run_loop(self, stop: _StopFlag, progress: Progress) -> str:
        cfg, c = self.cfg, self.counters
        pool = EnvPool(self.make_env, cfg.env.num_envs, self.env_seeds())
        policy_state = self.agent.init_policy_state(len(pool))
        fresh = True  # the carry has seen no observation: its first act starts the posterior (is_first)
        while c.env_steps < cfg.run.steps:
            if stop.signal:
                return "running"
            rows = pool.rows
            if c.policy_steps < cfg.run.prefill:
                actions = np.stack([self.act_space.sample() for _ in range(len(pool))])
            else:
                action_t, policy_state = self.agent.act(
                    to_tensor(rows.obs, self.device),
                    to_tensor(rows.is_first | fresh, self.device),
                    policy_state,
                    mode=False,
                )
                fresh = False
                actions = action_t.cpu().numpy()
            for i in range(len(pool)):
                self.replay.add(
                    i,
                    {
                        "obs": rows.obs[i],
                        "action": actions[i],
                        "reward": rows.reward[i],
                        "is_first": rows.is_first[i],
                        "is_last": rows.is_last[i],
                        "is_terminal": rows.is_terminal[i],
                    },
                )
            stepped, frames, episodes = pool.step(actions)
            c.env_steps += frames  # frames really taken: an episode's last step may be cut short
            c.policy_steps += int((~stepped.is_first).sum())  # envs that stepped (a reset row takes none)
            for episode in episodes:
                c.episodes += 1
                self.logs["scores.csv"].write(
                    {"step": c.env_steps, "return": episode.ret, "length": episode.length}
                )
                self.logs["episodes.jsonl"].write(
                    {"step": c.env_steps, "return": episode.ret, "length": episode.length, **episode.stats}
                )
                self.scalar("train/episode_return", episode.ret)
            while c.updates < self.updates_owed():
                self.update()
            if c.env_steps >= c.next_eval:
                self.evaluate()
                while c.next_eval <= c.env_steps:
                    c.next_eval += cfg.run.eval_every
            if c.env_steps >= c.next_checkpoint:
                while c.next_checkpoint <= c.env_steps:  # advanced first: the checkpoint saves the next one
                    c.next_checkpoint += cfg.run.checkpoint_every
                self.checkpoint()
            progress.update(c.env_steps, c.updates, c.last_eval, c.last_eval_step)
        pool.close()
        if c.last_eval_step != c.env_steps:  # always end on an evaluation at the final step
            self.evaluate()
        return "done"

    def update(self) -> None:
        cfg, c = self.cfg, self.counters
        batch = self.replay.sample(cfg.replay.batch_size, cfg.replay.batch_length)
        metrics = self.agent.update({k: to_tensor(v, self.device) for k, v in batch.items()})
        c.updates += 1
        losses = [v for k, v in metrics.items() if k.startswith("loss/")]
        if losses and not bool(torch.isfinite(torch.stack([v.float() for v in losses])).all()):
            bad = sorted(k for k, v in metrics.items() if k.startswith("loss/") and not torch.isfinite(v))
            raise RunFailed(
                f"non-finite loss ({', '.join(bad)}) at update {c.updates}, env step {c.env_steps}"
            )
        for k, v in metrics.items():
            self.metric_sums.setdefault(k, []).append(v.detach().float())
        if cfg.run.starts_every and c.updates % cfg.run.starts_every == 0:
            self.snapshot_starts()
        if c.updates % cfg.run.log_every == 0:
            row = {k: float(torch.stack(v).mean()) for k, v in self.metric_sums.items()}
            self.metric_sums.clear()
            for k, v in row.items():
                self.scalar(k, v)
            row.update(step=c.env_steps, updates=c.updates, wall_time=time.time())
            self.logs["metrics.jsonl"].write(row)

    def snapshot_starts(self) -> None:
        """Save decoded imagination starts of the last update (for plots of where imagination starts)."""
        sample = getattr(self.agent, "imagination_starts", None)
        if sample is None:
            return
        arrays = sample(self.cfg.run.starts_sample)
        c = self.counters
        save_npz_atomic(self.run.path / "starts" / f"update_{c.updates:08d}.npz",
                        env_step=np.int64(c.env_steps), updates=np.int64(c.updates), **arrays)

    def evaluate(self) -> None:
        cfg, c = self.cfg, self.counters
        if cfg.run.eval_episodes == 0:
            return
        video = bool(cfg.run.video_every) and c.evaluations % cfg.run.video_every == 0
        openloop = bool(cfg.run.openloop_every) and c.evaluations % cfg.run.openloop_every == 0
        result = evaluate_episodes(
            self.agent,
            self.eval_env,
            cfg.run.eval_episodes,
            seed=eval_seed(cfg.run.seed, cfg.env.eval_seed_offset, c.resumes, c.env_steps),
            device=self.device,
            record=1 if video else 0,
            reset_options=[{"angle": math.radians(a)} for a in cfg.env.eval_angles] or None,
        )
        c.evaluations += 1
        c.last_eval, c.last_eval_step = float(np.mean(result.returns)), c.env_steps
        self.logs["eval.csv"].write(
            {
                "step": c.env_steps,
                "return": c.last_eval,
                "episodes": len(result.returns),
                "std": float(np.std(result.returns)),
                "seed": result.seed,
            }
        )
        episodes = zip(result.returns, result.lengths, result.stats, strict=True)
        for k, (ret, length, stats) in enumerate(episodes):
            self.logs["eval_episodes.jsonl"].write({"step": c.env_steps, "episode": k, "return": ret,
                                                    "length": length, **stats})
        self.scalar("eval/return", c.last_eval)
        if video and result.frames:
            self.video("eval/video", f"eval_{c.env_steps:010d}", np.stack(result.frames), self.fps)
        if openloop:
            self.openloop()

    def openloop(self) -> None:
        """World-model open-loop video from replay windows drawn with their own RNG (pixel envs only)."""
        cfg, c = self.cfg, self.counters
        wm = getattr(self.agent, "wm", None)
        length = cfg.run.openloop_context + cfg.run.openloop_horizon
        if wm is None or len(self.obs_space.shape) != 3 or int(self.replay.num_windows(length).sum()) == 0:
            return
        rng = np.random.default_rng([cfg.run.seed, c.env_steps])
        batch = self.replay.sample(cfg.run.openloop_samples, length, rng=rng)
        frames = openloop_frames(
            wm,
            {k: to_tensor(v, self.device) for k, v in batch.items()},
            cfg.run.openloop_context,
            seed=cfg.run.seed + c.env_steps,
        )
        self.video("openloop/video", f"openloop_{c.env_steps:010d}", frames, self.fps)

    def video(self, tag: str, name: str, frames: np.ndarray, fps: float) -> None:
        """Write a video into videos/ and send it to TensorBoard and W&B."""
        path = write_video(self.run.path / "videos" / name, frames, fps, self.cfg.run.video_format)
        if self.writer is not None:
            log_video(self.writer, tag, frames, self.counters.env_steps, fps)
        if self.wandb is not None:
            self.wandb.video(tag, path, fps, self.counters.env_steps)

    def scalar(self, key: str, value: float) -> None:
        if self.writer is not None:
            self.writer.add_scalar(key, value, self.counters.env_steps)
        if self.wandb is not None:
            self.wandb.scalar(key, value, self.counters.env_steps)


def _plain(value: Any) -> Any:
    """A bit generator's state with numpy arrays and scalars as lists and numbers (weights-only safe)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, np.ndarray | np.generic):
        return value.tolist()
    return value


def make_eval_env(cfg: ExperimentConfig, env: Any, video: bool) -> Any:
    """The evaluation env: ``env`` itself, or a rendering copy where videos need frames of a vector env."""
    image_obs = len(env.observation_space.shape) == 3
    if not video or image_obs or "rgb_array" not in env.metadata.get("render_modes", []):
        return env
    return md_envs.make(cfg.env.task, obs_type=cfg.env.obs or None, render_mode="rgb_array")


def startup_line(cfg: ExperimentConfig, path: Path, device: torch.device, env_steps: int) -> str:
    """What a run is about to do, printed first: where, on what, which run, how long."""
    threads = torch.get_num_threads()
    obs = cfg.env.obs or "default obs"
    start = f"from env step {env_steps}" if env_steps else "from step 0"
    return (f"md-bench: run {path}: {cfg.algo} on {cfg.env.task} ({obs}), preset {cfg.preset}, "
            f"{cfg.run.steps} env steps ({start}), device {device}, {threads} torch "
            f"thread{'s' if threads != 1 else ''}")


def _deterministic_algorithms() -> None:
    """Ask torch for deterministic kernels (CUDA: cuBLAS needs its workspace setting before first use)."""
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    torch.use_deterministic_algorithms(True)
    torch.backends.cudnn.benchmark = False
    torch.backends.cudnn.deterministic = True


def preflight(cfg: ExperimentConfig) -> None:
    """Every check that needs no run directory (values, device), so a failed start creates nothing."""
    cfg.validate()
    resolve_device(cfg.run.device)


def train(
    cfg: ExperimentConfig,
    out: Path | None = None,
    restart: bool = False,
    say: Callable[[str], Any] | None = None,
) -> RunResult:
    """Train (or resume, or skip if finished) the run of ``cfg`` in ``out`` (default: ``default_run_dir``).

    ``restart`` first moves whatever the directory holds into ``restarted-<time>/`` and starts from step 0.
    A directory that cannot be resumed as it is (a damaged file, a checkpoint past ``run.steps``) raises a
    ``UserError`` before anything in it changes. ``say`` gets the lines a user should see (default stderr).
    """
    say = say or note
    preflight(cfg)
    run = RunDir(out or default_run_dir(cfg))
    if restart:
        moved = run.move_aside()
        if moved is not None:
            say(f"md-bench: restarting {run.path} from step 0; its earlier files are in {moved}")
    run.check_run_json()  # logs, replay or a checkpoint without run.json: refused, never cut or resumed
    meta: dict[str, Any] = {}
    resuming = run.exists()
    if resuming:
        meta = run.read_meta()
    # run.json records the precision that ran, not "auto"; a resumed run keeps the one it started with
    cfg = cfg.with_resolved_precision(meta.get("config"))
    if resuming:
        check_same_config(run.path, meta.get("config", {}), cfg)
        if meta.get("status") == "done" and cfg.run.steps <= meta.get("env_steps", 0):
            return RunResult(
                run.path,
                "done",
                meta.get("env_steps", 0),
                meta.get("last_eval"),
                message="already finished; not rerun",
            )
        run.check_checkpoint(meta)
        reached = run.checkpoint_steps()
        if reached > cfg.run.steps:
            raise UserError(
                f"{run.path} has a checkpoint at {reached} env steps, past the {cfg.run.steps} asked for; "
                f"give --steps {reached} or more to finish it, or --restart to start it over"
            )
    with _StopFlag() as stop:
        if stop.signal:  # held while the process started: stop before anything changes
            return _stopped_before_start(run, meta, stop.signal)
        try:
            return _train(cfg, run, stop, meta, say)
        except (UserError, RunFailed, md_envs.UnknownEnvError):
            raise
        except Exception as error:
            if stop.forced:  # a second Ctrl-C broke a checkpoint write: the last checkpoint is whole
                raise Interrupted("SIGINT") from None
            run.mark_crashed(error)  # as the sweep worker does: status failed, with the reason
            raise


def _stopped_before_start(run: RunDir, meta: dict[str, Any], name: str) -> RunResult:
    """The run's answer to a stop signal that came before training began: nothing is trained or changed.

    A run with a checkpoint ends as stopped (resumable); one without raises ``Interrupted``.
    """
    if run.exists() and run.has_checkpoint():
        return RunResult(run.path, "running", run.checkpoint_steps(), meta.get("last_eval"),
                         message=f"stopped by {name} before training started; nothing changed, rerun the "
                                 "same command to resume")
    raise Interrupted(name)


def _train(
    cfg: ExperimentConfig, run: RunDir, stop: _StopFlag, old_meta: dict[str, Any], say: Callable[[str], Any]
) -> RunResult:
    suite, task = suite_and_task(cfg.env.task)
    code = code_version()  # one git call per start
    trainer = _Trainer(cfg, run, say)
    resumed_from = trainer.restore(old_meta)
    if resumed_from is not None:
        say(f"md-bench: resuming {run.path} from env step {resumed_from} of {cfg.run.steps} "
            f"(checkpoint at update {trainer.counters.updates})")
    meta = {
        "algo": cfg.algo,
        "task": task,
        "suite": suite,
        "seed": cfg.run.seed,
        "preset": cfg.preset,
        "config": cfg.to_dict(),
        "versions": _versions(),
        "status": "running",
        "budget": cfg.run.steps,
        "env_steps": trainer.counters.env_steps,
        "action_repeat": trainer.action_repeat,
        "device": str(trainer.device),
        "curves": curves(cfg),
        "error": None,
    }
    if resumed_from is not None:
        meta["checkpoint_env_steps"] = resumed_from
    # code: what started the run (None: before run.json recorded it); resumes: each later start
    earlier = old_meta.get("resumes") if resumed_from is not None else None
    meta["code"] = old_meta.get("code") if resumed_from is not None else code
    meta["resumes"] = [*(earlier if isinstance(earlier, list) else []),
                       *([resume_entry(resumed_from, code)] if resumed_from is not None else [])]
    trainer.meta = meta
    run.write_meta(meta)
    trainer.logs = run.open_logs()
    trainer.writer = None
    trainer.wandb = None
    if cfg.run.tensorboard:
        from torch.utils.tensorboard import SummaryWriter

        trainer.writer = SummaryWriter(str(run.tensorboard), purge_step=resumed_from)
    if cfg.run.wandb:
        from md_bench.training.wandb_logger import WandbLogger

        trainer.wandb = WandbLogger(
            run.path,
            cfg.run.wandb_project,
            cfg.run.wandb_entity,
            name=f"{cfg.algo}-{task}-seed{cfg.run.seed}",
            group=f"{cfg.algo}-{task}",
            config=cfg.to_dict(),
        )
    say(startup_line(cfg, run.path, trainer.device, trainer.counters.env_steps))
    progress = Progress(cfg.run.steps, trainer.counters.env_steps, bar=cfg.run.progress)
    try:
        status = trainer.run_loop(stop, progress)
        trainer.checkpoint()
    except RunFailed as error:
        meta.update(status="failed", error=str(error), env_steps=trainer.counters.env_steps)
        run.write_meta(meta)
        raise RunFailed(
            f"{error}; run marked failed in {run.run_json}; the last good checkpoint is kept"
        ) from None
    finally:
        progress.close()
        for log in trainer.logs.values():
            log.close()
        if trainer.writer is not None:
            trainer.writer.close()
        if trainer.wandb is not None:
            trainer.wandb.close()
    notes = guard_notes_of_file(run.path / "metrics.jsonl")
    meta.update(status=status, guard_notes=notes)
    run.write_meta(meta)
    c = trainer.counters
    message = (
        ""
        if status == "done"
        else f"stopped by {stop.signal}; checkpoint written, rerun the same command to resume"
    )
    return RunResult(run.path, status, c.env_steps, c.last_eval, resumed_from, message, notes)
