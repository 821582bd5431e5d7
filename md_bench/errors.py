"""User mistakes and damaged files as exceptions, and the exit codes every command shares.

The CLI prints a ``UserError`` on one line (``md-bench: error: ...``) and exits with ``EXIT_USER_ERROR``.
``md-bench run``, the sweep worker and the sweep itself end with the same codes, so a script can tell a
finished run from an interrupted one: ``md-bench run ... && next`` does not go on after a Ctrl-C.
"""

from pathlib import Path

__all__ = [
    "EXIT_BUSY",
    "EXIT_DONE",
    "EXIT_FAILED",
    "EXIT_STOPPED",
    "EXIT_USER_ERROR",
    "DamagedFile",
    "UserError",
    "first_line",
]

EXIT_DONE = 0  # finished (now or before)
EXIT_FAILED = 1  # the run failed (a non-finite loss, a crash); run.json says why
EXIT_USER_ERROR = 2  # a bad name or value, or a damaged file; nothing was trained
EXIT_BUSY = 73  # another live process holds the run's lock; nothing was done (the worker's own code)
EXIT_STOPPED = 75  # stopped by a signal after writing a checkpoint; rerun the same command to resume


class UserError(Exception):
    """A mistake in what the user asked for (a name, a value, a path), not a bug.

    The message is one line saying what was wrong and what is allowed.
    """


class DamagedFile(UserError):
    """A file md-bench wrote is unreadable or disagrees with the rest of its run directory.

    The message starts with the file, so the user knows what to restore: ``FILE: what is wrong; remedy``.
    """

    def __init__(self, path: Path | str, problem: str, remedy: str = ""):
        self.path, self.problem = Path(path), problem
        super().__init__(f"{path}: {problem}" + (f"; {remedy}" if remedy else ""))


def first_line(error: BaseException) -> str:
    """An exception as a short phrase for an error line (its first line, or its type when it has none)."""
    text = str(error).strip()
    return text.splitlines()[0] if text else type(error).__name__
