"""The run lock: exclusive, visible to status, and never held by a dead process."""

import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from md_bench.launch.lock import LOCK_INFO, RunLock, RunLocked, holder


def test_one_holder_at_a_time_and_status_sees_it(tmp_path):
    first, second = RunLock(tmp_path / "run", patience_s=0), RunLock(tmp_path / "run", patience_s=0)
    assert holder(tmp_path / "run") is None
    assert first.acquire()
    assert not second.acquire(), "a second open of the lock file must not get it (flock is per open file)"
    found = holder(tmp_path / "run")
    assert (found.host, found.pid) == (socket.gethostname(), os.getpid())
    with pytest.raises(RunLocked, match=f"is being trained by {socket.gethostname()}:{os.getpid()}"):
        with second:
            pass
    first.release()
    assert holder(tmp_path / "run") is None
    assert json.loads((tmp_path / "run" / LOCK_INFO).read_text())["released"] is True
    with second:
        assert holder(tmp_path / "run") is not None
    assert holder(tmp_path / "run") is None


def test_heartbeat_refreshes_the_info(tmp_path):
    lock = RunLock(tmp_path / "run", heartbeat_s=0.05)
    assert lock.acquire()
    first = json.loads((tmp_path / "run" / LOCK_INFO).read_text())["heartbeat"]
    time.sleep(0.3)
    later = json.loads((tmp_path / "run" / LOCK_INFO).read_text())["heartbeat"]
    lock.release()
    assert later > first


def test_a_process_killed_with_sigkill_holds_nothing(tmp_path):
    code = ("import sys, time; from md_bench.launch.lock import RunLock; "
            "assert RunLock(sys.argv[1]).acquire(); print('held', flush=True); time.sleep(60)")
    proc = subprocess.Popen([sys.executable, "-c", code, str(tmp_path / "run")], stdout=subprocess.PIPE,
                            text=True)
    try:
        assert proc.stdout.readline().strip() == "held"
        assert holder(tmp_path / "run").pid == proc.pid
        assert not RunLock(tmp_path / "run", patience_s=0).acquire()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert holder(tmp_path / "run") is None, "the kernel drops a dead holder's flock"
    lock = RunLock(tmp_path / "run", patience_s=0)
    assert lock.acquire()
    lock.release()


def _claim(run_dir, host, age_s, released=False):
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "lock").touch()
    now = time.time()
    info = {"host": host, "pid": 4321, "since": now - age_s, "heartbeat": now - age_s, "released": released,
            "token": "x"}
    (run_dir / LOCK_INFO).write_text(json.dumps(info))


def test_a_fresh_claim_from_another_host_counts_when_flock_cannot_see_it(tmp_path):
    """The NFS fallback: flock succeeds here, but another host's heartbeat is younger than stale_s."""
    _claim(tmp_path / "run", "other-node", age_s=10)
    assert holder(tmp_path / "run", stale_s=300).describe() == "other-node:4321"
    assert not RunLock(tmp_path / "run", stale_s=300, patience_s=0).acquire()
    _claim(tmp_path / "run", "other-node", age_s=400)
    assert holder(tmp_path / "run", stale_s=300) is None, "a holder that stopped beating is dead"
    _claim(tmp_path / "run", "other-node", age_s=10, released=True)
    assert holder(tmp_path / "run", stale_s=300) is None
    _claim(tmp_path / "run", socket.gethostname(), age_s=10)
    assert holder(tmp_path / "run") is None, "on this host flock alone decides"
    lock = RunLock(tmp_path / "run", patience_s=0)
    assert lock.acquire()
    lock.release()


def test_discard_removes_what_a_failed_start_made_and_keeps_anything_else(tmp_path):
    lock = RunLock(tmp_path / "a" / "b" / "run", patience_s=0)
    assert lock.acquire()
    lock.discard()
    assert not (tmp_path / "a").exists(), "the directories the lock made are gone again"
    (tmp_path / "kept").mkdir()
    (tmp_path / "kept" / "launch.log").write_text("a sweep's log\n")
    lock = RunLock(tmp_path / "kept", patience_s=0)
    assert lock.acquire()
    lock.discard()
    assert [p.name for p in (tmp_path / "kept").iterdir()] == ["launch.log"]


def test_a_lock_file_its_holder_deleted_is_never_held_by_two(tmp_path, monkeypatch):
    """A process that opened the lock file just before a discard deleted it must not hold a run."""
    run = tmp_path / "run"
    first = RunLock(run, patience_s=0)
    assert first.acquire()
    stale = os.open(run / "lock", os.O_RDWR)  # opened by a second process a moment before the discard
    first.discard()
    real_open, opened = os.open, []

    def racing_open(path, flags, mode=0o777):
        if not opened:
            opened.append(path)
            return stale  # its open happened before the unlink: it gets the deleted file
        return real_open(path, flags, mode)

    monkeypatch.setattr(os, "open", racing_open)
    second = RunLock(run, patience_s=0)
    assert second.acquire()
    monkeypatch.setattr(os, "open", real_open)
    assert holder(run) is not None, "the lock it holds is the file the path names"
    assert not RunLock(run, patience_s=0).acquire()
    second.release()
