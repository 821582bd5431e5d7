"""A scripted expert: ride the centre line round to the next gateway, then push straight through it.

It is the upper bound of the case study (paper, Sec. "Visualizing ACI"): the first hitting times of rings
2 and 3 that a policy knowing the geometry reaches.
"""

from __future__ import annotations

import math

import numpy as np

from md_envs.three_ring.geometry import RingGeometry

__all__ = ["expert_action"]

_ALIGN = 0.5  # fraction of a gateway's half angle within which the expert pushes out instead of travelling
_RADIAL_GAIN = 40.0  # action per metre of radial error
_ANGLE_GAIN = 40.0  # action per metre of arc still to travel
_VELOCITY_GAIN = 2.0  # action per m/s, damps overshoot


def expert_action(position: np.ndarray, velocity: np.ndarray, geometry: RingGeometry) -> np.ndarray:
    """Action in [-1, 1]^2 that carries a ball at ``position`` [m] with ``velocity`` [m/s] to ring 3."""
    x, y = float(position[0]), float(position[1])
    vx, vy = float(velocity[0]), float(velocity[1])
    r = math.hypot(x, y)
    cos_t, sin_t = x / r, y / r
    v_radial = vx * cos_t + vy * sin_t
    v_tangent = -vx * sin_t + vy * cos_t
    ring = int(geometry.ring_of((x, y)))
    centre = geometry.centre_radii[ring - 1]
    radial = _RADIAL_GAIN * (centre - r) - _VELOCITY_GAIN * v_radial
    tangent = -_VELOCITY_GAIN * v_tangent
    if ring < geometry.n_rings:
        gate = ring - 1
        ahead = math.remainder(geometry.gateway_angles[gate] - math.atan2(y, x), 2 * math.pi)
        if abs(ahead) <= _ALIGN * geometry.gateway_half_angle(gate):
            radial = 1.0  # at the gateway: push out, keep centred in the opening
            tangent += _ANGLE_GAIN * ahead * r
        else:
            tangent += math.copysign(1.0, ahead) * min(1.0, _ANGLE_GAIN * abs(ahead) * r)
    ax = radial * cos_t - tangent * sin_t
    ay = radial * sin_t + tangent * cos_t
    scale = max(1.0, abs(ax), abs(ay))  # shrink into the box, keeping the direction
    return np.array([ax / scale, ay / scale], dtype=np.float32)
