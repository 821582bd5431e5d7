"""run.json ``code``: the commit and whether it had changes, else the package version; never an error."""

import subprocess

import pytest

from md_bench import provenance


def _git(root, *args):
    return subprocess.run(["git", "-C", str(root), "-c", "user.name=t", "-c", "user.email=t@t", *args],
                          check=True, capture_output=True, text=True).stdout.strip()


@pytest.fixture
def checkout(tmp_path):
    _git(tmp_path, "init", "-q")
    (tmp_path / "tracked.py").write_text("x = 1\n")
    _git(tmp_path, "add", "tracked.py")
    _git(tmp_path, "commit", "-q", "-m", "one")
    return tmp_path


def test_a_clean_checkout_gives_its_commit_and_dirty_false(checkout):
    (checkout / "untracked.txt").write_text("results are not code\n")  # untracked files do not count
    code = provenance.code_version(checkout)
    assert code["commit"] == _git(checkout, "rev-parse", "HEAD") and code["dirty"] is False
    assert code["version"] == provenance._package_version()


def test_a_changed_tracked_file_makes_it_dirty(checkout):
    (checkout / "tracked.py").write_text("x = 2\n")
    assert provenance.code_version(checkout)["dirty"] is True


@pytest.mark.parametrize("failure", [FileNotFoundError("git"), subprocess.TimeoutExpired("git", 5.0)])
def test_no_git_or_a_slow_one_gives_the_package_version_alone(checkout, monkeypatch, failure):
    def run(*args, **kwargs):
        raise failure

    monkeypatch.setattr(provenance.subprocess, "run", run)
    assert provenance.code_version(checkout) == {"commit": None, "dirty": None,
                                                 "version": provenance._package_version()}


def test_outside_a_checkout_git_is_not_asked(tmp_path, monkeypatch):
    asked = []
    monkeypatch.setattr(provenance.subprocess, "run", lambda *a, **k: asked.append(a))
    assert provenance.code_version(tmp_path)["commit"] is None and not asked
