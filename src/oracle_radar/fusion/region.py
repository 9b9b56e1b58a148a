"""The area the fusion center reports tracks in: a polygon in the central frame.

Wall reflections make radars see people mirrored behind a wall (multipath ghosts); one radar
alone tracks such a ghost, so it becomes a central track of its own. TI's people-tracking
firmware asks for a boundary box per radar for the same reason; here one polygon in the
central frame serves the whole network.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def as_polygon(vertices: Sequence[Sequence[float]]) -> np.ndarray:
    """Vertices ``(k, 2)`` of a simple polygon (k >= 3, finite), as a float array; raises
    ``ValueError`` naming what is wrong."""
    try:
        poly = np.asarray(vertices, dtype=float)
    except (TypeError, ValueError):
        raise ValueError("boundary: vertices must be pairs of numbers") from None
    if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3:
        raise ValueError(f"boundary: need 3 or more (x, y) vertices, got shape {poly.shape}")
    if not np.isfinite(poly).all():
        raise ValueError("boundary: vertices must be finite")
    area = 0.5 * np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
    if abs(area) < 1e-9:
        raise ValueError("boundary: the polygon has no area")
    return poly


def inside(xy: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Whether each point of ``xy`` ``(n, 2)`` lies inside ``polygon`` ``(k, 2)`` (even-odd
    rule: a ray from the point crosses the polygon's edges an odd number of times)."""
    return Polygon(polygon).inside(xy)


class Polygon:
    """A polygon ``(k, 2)`` with its edges worked out once, for tests of many point sets."""

    def __init__(self, polygon: np.ndarray) -> None:
        a = np.asarray(polygon, dtype=float)
        self.vertices = a
        self.x0, self.y0 = a[:, 0], a[:, 1]
        self.x1, self.y1 = np.roll(self.x0, -1), np.roll(self.y0, -1)
        self.ab = np.roll(a, -1, axis=0) - a  # each edge, from its first vertex
        self.abab = np.einsum("ek,ek->e", self.ab, self.ab)

    def inside(self, xy: np.ndarray) -> np.ndarray:
        """Whether each point ``(n, 2)`` lies inside (the even-odd rule)."""
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        px, py = xy[:, 0:1], xy[:, 1:2]  # (n, 1)
        straddles = (self.y0 > py) != (self.y1 > py)  # (n, k)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_cross = self.x0 + (py - self.y0) * (self.x1 - self.x0) / (self.y1 - self.y0)
        return (straddles & (px < x_cross)).sum(axis=1) % 2 == 1

    def distance(self, xy: np.ndarray) -> np.ndarray:
        """The distance from each point ``(n, 2)`` to the nearest edge."""
        ap = xy[:, None, :] - self.vertices[None]  # (n, edges, 2)
        u = np.clip(np.einsum("nek,ek->ne", ap, self.ab) / self.abab, 0.0, 1.0)
        return np.linalg.norm(ap - u[..., None] * self.ab[None], axis=2).min(axis=1)
