"""Agents by name: ``get(algo) -> (AgentClass, ConfigClass)`` (docs/architecture.md, "Agents")."""

from __future__ import annotations

from md_bench.agents.base import Agent, PolicyState
from md_bench.agents.dreamerv2 import DreamerV2, DreamerV2Config
from md_bench.agents.dreamerv3 import DreamerV3, DreamerV3Config
from md_bench.agents.mind_dreamer import VARIANTS, MindDreamer, MindDreamerConfig, variant_config
from md_bench.agents.oracle_starts import DreamerV3CoverageConfig, DreamerV3Starts, DreamerV3StartsConfig
from md_bench.agents.plan2explore import Plan2Explore, Plan2ExploreConfig, Plan2ExploreV3Config
from md_bench.errors import UserError

__all__ = [
    "ALGOS", "Agent", "DreamerV2", "DreamerV2Config", "DreamerV3", "DreamerV3Config", "MindDreamer",
    "MindDreamerConfig", "Plan2Explore", "Plan2ExploreConfig", "Plan2ExploreV3Config", "PolicyState", "get",
]

_REGISTRY: dict[str, tuple[type, type]] = {
    "dreamerv3": (DreamerV3, DreamerV3Config),
    "dreamerv2": (DreamerV2, DreamerV2Config),
    "plan2explore": (Plan2Explore, Plan2ExploreConfig),  # Sekar et al. on V2 (danijar/dreamerv2 expl.py)
    "plan2explore_v3": (Plan2Explore, Plan2ExploreV3Config),  # danijar/dreamerv3 2023: V3, extr + 0.1 disag
    # The Three-Ring study's oracle ladder (agents/oracle_starts.py): starts placed by true position.
    "dreamerv3_oracle": (DreamerV3Starts, DreamerV3StartsConfig),
    "dreamerv3_coverage": (DreamerV3Starts, DreamerV3CoverageConfig),
}
# Mind Dreamer and its variants (horizons md_h5/10/15, ablations md_no_rvf/ruf/mf, the paper-literal
# md_literal, the ladder arms md_identity_g and md_online_psi, md_guarded, the placebo md_no_gen): one agent,
# other presets.
_REGISTRY.update({name: (MindDreamer, variant_config(name, **changes) if changes else MindDreamerConfig)
                  for name, changes in VARIANTS.items()})
ALGOS = tuple(_REGISTRY)


def get(algo: str) -> tuple[type, type]:
    """The agent class and its config class for ``algo``; UserError naming the known algos otherwise."""
    if algo not in _REGISTRY:
        raise UserError(f"unknown algo {algo!r}; known: {', '.join(ALGOS)}")
    return _REGISTRY[algo]
