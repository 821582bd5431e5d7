"""The run directory: what a run writes, written so that a crash loses nothing already written.

Layout (``step`` is always env steps, i.e. frames after action repeat)::

    run.json        algo, task, suite, seed, preset, config, versions, status, env_steps, budget, curves
                    (which file is the evaluation curve and which the training-episode curve)
    eval.csv        step,return,episodes,std,seed  (mode-policy evaluations; return is the mean)
    eval_checkpoint.csv  evaluations by ``md-bench eval`` (never truncated)
    eval_episodes.jsonl  one row per evaluation episode (its return, length and the env's episode figures)
    videos/         evaluation and open-loop videos (run.video_every, run.openloop_every)
    wandb_id.txt    the W&B run id (only with --wandb)
    scores.csv      step,return,length        (every training episode)
    metrics.jsonl   one JSON object per log interval (losses, diagnostics)
    tb/             TensorBoard events
    checkpoint/     agent.pt, rng.pt, state.json (counters, replay counts, log sizes); checkpoint.old/ is
                    the one before it; replay/ holds the replay chunks (store=memory) or its memory-mapped
                    arrays replay/store/*.npy (store=disk)
    lock, lock.json the run's lock and who holds it (md_bench.launch.lock); launch.log: a sweep's output
    restarted-<time>/  what ``md-bench run --restart`` moved aside

Rows are appended and flushed as they happen, and fsynced before a checkpoint records each log's size in
bytes; resuming truncates the logs back to those sizes, so no row is duplicated or missing, and a log shorter
than its size (or whose size does not end a row) is never continued. run.json records the env steps of the
last checkpoint (``checkpoint_env_steps``), so a checkpoint that goes missing is noticed instead of silently
starting the run again from step 0; a directory with a run's files but no run.json is refused the same way.
"""

from __future__ import annotations

import csv
import io
import json
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import md_envs
from md_bench.atomic import save_npz_atomic, write_atomic
from md_bench.config import diff, flatten
from md_bench.errors import DamagedFile, UserError, first_line

if TYPE_CHECKING:
    from md_bench.training.config import ExperimentConfig

__all__ = [
    "CHECKPOINT_FILES",
    "LAUNCH_LOG",
    "LOCK_FILE",
    "LOCK_INFO",
    "LOGS",
    "RESTART_PREFIX",
    "RESUMABLE_KEYS",
    "AppendLog",
    "RunDir",
    "atomic_write_text",
    "save_npz_atomic",
    "check_same_config",
    "curves",
    "default_run_dir",
    "is_checkpoint",
    "read_checkpoint_state",
    "restart_remedy",
    "suite_and_task",
]

#: Append-only logs and their CSV headers (None: JSON lines).
LOGS: dict[str, tuple[str, ...] | None] = {
    "eval.csv": ("step", "return", "episodes", "std", "seed"),  # seed: md-bench eval repeats it
    "scores.csv": ("step", "return", "length"),
    "metrics.jsonl": None,
    "episodes.jsonl": None,  # one row per training episode: step, return, length and the env's episode_stats
    "eval_episodes.jsonl": None,  # one row per evaluation episode: step, episode, return, length, its stats
}
CHECKPOINT_FILES = ("agent.pt", "rng.pt", "state.json")
LOCK_FILE, LOCK_INFO, LAUNCH_LOG = "lock", "lock.json", "launch.log"
#: ``--restart`` moves everything but these into ``restarted-<time>/`` (the lock stays held by the restarter).
_KEPT_ON_RESTART = (LOCK_FILE, LOCK_INFO, LAUNCH_LOG)
RESTART_PREFIX = "restarted-"


def is_checkpoint(path: Path) -> bool:
    """Whether ``path`` holds every checkpoint file (they are not read here)."""
    return all((Path(path) / name).is_file() for name in CHECKPOINT_FILES)


def restart_remedy(path: Path) -> str:
    """The way out of a damaged run directory, for the end of an error line."""
    return (f"restore it, or start the run over with md-bench run --restart (its files move to "
            f"{Path(path) / RESTART_PREFIX}<time>/, nothing is deleted)")


def atomic_write_text(path: Path, text: str) -> None:
    """Write a file so that readers see the old or the new content, never a torn one."""
    write_atomic(path, text)


class AppendLog:
    """One append-only CSV or JSON-lines file, flushed after every row."""

    def __init__(self, path: Path, header: tuple[str, ...] | None):
        self.path, self.header = path, header
        new = not path.exists() or path.stat().st_size == 0
        if not new and header:  # a log started by an older version keeps its own columns
            with open(path) as handle:
                existing = tuple(handle.readline().strip().split(","))
            if set(existing) <= set(header):
                self.header = existing
        self._handle = open(path, "a", newline="")  # noqa: SIM115 - kept open for the run's lifetime
        if new and header:
            self._handle.write(",".join(header) + "\n")
            self._handle.flush()

    def write(self, row: dict[str, Any]) -> None:
        """Append one row and flush it to the OS."""
        if self.header:
            buffer = io.StringIO()
            csv.writer(buffer, lineterminator="\n").writerow([_fmt(row[k]) for k in self.header])
            self._handle.write(buffer.getvalue())
        else:
            self._handle.write(json.dumps(row, sort_keys=True) + "\n")
        self._handle.flush()

    def sync(self) -> None:
        """Flush the rows to disk (fsync), so a size a checkpoint records survives an OS crash too."""
        self._handle.flush()
        os.fsync(self._handle.fileno())

    def close(self) -> None:
        """Close the file handle."""
        self._handle.close()


def _fmt(value: Any) -> str:
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def _last_line(path: Path, tail: int = 8192) -> str:
    """The last complete line of a file ('' when missing or empty); a torn last row is skipped."""
    try:
        with open(path, "rb") as handle:
            size = handle.seek(0, os.SEEK_END)
            handle.seek(max(0, size - tail))
            lines = handle.read().decode("utf-8", errors="replace").split("\n")
    except OSError:
        return ""
    complete = [line for line in lines[:-1] if line.strip()]  # after the last newline: torn or empty
    return complete[-1].strip() if complete else ""


def read_checkpoint_state(path: Path) -> dict[str, Any]:
    """A checkpoint's state.json (counters, replay counts, log sizes); ``DamagedFile`` when it does not read.

    Here, not in checkpoint.py, so the launcher's status and plan read it without importing torch.
    """
    try:
        state = json.loads(path.read_text(encoding="utf-8"))
        int(state["counters"]["env_steps"]), state["replay"]["counts"], dict(state["logs"])
    except (OSError, UnicodeDecodeError, ValueError) as error:
        raise DamagedFile(path, f"not readable JSON ({first_line(error)})") from None
    except (KeyError, TypeError):
        raise DamagedFile(path, "not a checkpoint state (counters, replay and logs expected)") from None
    return state


class RunDir:
    """Paths and files of one run directory."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.checkpoint = self.path / "checkpoint"
        self.replay = self.path / "replay"
        self.tensorboard = self.path / "tb"

    @property
    def run_json(self) -> Path:
        """The run's metadata file."""
        return self.path / "run.json"

    def exists(self) -> bool:
        """Whether a run was started here."""
        return self.run_json.exists()

    @property
    def checkpoint_old(self) -> Path:
        """The checkpoint before the newest (kept as a fallback for a damaged ``checkpoint/``)."""
        return self.path / "checkpoint.old"

    def read_meta(self) -> dict[str, Any]:
        """run.json as a dict; a truncated or edited file raises ``DamagedFile`` naming it."""
        try:
            meta = json.loads(self.run_json.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as error:
            problem = f"not readable JSON ({first_line(error)})"
            raise DamagedFile(self.run_json, problem, restart_remedy(self.path)) from None
        if not isinstance(meta, dict):
            raise DamagedFile(self.run_json, "not a JSON object", restart_remedy(self.path))
        return meta

    def recorded_checkpoint(self, meta: dict[str, Any]) -> int:
        """Env steps of the last checkpoint run.json records (0: none).

        Run directories from before ``checkpoint_env_steps`` was recorded count their ``env_steps``.
        """
        try:
            if "checkpoint_env_steps" in meta:
                return int(meta["checkpoint_env_steps"] or 0)
            return int(meta.get("env_steps") or 0) if meta.get("status") in ("running", "done") else 0
        except (TypeError, ValueError):
            raise DamagedFile(self.run_json, "checkpoint_env_steps is not a number",
                              restart_remedy(self.path)) from None

    def has_checkpoint(self) -> bool:
        """Whether ``checkpoint/`` or ``checkpoint.old/`` holds every checkpoint file (not read here)."""
        return is_checkpoint(self.checkpoint) or is_checkpoint(self.checkpoint_old)

    def check_checkpoint(self, meta: dict[str, Any]) -> None:
        """Refuse a run directory whose run.json records steps done but which holds no whole checkpoint.

        Starting it from step 0 would throw away its logs and replay (the silent loss this guards against).
        """
        steps = self.recorded_checkpoint(meta)
        if steps > 0 and not self.has_checkpoint():
            lost = [n for n in CHECKPOINT_FILES if not (self.checkpoint / n).is_file()]
            what = f"{', '.join(lost)} missing" if self.checkpoint.is_dir() else "missing"
            raise DamagedFile(self.checkpoint, f"{what} (and no whole checkpoint.old), but run.json records "
                              f"a checkpoint at {steps} env steps", restart_remedy(self.path))

    def torn_log(self, sizes: dict[str, int], source: str) -> DamagedFile | None:
        """The first log that does not hold whole rows up to the size ``source`` recorded; None if all do.

        A log shorter than recorded lost rows the checkpoint counts (an OS crash before the data reached
        the disk, a cut); a recorded size that does not end a row means the file was changed. Resuming
        from either would glue new rows onto torn bytes.
        """
        for name in LOGS:
            want, path = int(sizes.get(name, 0) or 0), self.path / name
            if want <= 0:
                continue
            try:
                with open(path, "rb") as handle:
                    have = handle.seek(0, os.SEEK_END)
                    handle.seek(max(0, want - 1))
                    end = handle.read(1)
            except FileNotFoundError:
                return DamagedFile(path, f"missing, but {source} records {want} bytes of it")
            except OSError as error:
                return DamagedFile(path, f"not readable ({first_line(error)})")
            if have < want:
                return DamagedFile(path, f"{have} bytes, shorter than the {want} bytes {source} records "
                                   "(a torn or cut log)")
            if end != b"\n":
                return DamagedFile(path, f"byte {want}, where {source} records the end of a row, is not a "
                                   "newline (the log was changed)")
        return None

    def run_files(self) -> list[str]:
        """What of a run the directory holds (logs, replay rows, checkpoints); lock files do not count."""
        found = [name for name in LOGS if (self.path / name).is_file() and (self.path / name).stat().st_size]
        for folder in (self.replay, self.checkpoint, self.checkpoint_old):
            if folder.is_dir() and any(p.is_file() for p in folder.rglob("*")):
                found.append(f"{folder.name}/")
        return found

    def check_run_json(self) -> None:
        """Refuse a directory that holds a run's files but no run.json (it records the config they are of).

        Starting it from step 0 would cut its logs and delete its replay; resuming its checkpoint would run
        under a config nothing checks.
        """
        found = [] if self.exists() else self.run_files()
        if found:
            raise DamagedFile(self.run_json, f"missing, but the directory holds {', '.join(found)} of a run",
                              restart_remedy(self.path))

    def mark_crashed(self, error: BaseException) -> None:
        """Record in run.json that the run failed on ``error`` (nothing when run.json does not read).

        So that ``status`` shows it failed, with the reason, and a sweep does not retry it on its own.
        """
        try:
            meta = self.read_meta()
        except (OSError, UserError):
            return
        meta.update(status="failed", error=f"crashed: {type(error).__name__}: {first_line(error)}")
        self.write_meta(meta)

    def checkpoint_steps(self) -> int:
        """Env steps of the newest checkpoint whose state.json reads (what a resume starts from); 0: none."""
        for folder in (self.checkpoint, self.checkpoint_old):
            try:
                return int(read_checkpoint_state(folder / "state.json")["counters"]["env_steps"])
            except DamagedFile:
                continue
        return 0

    def last_logged_step(self) -> int:
        """The largest ``step`` in the last row of any log (how far a running run has got); 0: none yet."""
        steps = [0]
        for name, header in LOGS.items():
            line = _last_line(self.path / name)
            try:
                if header is None:
                    steps.append(int(json.loads(line)["step"]))
                elif line and not line.startswith(header[0] + ","):
                    steps.append(int(float(line.split(",")[0])))
            except (ValueError, KeyError, TypeError):
                continue
        return max(steps)

    def move_aside(self) -> Path | None:
        """Move every file of the run into a new ``restarted-<time>/`` (``--restart``); None if none.

        The lock and a sweep's launch.log stay; earlier ``restarted-*`` folders stay where they are.
        """
        if not self.path.is_dir():
            return None
        items = [p for p in sorted(self.path.iterdir())
                 if p.name not in _KEPT_ON_RESTART and not p.name.startswith(RESTART_PREFIX)]
        if not items:
            return None
        stamp = time.strftime("%Y%m%d-%H%M%S")
        dest, n = self.path / f"{RESTART_PREFIX}{stamp}", 1
        while dest.exists():
            n += 1
            dest = self.path / f"{RESTART_PREFIX}{stamp}-{n}"
        dest.mkdir()
        for item in items:
            os.replace(item, dest / item.name)
        return dest

    def write_meta(self, meta: dict[str, Any]) -> None:
        """Replace run.json atomically."""
        atomic_write_text(self.run_json, json.dumps(meta, indent=2, sort_keys=True) + "\n")

    def open_logs(self) -> dict[str, AppendLog]:
        """Open every append-only log (creating headers for new files)."""
        self.path.mkdir(parents=True, exist_ok=True)
        return {name: AppendLog(self.path / name, header) for name, header in LOGS.items()}

    def log_sizes(self) -> dict[str, int]:
        """Current size in bytes of each log (recorded in checkpoints)."""
        return {
            name: (self.path / name).stat().st_size if (self.path / name).exists() else 0 for name in LOGS
        }

    def truncate_logs(self, sizes: dict[str, int]) -> None:
        """Cut each log back to the size a checkpoint recorded (rows written after it are dropped)."""
        for name in LOGS:
            path = self.path / name
            if path.exists():
                with open(path, "r+b") as handle:
                    handle.truncate(min(sizes.get(name, 0), path.stat().st_size))


#: Keys that may change when a run is resumed (they do not change what is computed: videos and open-loop
#: predictions run in forked RNGs, evaluation too).
RESUMABLE_KEYS = (
    "run.progress",
    "run.device",
    "run.tensorboard",
    "run.steps",
    "run.video_every",
    "run.video_format",
    "run.openloop_every",
    "run.openloop_context",
    "run.openloop_horizon",
    "run.openloop_samples",
    "run.wandb",
    "run.wandb_project",
    "run.wandb_entity",
)
# ``run.steps`` may grow: a finished run asked for a larger budget continues from its final checkpoint.


def default_run_dir(cfg: ExperimentConfig, root: Path = Path("results/runs")) -> Path:
    """``results/runs/<suite>/<algo>/<task>/seed_<k>``: derived from the run's identity, never a timestamp."""
    suite, task = suite_and_task(cfg.env.task)
    return root / suite / cfg.algo / task / f"seed_{cfg.run.seed}"


def suite_and_task(name: str) -> tuple[str, str]:
    """(suite, task) of a task name; raw Gymnasium ids belong to the ``custom`` suite."""
    try:
        spec = md_envs.find_task(name)
        return spec.suite, spec.task
    except md_envs.UnknownEnvError:
        return "custom", name.replace("/", "_").replace(":", "_")


def check_same_config(
    path: Path, saved: dict[str, Any], cfg: ExperimentConfig, remedy: str = "another --out"
) -> None:
    """Refuse to resume a run directory whose saved config differs from ``cfg`` (except RESUMABLE_KEYS).

    Keys a run saved by an older version lacks count as their defaults in the run's own preset (a field
    added since then: e.g. a network a preset sizes, which the saved run never built).
    ``agent.precision: auto`` counts as the precision the saved run started with (a run saves the resolved
    value, and resumes in it).
    """
    cfg = cfg.with_resolved_precision(saved)
    changed = [d for d in diff(flatten(_with_defaults(saved)), flatten(cfg.to_dict()))
               if d[0] not in RESUMABLE_KEYS]
    if changed:
        key, old, new = changed[0]
        more = f" and {len(changed) - 1} more" if len(changed) > 1 else ""
        raise UserError(
            f"{path} belongs to a different config ({key}: {old!r} there, {new!r} asked{more}); "
            f"use the same settings to resume it, or {remedy}"
        )


def _with_defaults(saved: dict[str, Any]) -> dict[str, Any]:
    """The saved config with missing keys filled by their preset's defaults (unchanged if it does not parse).

    The preset's, not the dataclasses': a field added since the run was saved takes the value its preset
    resolves today (``tiny`` sizes MD's ensemble to 1 layer where the class says 4).
    """
    from md_bench.config import overlay
    from md_bench.training.config import ExperimentConfig, make_config

    try:
        base = make_config(saved["algo"], saved["preset"], saved["env"]["task"]).to_dict()
    except (UserError, TypeError, KeyError):  # an algo or preset this version does not know
        base = {}
    try:
        return ExperimentConfig.from_dict(overlay(base, saved)).with_resolved_precision().to_dict()
    except (UserError, TypeError, ValueError, AttributeError):
        return saved


#: What each curve of a run directory is (run.json ``curves``): the evaluation curve and the training one.
CURVES = {
    "eval.csv": {"curve": "evaluation", "policy": "mode",
                 "episodes": "run.eval_episodes evaluation episodes every run.eval_every env steps"},
    "scores.csv": {"curve": "training", "policy": "sampled",
                   "episodes": "every training episode (DreamerV3's published DMC curves are these)"},
}


def curves(cfg: ExperimentConfig) -> dict[str, dict[str, str]]:
    """run.json ``curves``: which file is the evaluation curve and which the training-episode curve.

    The agent config may name the policies (``curve_policies()``, e.g. Plan2Explore's explorer collects
    the training episodes while its task policy is evaluated).
    """
    out = {name: dict(fields) for name, fields in CURVES.items()}
    named = getattr(cfg.agent, "curve_policies", None)
    if callable(named):
        for name, policy in named().items():
            out[name]["policy"] = policy
    return out
