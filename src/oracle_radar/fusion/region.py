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
    xy = np.atleast_2d(np.asarray(xy, dtype=float))
    px, py = xy[:, 0:1], xy[:, 1:2]  # (n, 1)
    x0, y0 = polygon[:, 0], polygon[:, 1]  # (k,)
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    straddles = (y0 > py) != (y1 > py)  # (n, k)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = x0 + (py - y0) * (x1 - x0) / (y1 - y0)
    return (straddles & (px < x_cross)).sum(axis=1) % 2 == 1
