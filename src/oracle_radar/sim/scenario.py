"""Rooms and radar layouts: the paper's 7 x 4 m lab with its two 4-radar setups (Fig. 7),
and larger halls with radars on a grid for scaling studies.

World frame: origin at a room corner, ``x`` along the 7 m wall, ``y`` along the 4 m wall.
A radar's pose maps its own frame into the world (``p_world = R(theta) p_radar + t``); a
radar looking along world ``+x`` has ``theta = -90 deg``, along ``+y`` has ``theta = 0``.

The paper's figure shows the radars only schematically; the placements below are the most
plausible reading of it:

- setup-1: radars in the middle of the four walls, looking into the room; radars 1 and 3
  face each other across the 7 m length, radar 2 is perpendicular to them (the paper's
  Fig. 11 calls (1, 3) "facing" and (2, 3) "perpendicular").
- setup-2: radars in the four corners, looking along the room's diagonals.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oracle_radar.models.pose import Pose2D


@dataclass(frozen=True)
class Room:
    """A rectangular room ``[0, width_m] x [0, depth_m]`` whose walls reflect (multipath)."""

    width_m: float = 7.0
    depth_m: float = 4.0

    def walls(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Wall segments as (start, end) points, counter-clockwise."""
        c = np.array(
            [[0, 0], [self.width_m, 0], [self.width_m, self.depth_m], [0, self.depth_m]],
            dtype=float,
        )
        return [(c[i], c[(i + 1) % 4]) for i in range(4)]

    def contains(self, xy: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        xy = np.atleast_2d(xy)
        return (
            (xy[:, 0] >= margin_m)
            & (xy[:, 0] <= self.width_m - margin_m)
            & (xy[:, 1] >= margin_m)
            & (xy[:, 1] <= self.depth_m - margin_m)
        )


@dataclass(frozen=True)
class RadarSite:
    """A radar placed in the world: its name, pose and mounting height."""

    name: str
    pose: Pose2D
    height_m: float = 1.0


def _facing(x: float, y: float, dx: float, dy: float) -> float:
    """Heading (deg) of a radar at (x, y) whose boresight points along (dx, dy)."""
    # boresight = R(theta) @ [0, 1] = [-sin(theta), cos(theta)]
    return float(np.rad2deg(np.arctan2(-dx, dy)))


def _site(name: str, x: float, y: float, dx: float, dy: float, h: float = 1.0) -> RadarSite:
    return RadarSite(name, Pose2D.from_deg(x, y, _facing(x, y, dx, dy)), h)


def paper_setup(setup: int, room: Room | None = None) -> list[RadarSite]:
    """The four radars of the paper's setup-1 or setup-2."""
    room = room or Room()
    W, D = room.width_m, room.depth_m
    if setup == 1:
        return [
            _site("r1", 0.05, D / 2, 1, 0),
            _site("r2", W / 2, 0.05, 0, 1),
            _site("r3", W - 0.05, D / 2, -1, 0),
            _site("r4", W / 2, D - 0.05, 0, -1),
        ]
    if setup == 2:
        return [
            _site("r1", 0.1, 0.1, W, D),
            _site("r2", W - 0.1, 0.1, -W, D),
            _site("r3", W - 0.1, D - 0.1, -W, -D),
            _site("r4", 0.1, D - 0.1, W, -D),
        ]
    raise ValueError(f"unknown setup {setup!r}: the paper has setup 1 and setup 2")


def grid_hall(n_radars: int, spacing_m: float = 5.0) -> tuple[Room, list[RadarSite]]:
    """A large hall with ``n_radars`` radars on a square-ish grid, looking in alternating
    directions so that neighbouring fields of view overlap (for scaling studies)."""
    cols = int(np.ceil(np.sqrt(n_radars)))
    rows = int(np.ceil(n_radars / cols))
    room = Room(width_m=cols * spacing_m, depth_m=rows * spacing_m)
    sites = []
    for k in range(n_radars):
        r, c = divmod(k, cols)
        x = (c + 0.5) * spacing_m
        y = (r + (0.1 if (r + c) % 2 == 0 else 0.9)) * spacing_m
        dy = 1.0 if (r + c) % 2 == 0 else -1.0
        sites.append(_site(f"r{k + 1}", x, y, 0.0, dy))
    return room, sites
