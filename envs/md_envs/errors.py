"""Errors raised for user mistakes in environment names and options."""

from __future__ import annotations

from collections.abc import Iterable

__all__ = ["UnknownEnvError"]


class UnknownEnvError(ValueError):
    """A name (task, suite, observation type, ...) that md_envs does not know.

    The message is one line: what was wrong and what is allowed, so a CLI can print it as is.
    """

    def __init__(self, kind: str, name: str, allowed: Iterable[str]):
        self.kind, self.name, self.allowed = kind, name, tuple(allowed)
        super().__init__(f"unknown {kind} {name!r}; allowed: {', '.join(self.allowed)}")
