"""The Three-Ring simulator: a pymunk ball between static circular walls, pulled to its ring's centre line.

Each ring is a local attractor (paper, Sec. "Visualizing ACI: The Three-Ring Manifold Case Study"): a
radial spring force toward the centre line of the ring the ball lies in, applied as a pymunk force on the
body. Its pull at the ring's edge (``ATTRACTOR_STIFFNESS`` x half the ring width = 1.2 N) is half the
largest push of one action component (``MAX_FORCE``), so a directed push passes a gateway, while under
i.i.d. uniform actions the radial spread is about 0.02 m, so the edge (0.12 m out) is about 5.5 standard
deviations away.
"""

from __future__ import annotations

import math
from itertools import pairwise

import pymunk

from md_envs.three_ring.geometry import RingGeometry

__all__ = [
    "ATTRACTOR_STIFFNESS",
    "BALL_MASS",
    "DRAG_RATE",
    "DT",
    "MAX_FORCE",
    "SEGMENTS_PER_TURN",
    "SUBSTEPS",
    "RingDynamics",
]

#: Stiffness of each ring's radial attractor [N/m]: force = -k (r - r_centre) toward the centre line.
ATTRACTOR_STIFFNESS = 10.0
#: Linear drag rate [1/s]: without forces the velocity decays as exp(-DRAG_RATE t) (pymunk space damping).
DRAG_RATE = 10.0
#: Force [N] of one action component at |a_i| = 1; the action (a_x, a_y) pushes with MAX_FORCE * a.
MAX_FORCE = 2.4
#: Mass of the ball [kg].
BALL_MASS = 1.0
#: Duration of one env step [s] (20 steps per second).
DT = 0.05
#: pymunk steps per env step; one is enough: the ball moves at most 3 cm per step (speed <= 0.59 m/s),
#: less than its radius, so it cannot tunnel through a wall.
SUBSTEPS = 1
#: Wall segments per full turn of a wall circle (each wall is a polyline of pymunk segments).
SEGMENTS_PER_TURN = 64
#: Overlap [m] pymunk tolerates between ball and wall before pushing them apart.
_COLLISION_SLOP = 0.001


class RingDynamics:
    """One ball in a static pymunk space of walls; forces are set per step, drag acts in pymunk.

    pymunk keeps state that its API neither shows nor pickles (a body's position-correction velocity,
    left over from the last wall contact), so a reset builds a new ball, and a pickled copy re-simulates
    the episode from its start with the same actions: both are then exact, wall contacts included.
    """

    def __init__(self, geometry: RingGeometry, stiffness: float = ATTRACTOR_STIFFNESS):
        if not stiffness > 0:
            raise ValueError(f"attractor stiffness must be > 0 N/m, got {stiffness!r}")
        self.geometry = geometry
        self.stiffness = float(stiffness)
        """Radial spring constant [N/m] of every ring's attractor."""
        self._centres = geometry.centre_radii
        self._r1_sq = geometry.wall_radii[1] ** 2
        self._r2_sq = geometry.wall_radii[2] ** 2
        self._space = pymunk.Space()
        self._space.damping = math.exp(-DRAG_RATE)  # fraction of velocity kept per second
        self._space.collision_slop = _COLLISION_SLOP
        self._space.add(*_wall_segments(self._space.static_body, geometry))
        self._body: pymunk.Body | None = None
        self._ball: pymunk.Circle | None = None
        self._start = (geometry.centre_radii[0], 0.0)
        self._actions: list[tuple[float, float]] = []
        self.reset(*self._start)

    def reset(self, x: float, y: float) -> None:
        """Put a new ball at rest at (x, y) [m]; nothing of the previous ball's contacts survives."""
        if self._body is not None:
            self._space.remove(self._body, self._ball)
        radius = self.geometry.ball_radius
        self._body = pymunk.Body(BALL_MASS, pymunk.moment_for_circle(BALL_MASS, 0.0, radius))
        self._body.position = (x, y)
        self._ball = pymunk.Circle(self._body, radius)
        self._ball.elasticity = 0.0
        self._ball.friction = 0.0
        self._space.add(self._body, self._ball)
        self._start = (x, y)
        self._actions.clear()

    def set_velocity(self, vx: float, vy: float) -> None:
        """Give the ball a velocity [m/s] (analyses replaying a logged state; episodes start at rest)."""
        self._body.velocity = (vx, vy)

    def ring(self, x: float, y: float) -> int:
        """Ring index (1..3) of a ball centred at (x, y), by radius (the walls sit on the ring borders)."""
        r_sq = x * x + y * y
        return 1 if r_sq < self._r1_sq else (2 if r_sq < self._r2_sq else 3)

    def step(self, ax: float, ay: float) -> tuple[float, float, float, float]:
        """Advance one env step under action (ax, ay) in [-1, 1]; returns (x, y, vx, vy) [m, m/s]."""
        body, space = self._body, self._space
        self._actions.append((ax, ay))
        for _ in range(SUBSTEPS):
            x, y = body.position
            r = math.sqrt(x * x + y * y)
            pull = -self.stiffness * (r - self._centres[self.ring(x, y) - 1]) / r
            body.force = (MAX_FORCE * ax + pull * x, MAX_FORCE * ay + pull * y)
            space.step(DT / SUBSTEPS)
        x, y = body.position
        vx, vy = body.velocity
        return x, y, vx, vy

    @property
    def state(self) -> tuple[float, float, float, float]:
        """(x, y, vx, vy) of the ball [m, m/s]."""
        x, y = self._body.position
        vx, vy = self._body.velocity
        return x, y, vx, vy

    def __getstate__(self) -> dict:
        return {"geometry": self.geometry, "stiffness": self.stiffness, "start": self._start,
                "actions": list(self._actions)}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["geometry"], state["stiffness"])
        self.reset(*state["start"])
        for ax, ay in state["actions"]:
            self.step(ax, ay)


def _wall_segments(static_body: pymunk.Body, geometry: RingGeometry) -> list[pymunk.Segment]:
    """The walls as polylines of segments whose vertices lie on the wall circles; gateways are the gaps."""
    segments = []
    for radius, start, extent in geometry.wall_arcs():
        n = max(2, math.ceil(SEGMENTS_PER_TURN * extent / (2 * math.pi)))
        points = [
            (radius * math.cos(start + extent * i / n), radius * math.sin(start + extent * i / n))
            for i in range(n + 1)
        ]
        for a, b in pairwise(points):
            seg = pymunk.Segment(static_body, a, b, geometry.wall_half_thickness)
            seg.elasticity = 0.0
            seg.friction = 0.0
            segments.append(seg)
    return segments
