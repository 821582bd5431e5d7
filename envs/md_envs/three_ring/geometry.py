"""Where the Three-Ring walls, gateways and centre lines lie, in field units (metres).

The paper's case study (Sec. "Visualizing ACI: The Three-Ring Manifold Case Study") needs a manifold
whose geometry is known, so plots can draw it under imagination start states. Everything a plot needs
is in one frozen record, ``RingGeometry``; the simulator and the painter read the same record.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import pairwise

import numpy as np

__all__ = [
    "BALL_RADIUS",
    "FIELD_HALF_SIZE",
    "GATEWAY_ANGLES",
    "GATEWAY_WIDTH",
    "WALL_HALF_THICKNESS",
    "WALL_RADII",
    "RingGeometry",
]

#: Half the side of the square field [m]: the field is [-1, 1] x [-1, 1], origin at the ring axis, y up.
FIELD_HALF_SIZE = 1.0
#: Radii of the four circular walls [m]: ring k (1..3) is the annulus between walls k-1 and k.
WALL_RADII = (0.22, 0.46, 0.70, 0.94)
#: Half the thickness of a wall [m] (the radius of its pymunk segments).
WALL_HALF_THICKNESS = 0.015
#: Radius of the ball [m].
BALL_RADIUS = 0.07
#: Centre angles [rad, counter-clockwise from +x] of the openings in wall 1 (ring 1 -> 2) and wall 2
#: (ring 2 -> 3). They lie on opposite sides, so reaching ring 3 means travelling half-way round ring 2;
#: 22.5 degrees keeps both off the axes and diagonals, where saturated constant actions would push.
GATEWAY_ANGLES = (math.pi / 8, math.pi / 8 + math.pi)
#: Arc length of each opening [m], measured on its wall's circle between the two wall end points.
GATEWAY_WIDTH = 0.24


@dataclass(frozen=True)
class RingGeometry:
    """The rings, walls and gateways of the field; hashable, so renderers can cache per geometry."""

    wall_radii: tuple[float, float, float, float] = WALL_RADII
    """Radii of the four walls [m], innermost first."""
    gateway_angles: tuple[float, float] = GATEWAY_ANGLES
    """Centre angles [rad] of the openings in walls 1 and 2 (ring 1 -> 2, ring 2 -> 3)."""
    gateway_width: float = GATEWAY_WIDTH
    """Arc length [m] of each opening on its wall's circle."""
    wall_half_thickness: float = WALL_HALF_THICKNESS
    """Half the wall thickness [m]."""
    ball_radius: float = BALL_RADIUS
    """Radius of the ball [m]."""
    field_half_size: float = FIELD_HALF_SIZE
    """Half the side of the square field [m]."""

    def __post_init__(self) -> None:
        radii = self.wall_radii
        if len(radii) != 4 or any(b <= a for a, b in pairwise(radii)) or radii[0] <= 0:
            raise ValueError(f"wall_radii must be 4 increasing positive radii, got {radii}")
        if radii[-1] + self.wall_half_thickness > self.field_half_size:
            raise ValueError(
                f"the outer wall ({radii[-1]} m) must lie inside the field ({self.field_half_size} m)"
            )
        if not 0 < self.gateway_width < math.pi * radii[1]:
            raise ValueError(
                f"gateway_width must be > 0 m and leave part of wall 1 standing "
                f"(< {math.pi * radii[1]:.2f} m), got {self.gateway_width!r}"
            )

    @property
    def n_rings(self) -> int:
        """Number of rings (3)."""
        return len(self.wall_radii) - 1

    @property
    def centre_radii(self) -> tuple[float, ...]:
        """Radius [m] of each ring's centre line, where its attractor pulls the ball."""
        r = self.wall_radii
        return tuple(0.5 * (r[k] + r[k + 1]) for k in range(self.n_rings))

    def gateway_half_angle(self, gateway: int) -> float:
        """Half the angular width [rad] of the opening of gateway 0 (ring 1 -> 2) or 1 (ring 2 -> 3)."""
        return 0.5 * self.gateway_width / self.wall_radii[gateway + 1]

    def wall_arcs(self) -> tuple[tuple[float, float, float], ...]:
        """Each wall as ``(radius, start angle, angular extent)``; a closed wall has extent 2 pi."""
        arcs = [(self.wall_radii[0], 0.0, 2 * math.pi)]
        for g, angle in enumerate(self.gateway_angles):
            half = self.gateway_half_angle(g)
            arcs.append((self.wall_radii[g + 1], angle + half, 2 * math.pi - 2 * half))
        arcs.append((self.wall_radii[-1], 0.0, 2 * math.pi))
        return tuple(arcs)

    def ring_of(self, position: np.ndarray) -> np.ndarray:
        """Ring index (1..3) of positions ``[..., 2]`` in metres, by the radius of the ball's centre."""
        r = np.hypot(*np.moveaxis(np.asarray(position, dtype=np.float64), -1, 0))
        return 1 + (r >= self.wall_radii[1]).astype(np.int64) + (r >= self.wall_radii[2]).astype(np.int64)

    def to_pixel(self, position: np.ndarray, size: int) -> np.ndarray:
        """Map positions ``[..., 2]`` in metres to ``[..., 2]`` (column, row) pixel coordinates.

        Continuous coordinates of a ``size x size`` top view: pixel (i, j) covers rows [i, i + 1) and
        columns [j, j + 1); row 0 is the top (largest y), so ``plt.imshow(img); plt.plot(col, row)`` lines up.
        """
        p = np.asarray(position, dtype=np.float64)
        scale = size / (2.0 * self.field_half_size)
        col = (p[..., 0] + self.field_half_size) * scale
        row = (self.field_half_size - p[..., 1]) * scale
        return np.stack([col, row], axis=-1)
