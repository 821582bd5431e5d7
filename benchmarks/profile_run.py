"""Where the wall-clock time of a real training run goes, and the tables of docs/backbone.md.

    python benchmarks/profile_run.py                        # the default md-bench run (MD, Three-Ring pixels)
    python benchmarks/profile_run.py three-ring-cpu         # the Three-Ring study's cpu budget setting
    python benchmarks/profile_run.py dmc-proprio --algo plan2explore --steps 3000 --repeats 3
    python benchmarks/profile_run.py default --steps 200 --set env.obs=state run.prefill=100

Each repeat runs ``md_bench.training.train`` for ``--steps`` env steps in a fresh process and a
temporary run directory, with the setting's config exactly as a real run resolves it (only
``run.steps`` and ``--set`` changed). Nothing in md_bench carries profiling hooks: this script wraps
the loop's and the agent's methods from outside (the env pool's step, replay add/sample, ``act``, the
world-model step, every actor-critic's imagination and update, evaluation, checkpoints, log writes)
and charges each wall-clock interval to the innermost wrapped call, so nested parts are not counted
twice. An agent's own steps get rows of their own (MD's generator, relay, U and diagnostics steps,
Plan2Explore's ensemble step) when the agent has them; backward passes and optimiser steps are charged to
the step that calls them (the actor's backward through the imagined dynamics is actor-critic time).
Evaluation and checkpoints are charged whole (their acting and env steps included). What no
wrapper covers (the loop itself, tensor conversion, the progress line) is the ``other`` row, so the
rows add up to the measured total. "after prefill" is the part from the first update on.

Threads: ``three-ring-cpu`` runs with one thread as the study's runs do (the launcher sets
OMP_NUM_THREADS=1 per run on a shared core); ``default`` and ``dmc-proprio`` run with torch's own
default as ``md-bench run`` does (OMP_NUM_THREADS and MKL_NUM_THREADS removed); ``--threads`` overrides.
Point PYTHONPATH at another checkout (``PYTHONPATH=/tmp/tree:/tmp/tree/envs``) to profile that tree.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class Setting:
    """A named run to profile: what it trains and with how many threads."""

    description: str
    algo: str
    task: str
    preset: str
    steps: int  # default env steps profiled
    threads: int | None  # None: torch's default (what md-bench run uses)
    budget: str = ""  # a Three-Ring study budget whose run settings apply (read from the tree profiled)
    overrides: tuple[str, ...] = ()


SETTINGS = {
    "default": Setting("md-bench run's default: MD, Three-Ring pixels, tiny", "md", "three_ring", "tiny",
                       400, None),
    "three-ring-cpu": Setting("the Three-Ring study's cpu budget: MD, state obs, tiny, batch 8 x 32, "
                              "ratio 40", "md", "three_ring", "tiny", 2_000, 1, budget="cpu"),
    "dmc-proprio": Setting("DreamerV3 tiny on cartpole_balance proprio", "dreamerv3", "cartpole_balance",
                           "tiny", 1_000, None, overrides=("env.obs=proprio",)),
    "dmc-pixels": Setting("DreamerV3 tiny on cartpole_balance pixels (gpu_check.py's run)", "dreamerv3",
                          "cartpole_balance", "tiny", 1_000, None, overrides=("env.obs=pixels",)),
}

#: Table rows in order; ``other`` is the measured total minus the sum of the rest.
SETUP, OTHER = "setup (envs, agent, run dir)", "other (loop, tensor copies, progress)"
ENV, ACT = "env step + render", "acting (policy forward; random in prefill)"
REPLAY_ADD, REPLAY_SAMPLE = "replay add", "replay sample"
WORLD_MODEL = "world model (loss, backward, optimiser)"
IMAGINATION = "imagination rollout (forward)"
ACTOR_CRITIC = "actor-critic (returns, losses, backward, optim.)"
MD_GENERATOR = "MD: generator step and generated starts"
MD_RELAY = "MD: relay step (RVF, RUF)"
MD_UNCERTAINTY = "MD: U and epistemic-head steps"
MD_DIAGNOSTICS = "MD: cycle-error diagnostics"
P2E_ENSEMBLE = "P2E: ensemble step"
EXTRAS = "rest of the agent's update"
BOOKKEEPING = "update bookkeeping (finite check, metric sums)"
LOGGING = "logging (logs, TensorBoard, starts)"
EVALUATION, CHECKPOINT = "evaluation (episodes, videos)", "checkpoint"
#: An agent's own steps: (method, row); methods an agent lacks are skipped.
AGENT_STEPS = (("_generator_step", MD_GENERATOR), ("_mixed_starts", MD_GENERATOR), ("_relay_step", MD_RELAY),
               ("_uncertainty_step", MD_UNCERTAINTY), ("_epistemic_step", MD_UNCERTAINTY),
               ("_consistency", MD_DIAGNOSTICS), ("_ensemble_step", P2E_ENSEMBLE))
ROWS = (SETUP, ENV, ACT, REPLAY_ADD, REPLAY_SAMPLE, WORLD_MODEL, IMAGINATION, ACTOR_CRITIC, MD_GENERATOR,
        MD_RELAY, MD_UNCERTAINTY, MD_DIAGNOSTICS, P2E_ENSEMBLE, EXTRAS, BOOKKEEPING, LOGGING, EVALUATION,
        CHECKPOINT, OTHER)
#: The rows an update consists of (s/update in the table).
UPDATE_ROWS = (REPLAY_SAMPLE, WORLD_MODEL, IMAGINATION, ACTOR_CRITIC, MD_GENERATOR, MD_RELAY, MD_UNCERTAINTY,
               MD_DIAGNOSTICS, P2E_ENSEMBLE, EXTRAS, BOOKKEEPING)
PHASES = ("setup", "prefill", "train")


class Timer:
    """Exclusive wall-clock seconds per (phase, row): a wrapped call's time minus its wrapped callees'."""

    def __init__(self) -> None:
        self.seconds: dict[str, dict[str, float]] = {phase: {} for phase in PHASES}
        self.calls: dict[str, int] = {}
        self.phase = "setup"
        self.marks: dict[str, float] = {"setup": time.perf_counter()}
        self._stack: list[list[Any]] = []  # [row, seconds of wrapped callees, absorbs callees]

    def enter(self, phase: str) -> None:
        """Start ``phase`` now (phases only move forward)."""
        if PHASES.index(phase) > PHASES.index(self.phase):
            self.phase, self.marks[phase] = phase, time.perf_counter()

    def wrap(self, fn: Callable[..., Any], row: str, absorb: bool = False) -> Callable[..., Any]:
        """``fn`` timed as ``row``; with ``absorb`` its wrapped callees are charged to ``row`` too."""

        @functools.wraps(fn)
        def timed(*args: Any, **kwargs: Any) -> Any:
            if self._stack and self._stack[-1][2]:
                return fn(*args, **kwargs)
            frame = [row, 0.0, absorb]
            self._stack.append(frame)
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                elapsed = time.perf_counter() - start
                self._stack.pop()
                bucket = self.seconds[self.phase]
                bucket[row] = bucket.get(row, 0.0) + elapsed - frame[1]
                self.calls[row] = self.calls.get(row, 0) + 1
                if self._stack:
                    self._stack[-1][1] += elapsed

        return timed

    def patch(self, owner: Any, name: str, row: str, absorb: bool = False) -> None:
        """Replace ``owner.name`` (an instance or a class attribute) by its timed version, if it exists."""
        fn = getattr(owner, name, None)
        if fn is not None:
            setattr(owner, name, self.wrap(fn, row, absorb))

    def table(self) -> dict[str, dict[str, float]]:
        """Seconds per row per phase, ``setup`` and ``other`` included, so each phase sums to its length."""
        end = self.marks["end"]
        starts = [(phase, self.marks[phase]) for phase in PHASES if phase in self.marks]
        out: dict[str, dict[str, float]] = {}
        for i, (phase, start) in enumerate(starts):
            length = (starts[i + 1][1] if i + 1 < len(starts) else end) - start
            rows = dict(self.seconds[phase])
            if phase == "setup":
                rows = {SETUP: length}
            else:
                rows[OTHER] = length - sum(rows.values())
            out[phase] = rows
        return out


def _instrument(timer: Timer) -> dict[str, Any]:
    """Wrap the loop's and the agent's methods of the md_bench on sys.path; returns the trainer later."""
    from md_bench.nn.actor_critic import ActorCritic
    from md_bench.training import loop, run_dir
    from md_bench.training.env_pool import EnvPool

    seen: dict[str, Any] = {}
    trainer_cls = loop._Trainer
    init = trainer_cls.__init__

    def instrumented_init(trainer: Any, *args: Any, **kwargs: Any) -> None:
        init(trainer, *args, **kwargs)
        seen["trainer"] = trainer
        agent = trainer.agent
        timer.patch(trainer.replay, "add", REPLAY_ADD)
        timer.patch(trainer.replay, "sample", REPLAY_SAMPLE)
        timer.patch(trainer.act_space, "sample", ACT)
        timer.patch(agent, "act", ACT)
        timer.patch(agent, "update", EXTRAS)  # what the parts below leave of an agent's update
        timer.patch(agent, "world_model_step", WORLD_MODEL)
        for method, row in AGENT_STEPS:
            timer.patch(agent, method, row)
        if hasattr(agent, "wm"):  # agents that call the loss and the optimiser themselves (Plan2Explore)
            timer.patch(agent.wm, "loss", WORLD_MODEL)
        if hasattr(agent, "wm_opt"):
            timer.patch(agent.wm_opt, "step", WORLD_MODEL)
        for module in agent.modules():
            if isinstance(module, ActorCritic):
                timer.patch(module, "update", ACTOR_CRITIC)
                timer.patch(module, "_imagine", IMAGINATION)
        update = trainer.update

        def update_and_mark(*a: Any, **k: Any) -> Any:
            if timer.phase != "train":
                seen["prefill_env_steps"] = trainer.counters.env_steps
                timer.enter("train")
            return update(*a, **k)

        trainer.update = timer.wrap(update_and_mark, BOOKKEEPING)
        timer.patch(trainer, "snapshot_starts", LOGGING)
        timer.patch(trainer, "scalar", LOGGING)
        timer.patch(trainer, "evaluate", EVALUATION, absorb=True)
        timer.patch(trainer, "checkpoint", CHECKPOINT, absorb=True)
        step = trainer.eval_env.step
        seen["eval_steps"] = 0

        def counted_step(*a: Any, **k: Any) -> Any:
            seen["eval_steps"] += 1
            return step(*a, **k)

        trainer.eval_env.step = counted_step  # evaluation's env steps, counted (its time is evaluation's)
        run_loop = trainer.run_loop

        def run_loop_and_mark(*a: Any, **k: Any) -> Any:
            timer.enter("prefill")
            return run_loop(*a, **k)

        trainer.run_loop = run_loop_and_mark

    trainer_cls.__init__ = instrumented_init
    timer.patch(EnvPool, "step", ENV)
    timer.patch(run_dir.AppendLog, "write", LOGGING)
    return seen


def _tree(module_file: str) -> tuple[str, str]:
    """The checkout a module was imported from, and its commit (``+dirty`` with uncommitted changes)."""
    root = Path(module_file).resolve().parent.parent
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no",
                                "--", "md_bench", "envs"], capture_output=True, text=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return str(root), "unknown"
    return str(root), commit + ("+dirty" if dirty else "")


def resolve(setting: Setting, algo: str, preset: str, steps: int, extra: list[str]) -> Any:
    """The ExperimentConfig the profiled run trains with (UserError for a bad override)."""
    from md_bench.training.config import resolve_config

    overrides = list(setting.overrides)
    if setting.budget:
        from md_bench.study.three_ring import get_budget

        budget = get_budget(setting.budget)
        overrides = [*budget.overrides(), *overrides]
        preset = budget.preset if preset == setting.preset else preset
    return resolve_config(algo, preset, setting.task, [*overrides, f"run.steps={steps}", *extra])


def profile(setting: str, algo: str, preset: str, steps: int, overrides: list[str]) -> dict[str, Any]:
    """One profiled run in this process (its classes stay wrapped afterwards)."""
    import torch

    import md_bench
    from md_bench.training import loop

    cfg = resolve(SETTINGS[setting], algo, preset, steps, overrides)
    timer = Timer()
    seen = _instrument(timer)
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="profile_run_") as tmp:
        timer.marks["setup"] = time.perf_counter()
        result = loop.train(cfg, Path(tmp) / "run")
        timer.marks["end"] = time.perf_counter()
    trainer = seen["trainer"]
    root, commit = _tree(md_bench.__file__)
    return {"setting": setting, "algo": cfg.algo, "task": cfg.env.task, "obs": cfg.env.obs or "default",
            "preset": cfg.preset, "device": str(trainer.device), "threads": torch.get_num_threads(),
            "env_steps": result.env_steps, "policy_steps": trainer.counters.policy_steps,
            "prefill": cfg.run.prefill,
            "prefill_env_steps": seen.get("prefill_env_steps", result.env_steps),
            "updates": trainer.counters.updates,
            "evaluations": timer.calls.get(EVALUATION, 0), "eval_steps": seen["eval_steps"],
            "checkpoints": timer.calls.get(CHECKPOINT, 0),
            "seconds": timer.table(), "tree": root, "commit": commit, "load_start": load,
            "load_end": os.getloadavg()[0], "overrides": overrides}


def phase_sum(run: dict[str, Any], phases: tuple[str, ...]) -> dict[str, float]:
    """Seconds per row over ``phases`` of one run's figures."""
    out: dict[str, float] = {}
    for phase in phases:
        for row, seconds in run["seconds"].get(phase, {}).items():
            out[row] = out.get(row, 0.0) + seconds
    return out


def format_table(run: dict[str, Any]) -> str:
    """The profile of one run: seconds and percent per row, over the whole run and after the prefill."""
    whole, after = phase_sum(run, PHASES), phase_sum(run, ("train",))
    total, after_total = sum(whole.values()), sum(after.values())
    lines = [f"{'part':48} {'whole run':>16} {'after prefill':>16}",
             f"{'':48} {'s':>9} {'%':>6} {'s':>9} {'%':>6}"]

    def cells(rows: dict[str, float], length: float, row: str) -> str:
        if row not in rows or length <= 0:
            return f"{'-':>9} {'-':>6}"
        return f"{rows[row]:9.2f} {100 * rows[row] / length:6.1f}"

    for row in ROWS:
        if row not in whole and row in {r for _, r in AGENT_STEPS}:
            continue  # another agent's own step
        lines.append(f"{row:48} {cells(whole, total, row)} {cells(after, after_total, row)}")
    after_cells = f"{after_total:9.2f} {100.0:6.1f}" if after_total > 0 else f"{'-':>9} {'-':>6}"
    lines.append(f"{'total':48} {total:9.2f} {100.0:6.1f} {after_cells}")
    update_s = sum(whole.get(row, 0.0) for row in UPDATE_ROWS)
    train_steps = max(run["env_steps"] - run["prefill_env_steps"], 0)
    rate_after = f"{train_steps / after_total:9.2f}" if after_total > 0 else f"{'-':>9}"
    lines.append(f"{'env steps/s':48} {run['env_steps'] / total:9.2f} {'':6} {rate_after}")
    per_update = f"{update_s / run['updates']:9.3f}" if run["updates"] else f"{'-':>9}"
    lines.append(f"{'s/update (replay sample to bookkeeping rows)':48} {per_update}")
    return "\n".join(lines)


def header(run: dict[str, Any], repeats: list[float]) -> str:
    """Two lines naming what was profiled, on what code and how loaded the machine was."""
    times = ", ".join(f"{t:.1f}" for t in repeats)
    return (f"{run['setting']}: {run['algo']} {run['preset']} on {run['task']} ({run['obs']} obs), "
            f"{run['env_steps']} env steps ({run['policy_steps']} policy steps, prefill {run['prefill']}), "
            f"{run['updates']} updates, {run['evaluations']} evaluation(s) ({run['eval_steps']} policy "
            f"steps), {run['checkpoints']} checkpoint(s); {run['device']}, "
            f"{run['threads']} torch thread(s)\n"
            f"md_bench from {run['tree']} at {run['commit']}; load average {run['load_start']:.2f} at start, "
            f"{run['load_end']:.2f} at end on {os.cpu_count()} CPUs; totals of {len(repeats)} repeat(s): "
            f"{times} s (the median one shown)")


def _worker_env(threads: int | None) -> dict[str, str]:
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env.pop(var, None)
        if threads is not None:
            env[var] = str(threads)
    return env


def _run_worker(spec: dict[str, Any], threads: int | None) -> dict[str, Any]:
    out = subprocess.run([sys.executable, __file__, "--worker", json.dumps(spec)], capture_output=True,
                         text=True, env=_worker_env(threads))
    if out.returncode != 0:
        tail = "\n".join(out.stderr.strip().splitlines()[-15:])
        sys.exit(f"profile_run: the profiled run failed (exit {out.returncode}):\n{tail}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("setting", nargs="?", default="default", choices=tuple(SETTINGS),
                        help="what to profile (default: default)")
    parser.add_argument("--algo", help="any registered algorithm instead of the setting's")
    parser.add_argument("--preset", help="agent and run preset instead of the setting's (tiny, small, paper)")
    parser.add_argument("--steps", type=int, help="env steps to run (default: the setting's)")
    parser.add_argument("--set", nargs="+", default=[], action="extend", metavar="KEY=VALUE",
                        help="config overrides after the setting's, as md-bench run --set")
    parser.add_argument("--threads", type=int, help="OMP/MKL threads of the run (default: the setting's)")
    parser.add_argument("--repeats", type=int, default=1, help="fresh processes; the median total is shown")
    parser.add_argument("--json", help="also write every repeat's figures to this file")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        spec = json.loads(args.worker)
        print(json.dumps(profile(**spec)))
        return
    from md_bench.errors import UserError

    setting = SETTINGS[args.setting]
    spec = {"setting": args.setting, "algo": args.algo or setting.algo,
            "preset": args.preset or setting.preset, "steps": args.steps or setting.steps,
            "overrides": args.set}
    if args.repeats < 1 or spec["steps"] < 1 or (args.threads is not None and args.threads < 1):
        parser.error("--repeats, --steps and --threads must be at least 1")
    try:  # a bad algo, preset or override fails here in one line, before any run starts
        resolve(setting, spec["algo"], spec["preset"], spec["steps"], args.set)
    except UserError as error:
        parser.error(str(error))
    runs = [_run_worker(spec, args.threads if args.threads is not None else setting.threads)
            for _ in range(args.repeats)]
    for run in runs:
        run["total"] = sum(phase_sum(run, PHASES).values())
    totals = [run["total"] for run in runs]
    shown = sorted(runs, key=lambda r: r["total"])[(len(runs) - 1) // 2]
    print(header(shown, totals))
    print(format_table(shown))
    if args.json:
        summary = {"runs": runs, "median_total": statistics.median(totals)}
        Path(args.json).write_text(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
