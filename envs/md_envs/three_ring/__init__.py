"""The Three-Ring environment: a pymunk ball on three coaxial ring attractors (paper, Sec. "Visualizing ACI").

``md_envs.three_ring:ThreeRingEnv`` is the entry point of ``md_envs/ThreeRing-v0`` and its variants.
"""

from md_envs.three_ring.env import ThreeRingEnv
from md_envs.three_ring.expert import expert_action
from md_envs.three_ring.geometry import RingGeometry

__all__ = ["RingGeometry", "ThreeRingEnv", "expert_action"]
