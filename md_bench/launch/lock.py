"""One lock per run directory, so that two sweeps never train the same run at once.

The lock is ``fcntl.flock`` on ``<run dir>/lock``: the kernel drops it when its holder exits, however it
exits (``kill -9`` included), so a dead process never holds a run. The holder writes who it is (host, pid,
start time) and a heartbeat every ``heartbeat_s`` seconds to ``<run dir>/lock.json``, which ``md-bench
status`` shows.

NFS: Linux NFS clients turn ``flock`` into NFS byte-range locks, which exclude processes on every client,
unless the share is mounted with ``nolock`` or ``local_lock=flock``/``all``; then ``flock`` only excludes
processes on the same host. As a fallback a run whose ``lock.json`` names another host with a heartbeat
younger than ``stale_s`` counts as held even when ``flock`` succeeds; a holder on another host that died
stops beating and its claim goes stale after ``stale_s``. (Two hosts that claim the same free run within
the same instant on such a mount can still both win; keep one sweep per results directory there.)

The lock file is deleted only by a holder whose run never started (``discard``: a start that failed
leaves no phantom directory). A process that locked the file just as it was deleted finds, after locking,
that the path no longer names the file it holds, and tries again; so two processes never both hold a run.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import socket
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from md_bench.errors import UserError
from md_bench.training.run_dir import LOCK_FILE, LOCK_INFO, RunDir, atomic_write_text

__all__ = ["LOCK_FILE", "LOCK_INFO", "Holder", "RunLock", "RunLocked", "holder"]

HEARTBEAT_S = 30.0
STALE_S = 300.0


@dataclass(frozen=True)
class Holder:
    """Who holds (or last held) a run."""

    host: str
    pid: int
    since: float
    heartbeat: float

    def describe(self) -> str:
        """``host:pid``, what status prints."""
        return f"{self.host}:{self.pid}"


def _read_info(run_dir: Path) -> dict[str, Any]:
    try:
        return json.loads((Path(run_dir) / LOCK_INFO).read_text())
    except (OSError, ValueError):
        return {}


def _holder_from(info: dict[str, Any]) -> Holder | None:
    try:
        return Holder(str(info["host"]), int(info["pid"]), float(info["since"]), float(info["heartbeat"]))
    except (KeyError, TypeError, ValueError):
        return None


def _remote_claim(info: dict[str, Any], stale_s: float, now: float) -> Holder | None:
    """A live claim by a process on another host (the fallback for NFS without working ``flock``)."""
    found = _holder_from(info)
    if found is None or info.get("released") or found.host == socket.gethostname():
        return None
    return found if now - found.heartbeat < stale_s else None


def holder(run_dir: Path, stale_s: float = STALE_S) -> Holder | None:
    """The process holding ``run_dir`` now, or None when the run is free.

    ``Holder`` is built from ``lock.json``; a held lock whose info is unreadable gives host ``?`` and pid 0.
    """
    path = Path(run_dir) / LOCK_FILE
    if not path.exists():
        return None
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return _holder_from(_read_info(run_dir)) or Holder("?", 0, 0.0, 0.0)
    except OSError:  # no flock on this file system: only the heartbeat tells
        pass
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)
    return _remote_claim(_read_info(run_dir), stale_s, time.time())


class RunLocked(UserError):
    """The run is held by another live process (a user error: the CLI prints it on one line)."""


class RunLock:
    """Exclusive, non-blocking lock on one run directory; a context manager once acquired.

    Acquiring retries for ``patience_s`` so that a ``status`` probe that holds the lock for a moment is
    not mistaken for a running holder.
    """

    def __init__(self, run_dir: Path, heartbeat_s: float = HEARTBEAT_S, stale_s: float = STALE_S,
                 patience_s: float = 2.0):
        self.run_dir = Path(run_dir)
        self.heartbeat_s, self.stale_s, self.patience_s = heartbeat_s, stale_s, patience_s
        self._fd: int | None = None
        self._token = uuid.uuid4().hex
        self._since = 0.0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._created: list[Path] = []  # directories acquire made, deepest first (discard removes them)

    @property
    def held(self) -> bool:
        """Whether this object holds the lock."""
        return self._fd is not None

    def acquire(self) -> bool:
        """Take the lock if no live process holds it; False otherwise (only the lock file is created)."""
        missing = [d for d in (self.run_dir, *self.run_dir.parents) if not d.exists()]
        deadline = time.monotonic() + self.patience_s
        while True:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            try:
                fd = os.open(self.run_dir / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
            except FileNotFoundError:  # another holder's discard removed the directory just now
                continue
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                if time.monotonic() >= deadline:
                    return False
                time.sleep(0.1)
                continue
            except OSError as error:
                if error.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.EINVAL):
                    os.close(fd)
                    raise
            if not _still_named(fd, self.run_dir / LOCK_FILE):  # discarded by its holder meanwhile
                os.close(fd)
                continue
            break
        self._created = missing
        if _remote_claim(_read_info(self.run_dir), self.stale_s, time.time()) is not None:
            os.close(fd)
            return False
        self._fd, self._since = fd, time.time()
        self._write_info(released=False)
        if _read_info(self.run_dir).get("token") != self._token:  # lost a race on a lock-less file system
            self._fd = None
            os.close(fd)
            return False
        self._stop.clear()
        self._thread = threading.Thread(target=self._beat, name="run-lock-heartbeat", daemon=True)
        self._thread.start()
        return True

    def _write_info(self, released: bool) -> None:
        now = time.time()
        info = {"host": socket.gethostname(), "pid": os.getpid(), "since": self._since, "heartbeat": now,
                "released": released, "token": self._token}
        atomic_write_text(self.run_dir / LOCK_INFO, json.dumps(info, sort_keys=True) + "\n")

    def _beat(self) -> None:
        while not self._stop.wait(self.heartbeat_s):
            try:
                self._write_info(released=False)
            except OSError:  # a full or vanished disk must not kill the run; the next beat retries
                pass

    def release(self) -> None:
        """Mark the info released and drop the lock (a no-op when not held)."""
        if self._fd is None:
            return
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        try:
            self._write_info(released=True)
        finally:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def discard(self) -> None:
        """Release, deleting the lock files and the directories ``acquire`` made if nothing else is there.

        For a start that failed before the run wrote anything, so that no phantom run directory is left.
        """
        if self._fd is None:
            return
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        for name in (LOCK_INFO, LOCK_FILE):  # deleted while still held: see _still_named
            (self.run_dir / name).unlink(missing_ok=True)
        fcntl.flock(self._fd, fcntl.LOCK_UN)
        os.close(self._fd)
        self._fd = None
        for folder in self._created:
            try:
                folder.rmdir()
            except OSError:  # not empty (a sweep's launch.log, another run): keep it and what is above
                break

    def __enter__(self) -> RunLock:
        if not self.held and not self.acquire():
            found = holder(self.run_dir, self.stale_s)
            who = found.describe() if found else "another process"
            raise RunLocked(f"{self.run_dir} is being trained by {who}; wait for it, or use another --out")
        return self

    def __exit__(self, exc_type: Any, *exc: Any) -> None:
        if exc_type is not None and not RunDir(self.run_dir).exists():
            self.discard()  # the run never started: leave nothing behind
        else:
            self.release()


def _still_named(fd: int, path: Path) -> bool:
    """Whether ``path`` is still the file open as ``fd`` (not deleted, not replaced)."""
    try:
        return os.stat(path).st_ino == os.fstat(fd).st_ino
    except FileNotFoundError:
        return False
