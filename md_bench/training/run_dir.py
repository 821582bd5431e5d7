"""The run directory: what a run writes, written so that a crash loses nothing already written.

Layout (``step`` is always env steps, i.e. frames after action repeat)::

    run.json        algo, task, suite, seed, preset, config, versions, status, env_steps, budget
    eval.csv        step,return,episodes,std,seed  (mode-policy evaluations; return is the mean)
    eval_checkpoint.csv  evaluations by ``md-bench eval`` (never truncated)
    videos/         evaluation and open-loop videos (run.video_every, run.openloop_every)
    wandb_id.txt    the W&B run id (only with --wandb)
    scores.csv      step,return,length        (every training episode)
    metrics.jsonl   one JSON object per log interval (losses, diagnostics)
    tb/             TensorBoard events
    checkpoint/     agent.pt, state.json (counters, RNG, log sizes); replay/ holds the replay chunks
                    (store=memory) or its memory-mapped arrays replay/store/*.npy (store=disk)

Rows are appended and flushed as they happen. A checkpoint records each log's size in bytes; resuming
truncates the logs back to those sizes, so no row is duplicated or missing.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import md_envs
from md_bench.atomic import save_npz_atomic, write_atomic
from md_bench.config import diff, flatten
from md_bench.errors import UserError

if TYPE_CHECKING:
    from md_bench.training.config import ExperimentConfig

__all__ = [
    "LOGS",
    "RESUMABLE_KEYS",
    "AppendLog",
    "RunDir",
    "atomic_write_text",
    "save_npz_atomic",
    "check_same_config",
    "default_run_dir",
    "suite_and_task",
]

#: Append-only logs and their CSV headers (None: JSON lines).
LOGS: dict[str, tuple[str, ...] | None] = {
    "eval.csv": ("step", "return", "episodes", "std", "seed"),  # seed: md-bench eval repeats it
    "scores.csv": ("step", "return", "length"),
    "metrics.jsonl": None,
    "episodes.jsonl": None,  # one row per training episode: step, return, length and the env's episode_stats
}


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

    def close(self) -> None:
        """Close the file handle."""
        self._handle.close()


def _fmt(value: Any) -> str:
    return f"{value:.6g}" if isinstance(value, float) else str(value)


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

    def read_meta(self) -> dict[str, Any]:
        """run.json as a dict."""
        return json.loads(self.run_json.read_text())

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
    """Refuse to resume a run directory whose saved config differs from ``cfg`` (except RESUMABLE_KEYS)."""
    changed = [d for d in diff(flatten(saved), flatten(cfg.to_dict())) if d[0] not in RESUMABLE_KEYS]
    if changed:
        key, old, new = changed[0]
        more = f" and {len(changed) - 1} more" if len(changed) > 1 else ""
        raise UserError(
            f"{path} belongs to a different config ({key}: {old!r} there, {new!r} asked{more}); "
            f"use the same settings to resume it, or {remedy}"
        )
