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

Two more layouts, for rooms the paper did not try:

- setup-3 ("facing"): two pairs of radars on the two short walls of the lab, each facing
  the other across the 7 m length (a common install: radars on two opposite walls).
- setup-4 ("L-room"): an L-shaped room (8 x 6 m with a 3.5 x 3 m corner cut off), whose
  inner corner hides each arm from radars in the other; four radars on its walls.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oracle_radar.models.pose import Pose2D


@dataclass(frozen=True)
class Room:
    """A room ``[0, width_m] x [0, depth_m]`` whose walls reflect (multipath) and block the
    view; with ``cut = (x, y)`` the corner ``[x, width_m] x [y, depth_m]`` is not part of it
    (an L-shaped room)."""

    width_m: float = 7.0
    depth_m: float = 4.0
    cut: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.cut is not None:
            cx, cy = self.cut
            if not (0 < cx < self.width_m and 0 < cy < self.depth_m):
                raise ValueError(f"Room.cut {self.cut} must lie inside the room")

    def polygon(self) -> np.ndarray:
        """The room's corners ``(k, 2)``, counter-clockwise."""
        W, D = self.width_m, self.depth_m
        if self.cut is None:
            return np.array([[0, 0], [W, 0], [W, D], [0, D]], dtype=float)
        cx, cy = self.cut
        return np.array([[0, 0], [W, 0], [W, cy], [cx, cy], [cx, D], [0, D]], dtype=float)

    def walls(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Wall segments as (start, end) points, counter-clockwise."""
        c = self.polygon()
        return [(c[i], c[(i + 1) % len(c)]) for i in range(len(c))]

    def contains(self, xy: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        """Whether points ``(n, 2)`` lie inside, at least ``margin_m`` from every wall."""
        xy = np.atleast_2d(xy)
        ok = (
            (xy[:, 0] >= margin_m)
            & (xy[:, 0] <= self.width_m - margin_m)
            & (xy[:, 1] >= margin_m)
            & (xy[:, 1] <= self.depth_m - margin_m)
        )
        if self.cut is not None:
            cx, cy = self.cut
            ok &= ~((xy[:, 0] > cx - margin_m) & (xy[:, 1] > cy - margin_m))
        return ok

    def blocked(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Whether the sight lines from ``a`` (2,) to points ``b`` (n, 2) cross a wall: only
        a room with a cut has a wall (the inner corner's two) that one point inside can
        hide behind from another."""
        b = np.atleast_2d(b)
        out = np.zeros(len(b), dtype=bool)
        if self.cut is None:
            return out
        c = self.polygon()
        for p, q in ((c[2], c[3]), (c[3], c[4])):  # the two walls of the inner corner
            out |= _crosses(a, b, p, q)
        return out


def _crosses(a: np.ndarray, b: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Whether the segments ``a``-``b[i]`` (``a`` (2,), ``b`` (n, 2)) properly cross the
    segment ``p``-``q``: each pair of end points lies on opposite sides of the other line
    (cross products of opposite sign)."""
    ab = b - a
    pq = q - p
    a_side = pq[0] * (a[1] - p[1]) - pq[1] * (a[0] - p[0])
    b_side = pq[0] * (b[:, 1] - p[1]) - pq[1] * (b[:, 0] - p[0])
    p_side = ab[:, 0] * (p[1] - a[1]) - ab[:, 1] * (p[0] - a[0])
    q_side = ab[:, 0] * (q[1] - a[1]) - ab[:, 1] * (q[0] - a[0])
    return (a_side * b_side < 0) & (p_side * q_side < 0)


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


#: The radar layouts: 1 and 2 are the paper's (Fig. 7), 3 and 4 ours (module text).
SETUPS = (1, 2, 3, 4)

#: The L-shaped room of setup-4: 8 x 6 m without its corner beyond (4.5, 3.0).
L_ROOM = Room(width_m=8.0, depth_m=6.0, cut=(4.5, 3.0))


def setup_room(setup: int) -> Room:
    """The room a setup is installed in: the paper's lab, or the L-room for setup-4."""
    return L_ROOM if setup == 4 else Room()


def paper_setup(setup: int, room: Room | None = None) -> list[RadarSite]:
    """The four radars of a setup (:data:`SETUPS`; the paper's are 1 and 2)."""
    room = room or setup_room(setup)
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
    if setup == 3:  # two pairs facing each other across the length
        return [
            _site("r1", 0.05, 0.325 * D, 1, 0),
            _site("r2", W - 0.05, 0.325 * D, -1, 0),
            _site("r3", 0.05, 0.675 * D, 1, 0),
            _site("r4", W - 0.05, 0.675 * D, -1, 0),
        ]
    if setup == 4:
        if room.cut is None:
            raise ValueError("setup 4 needs an L-shaped room (Room.cut)")
        cx, cy = room.cut
        return [
            _site("r1", 0.05, cy / 2, 1, 0),  # the long arm, from its closed end
            _site("r2", cx * 2 / 3, 0.05, 0, 1),  # up the short arm, through the corner
            _site("r3", cx / 2, D - 0.05, 0, -1),  # down the short arm
            _site("r4", W - 0.05, cy / 2, -1, 0),  # the long arm, from its other end
        ]
    raise ValueError(f"unknown setup {setup!r}: one of {', '.join(map(str, SETUPS))}")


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
