"""Agents by name: ``get(algo) -> (AgentClass, ConfigClass)`` (docs/architecture.md, "Agents")."""

from __future__ import annotations

from md_bench.agents.base import Agent, PolicyState
from md_bench.agents.dreamerv3 import DreamerV3, DreamerV3Config
from md_bench.errors import UserError

__all__ = ["ALGOS", "Agent", "DreamerV3", "DreamerV3Config", "PolicyState", "get"]

_REGISTRY: dict[str, tuple[type, type]] = {
    "dreamerv3": (DreamerV3, DreamerV3Config),
}
ALGOS = tuple(_REGISTRY)


def get(algo: str) -> tuple[type, type]:
    """The agent class and its config class for ``algo``; UserError naming the known algos otherwise."""
    if algo not in _REGISTRY:
        raise UserError(f"unknown algo {algo!r}; known: {', '.join(ALGOS)}")
    return _REGISTRY[algo]
