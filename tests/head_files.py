"""Committed files as git's HEAD has them (what a fresh clone gets), for tests of committed results."""

import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def git(*args: str) -> bytes:
    """Output of a git command in the repository."""
    return subprocess.run(["git", "-C", str(REPO), *args], check=True, capture_output=True).stdout


def head_names(prefix: str) -> list[str]:
    """Paths of the files under ``prefix`` in HEAD (empty outside a git checkout)."""
    try:
        return git("ls-tree", "-r", "--name-only", "HEAD", prefix).decode().split()
    except (OSError, subprocess.CalledProcessError):
        return []


def checkout_head(prefix: str, to: Path, strip: str = "") -> list[Path]:
    """Write HEAD's files under ``prefix`` below ``to`` (their paths less ``strip``); the paths written."""
    written = []
    for name in head_names(prefix):
        path = to / (Path(name).relative_to(strip) if strip else Path(name))
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(git("show", f"HEAD:{name}"))
        written.append(path)
    return written
