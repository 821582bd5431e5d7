"""Optional Weights & Biases logging (``--wandb`` / ``run.wandb=true``), resumable into the same W&B run.

The W&B run id is generated once and kept in ``<run dir>/wandb_id.txt``; a resumed run passes it to
``wandb.init(id=..., resume="allow")`` and so continues the same W&B run. W&B cannot delete points: rows
logged between the last checkpoint and a crash stay there, and W&B ignores the re-logged ones with a
step below its last (it warns). The local logs (truncated on resume) are the record to analyse.
"""

from __future__ import annotations

import importlib
import netrc
import os
import secrets
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

from md_bench.errors import UserError

__all__ = ["ID_FILE", "WandbLogger", "require_login", "require_wandb"]

ID_FILE = "wandb_id.txt"
_NO_LOGIN_MODES = ("offline", "disabled", "dryrun")


def require_wandb() -> Any:
    """The ``wandb`` module, or a one-line UserError saying how to get it."""
    try:
        return importlib.import_module("wandb")
    except ImportError:
        raise UserError("W&B logging asked for (--wandb / run.wandb=true), but wandb is not installed; "
                        "pip install wandb, or drop --wandb") from None


def require_login() -> None:
    """Refuse ``--wandb`` before the run starts when W&B has no API key here (wandb.init would fail later).

    Accepted: ``WANDB_API_KEY``, an ``api.wandb.ai`` (or ``WANDB_BASE_URL`` host) entry in the netrc file
    that ``wandb login`` writes, or ``WANDB_MODE`` offline/disabled/dryrun, which need no login.
    """
    require_wandb()
    if os.environ.get("WANDB_API_KEY") or os.environ.get("WANDB_MODE", "").lower() in _NO_LOGIN_MODES:
        return
    host = urlparse(os.environ.get("WANDB_BASE_URL") or "https://api.wandb.ai").hostname or "api.wandb.ai"
    path = Path(os.environ.get("NETRC") or Path.home() / ".netrc")
    try:
        if netrc.netrc(str(path)).authenticators(host):
            return
    except (OSError, netrc.NetrcParseError):
        pass
    raise UserError(f"--wandb: no W&B login on this machine (no WANDB_API_KEY, no {host} entry in {path}); "
                    "run wandb login, set WANDB_MODE=offline, or drop --wandb")


def run_id(path: Path) -> str:
    """The W&B run id of the run directory ``path``, created (and saved) on first use."""
    file = Path(path) / ID_FILE
    if file.exists() and file.read_text().strip():
        return file.read_text().strip()
    new = secrets.token_hex(4)  # W&B ids: [a-z0-9], unique within a project
    file.parent.mkdir(parents=True, exist_ok=True)
    file.write_text(new + "\n")
    return new


class WandbLogger:
    """Scalars and video files to one W&B run; every point is logged at ``step`` = env steps."""

    def __init__(self, path: Path, project: str, entity: str, name: str, group: str, config: dict[str, Any]):
        self._wandb = require_wandb()
        self.id = run_id(path)
        self.run = self._wandb.init(
            project=project,
            entity=entity or None,
            id=self.id,
            resume="allow",
            name=name,
            group=group,
            dir=str(path),
            config=config,
        )

    def scalar(self, key: str, value: float, step: int) -> None:
        """Log one number."""
        self.run.log({key: value}, step=step)

    def video(self, key: str, path: Path, fps: float, step: int) -> None:
        """Log a written video file (W&B reads GIF and MP4 files by path)."""
        self.run.log({key: self._wandb.Video(str(path), fps=max(1, int(round(fps))))}, step=step)

    def close(self) -> None:
        """Finish the W&B run (a resumed run reopens it by id)."""
        self.run.finish()
