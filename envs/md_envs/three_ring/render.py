"""Top-view images of the field drawn with numpy: a cached static background plus one ball sprite per step.

The background (floors coloured by ring, walls with their gateways) is drawn once per (geometry, size)
and shared read-only. Each step copies it and blends an anti-aliased ball sprite, chosen from sprites
precomputed at sub-pixel offsets, into a small patch, so a 64 x 64 frame costs a few microseconds.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from md_envs.three_ring.geometry import RingGeometry

__all__ = ["BALL_COLOUR", "FLOOR_COLOURS", "OUTSIDE_COLOUR", "WALL_COLOUR", "Painter", "background"]

#: RGB of the field outside the rings (the hub and the corners).
OUTSIDE_COLOUR = (24, 24, 32)
#: RGB of the floors of rings 1, 2 and 3.
FLOOR_COLOURS = ((46, 68, 124), (38, 112, 78), (138, 108, 38))
#: RGB of the walls.
WALL_COLOUR = (214, 214, 214)
#: RGB of the ball.
BALL_COLOUR = (240, 56, 56)
_SUPERSAMPLE = 4  # samples per pixel side for anti-aliasing
_SUBPIXEL = 4  # sprite offsets per pixel side


def _pixel_samples(size: int, half: float, samples: int) -> tuple[np.ndarray, np.ndarray]:
    """World (x, y) of ``samples x samples`` points inside each pixel: arrays ``[size, size, S*S]``."""
    offsets = (np.arange(samples) + 0.5) / samples
    coords = (np.arange(size)[:, None] + offsets[None, :]).reshape(-1) * (2 * half / size)  # [size*S]
    x = (coords - half).reshape(size, samples)
    y = (half - coords).reshape(size, samples)
    xs = np.broadcast_to(x[None, :, None, :], (size, size, samples, samples))
    ys = np.broadcast_to(y[:, None, :, None], (size, size, samples, samples))
    return xs.reshape(size, size, -1), ys.reshape(size, size, -1)


@functools.lru_cache(maxsize=8)
def background(geometry: RingGeometry, size: int) -> np.ndarray:
    """The static ``[size, size, 3]`` uint8 top view (read-only), anti-aliased by supersampling."""
    x, y = _pixel_samples(size, geometry.field_half_size, _SUPERSAMPLE)
    r = np.hypot(x, y)
    theta = np.arctan2(y, x)
    radii = geometry.wall_radii
    colour = np.empty(r.shape + (3,), dtype=np.float64)
    colour[:] = OUTSIDE_COLOUR
    for k, floor in enumerate(FLOOR_COLOURS):
        colour[(r >= radii[k]) & (r < radii[k + 1])] = floor
    on_wall = np.zeros(r.shape, dtype=bool)
    for radius, start, extent in geometry.wall_arcs():
        inside_arc = np.mod(theta - start, 2 * math.pi) <= extent
        dist = np.where(inside_arc, np.abs(r - radius), np.inf)
        for end in (start, start + extent):  # rounded wall ends, as pymunk segments have
            dist = np.minimum(dist, np.hypot(x - radius * math.cos(end), y - radius * math.sin(end)))
        on_wall |= dist <= geometry.wall_half_thickness
    colour[on_wall] = WALL_COLOUR
    image = np.round(colour.mean(axis=2)).astype(np.uint8)
    image.setflags(write=False)
    return image


class Painter:
    """Draws the ball on the cached background at one image size."""

    def __init__(self, geometry: RingGeometry, size: int):
        self.geometry = geometry
        self.size = size
        self._background = background(geometry, size)
        self._scale = size / (2.0 * geometry.field_half_size)
        radius_px = geometry.ball_radius * self._scale
        self._half = math.ceil(radius_px)
        patch = 2 * self._half + 1
        # alpha[v, u, i, j]: coverage of patch pixel (i, j) by a ball whose centre sits at sub-pixel
        # offset ((u + 0.5) / SUBPIXEL, (v + 0.5) / SUBPIXEL) inside the patch's centre pixel.
        fine = 8
        t = (np.arange(patch * fine) + 0.5) / fine  # sample positions across the patch, in pixels
        centre = self._half + (np.arange(_SUBPIXEL) + 0.5) / _SUBPIXEL
        dy = t[None, None, :, None] - centre[:, None, None, None]
        dx = t[None, None, None, :] - centre[None, :, None, None]
        inside = (dx**2 + dy**2) <= radius_px**2  # [v, u, patch*fine, patch*fine]
        alpha = inside.reshape(_SUBPIXEL, _SUBPIXEL, patch, fine, patch, fine).mean(axis=(3, 5))
        self._keep = (1.0 - alpha)[..., None].astype(np.float32)  # [v, u, P, P, 1]
        self._add = (alpha[..., None] * np.asarray(BALL_COLOUR) + 0.5).astype(np.float32)  # rounds on cast
        self._patch = patch

    def draw(self, x: float, y: float) -> np.ndarray:
        """A new ``[size, size, 3]`` uint8 image with the ball centred at (x, y) [m]."""
        image = self._background.copy()
        half_field = self.geometry.field_half_size
        col = (x + half_field) * self._scale
        row = (half_field - y) * self._scale
        c0, r0 = math.floor(col), math.floor(row)
        u = min(int((col - c0) * _SUBPIXEL), _SUBPIXEL - 1)
        v = min(int((row - r0) * _SUBPIXEL), _SUBPIXEL - 1)
        limit = self.size - self._patch
        c0 = min(max(c0 - self._half, 0), limit)
        r0 = min(max(r0 - self._half, 0), limit)
        patch = image[r0 : r0 + self._patch, c0 : c0 + self._patch]
        np.copyto(patch, patch * self._keep[v, u] + self._add[v, u], casting="unsafe")
        return image

    def __getstate__(self) -> dict:
        return {"geometry": self.geometry, "size": self.size}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["geometry"], state["size"])
