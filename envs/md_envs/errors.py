"""Errors raised for user mistakes in environment names and options."""

from __future__ import annotations

from collections.abc import Iterable

__all__ = ["MissingExtraError", "UnknownEnvError"]


class UnknownEnvError(ValueError):
    """A name (task, suite, observation type, ...) that md_envs does not know.

    The message is one line: what was wrong and what is allowed, so a CLI can print it as is.
    """

    def __init__(self, kind: str, name: str, allowed: Iterable[str]):
        self.kind, self.name, self.allowed = kind, name, tuple(allowed)
        super().__init__(f"unknown {kind} {name!r}; allowed: {', '.join(self.allowed)}")


class MissingExtraError(ImportError):
    """An optional part of md_envs used where the extra that installs its dependencies is missing.

    ``pip install ./envs`` leaves out what only some envs need (dm_control for DMC20); the one-line message
    names the missing module and the extra that brings it.
    """

    def __init__(self, what: str, extra: str, missing: str | None):
        self.what, self.extra = what, extra
        super().__init__(
            f"{what} need {missing or 'a module'}, which is not installed: install md-envs with its "
            f"{extra!r} extra (pip install './envs[{extra}]' in the md-bench checkout)",
            name=missing,
        )
