"""Ghosts of wall reflections, told by geometry alone: the fusion center needs no walls.

A wall reflection shows a person at their **mirror image** across the wall. The image is
the same point of the floor for every radar, so two radars can see it at once and agree on
it; but over time it keeps one line (the wall) as the perpendicular bisector between it and
its person, it moves with the person's velocity mirrored in that line, it appears after its
person (it needs the person near the wall), and no radar that sees either of them stands
beyond that line (radars are in the room; one that hangs on the wall stands on it). A track
that holds all of this for ``mirror_s`` seconds against an older track is a ghost while it
goes on, and for half a second after (:class:`MirrorWatch`).

The watch keeps its own state per pair of central track ids; it changes no track, only
whether one is reported and whether it may widen the area the radars share.

Tested against cases built for it (``tests/test_fusion.py``); measured on the protocol's
tune split (``docs/methodology.md``). Two further rules were measured there and left out:
a *learned wall* (everything beyond a line that a pair held for 1 s: more real people
suppressed than ghosts), and *negative information* (a track only one radar feeds, inside
another radar's learned coverage with a clear view, which that radar misses for 0.3-0.7 s:
as many people suppressed as ghosts).
"""

from __future__ import annotations

import math

import numpy as np

from oracle_radar.fusion import report_kernels

#: The image's velocity may differ from its person's mirrored one by this squared
#: Mahalanobis distance (chi-square 2 at 99 %); the line of one slot's pair may lie 3 of
#: its standard deviations (from the two tracks' covariances) off the pair's running mean.
MIRROR_CHI2 = 9.21
#: A person and their image are at least twice a body's depth apart and at most twice the
#: distance at which a wall still gives a strong bounce.
MIRROR_MIN_M, MIRROR_MAX_M = 0.6, 6.0
#: No radar may stand further than this beyond the line on the image's side, and one must
#: stand further than this on the person's (m): how far off the line's estimate can be.
MIRROR_SIDE_M = 0.4
#: The image appears at least this long after its person's track (s).
MIRROR_YOUNGER_S = 1.0
#: A ghost stays one for this long after the pair last held (s); a pair may fail its
#: tests for this long (s) and still go on holding.
MIRROR_HOLD_S = 0.5
MIRROR_GAP_S = 0.3


class MirrorWatch:
    """The mirror-image rule (module text) over a fusion center's confirmed tracks.

    Parameters
    ----------
    radar_xy : (R, 2) the radars' positions in the central frame.
    slot_s : the fusion slot T_c.
    mirror_s : how long a pair must hold before its younger track is a ghost.
    """

    def __init__(self, radar_xy: np.ndarray, slot_s: float, mirror_s: float) -> None:
        self.radar_xy = np.asarray(radar_xy, dtype=float)
        self.need = max(1, math.ceil(mirror_s / slot_s - 1e-9))
        self.hold = max(1, math.ceil(MIRROR_HOLD_S / slot_s - 1e-9))
        self.gap = max(1, math.ceil(MIRROR_GAP_S / slot_s - 1e-9))
        self.younger = MIRROR_YOUNGER_S / slot_s
        # (person id, ghost id) -> [slots held, nx, ny, c, last slot]: the line n . p = c
        # (n from the person towards the image)
        self.pairs_: dict[tuple[int, int], list] = {}
        self.ghost_until_: dict[int, int] = {}  # ghost id -> last slot it is one
        self.ever_: set[int] = set()  # every id that has been a ghost

    def set_radars(self, radar_xy: np.ndarray) -> None:
        self.radar_xy = np.asarray(radar_xy, dtype=float)

    def update(self, m: int, ids, x, P, age, cand, fed, since) -> np.ndarray:
        """Slot ``m``: ids (n,), states x (n, 4) and covariances P (n, 4, 4), ages (n,) in
        slots, ``cand`` (n,) the confirmed tracks to compare, ``fed`` (n, R) the last slot
        each radar fed each track, ``since`` the first slot of the window that counts as
        feeding. Returns which tracks are ghosts now."""
        n = len(ids)
        idx = np.flatnonzero(cand)
        if len(idx) >= 2:
            self._pairs(m, ids, x, P, age, idx, fed >= since)
        if self.pairs_:  # pairs not seen for longer than a gap are over
            self.pairs_ = {k: v for k, v in self.pairs_.items() if m - v[4] <= self.gap}
        if self.ghost_until_:
            self.ghost_until_ = {i: u for i, u in self.ghost_until_.items() if u >= m}
        if not self.ghost_until_:
            return np.zeros(n, dtype=bool)
        ghosts = np.fromiter(self.ghost_until_, dtype=np.int64, count=len(self.ghost_until_))
        return (np.asarray(ids)[:, None] == ghosts[None, :]).any(axis=1)

    def _pairs(self, m, ids, x, P, age, idx, feeds) -> None:
        """The pairs of tracks ``idx`` that are person and image this slot (compiled:
        :func:`~oracle_radar.fusion.report_kernels.mirror_pairs`) hold on, or begin."""
        # the types warm_up compiled it for (a view's layout or another dtype would make
        # Numba compile it again, seconds, in the middle of a live run)
        f8, i8 = np.float64, np.int64
        p, g, n, c, s_c, s_th = report_kernels.mirror_pairs(
            np.ascontiguousarray(x, f8), np.ascontiguousarray(P, f8),
            np.ascontiguousarray(age, i8), np.ascontiguousarray(idx, i8),
            np.ascontiguousarray(feeds, np.bool_), np.ascontiguousarray(self.radar_xy, f8),
            MIRROR_MIN_M, MIRROR_MAX_M, MIRROR_SIDE_M, float(self.younger), MIRROR_CHI2,
        )  # fmt: skip
        for j in range(len(p)):
            key = (int(ids[p[j]]), int(ids[g[j]]))
            nx, ny, cg = float(n[j, 0]), float(n[j, 1]), float(c[j])
            st = self.pairs_.get(key)
            if (
                st is not None
                and m - st[4] <= self.gap
                and math.acos(min(1.0, st[1] * nx + st[2] * ny)) <= 3 * s_th[j]
                and abs(st[3] - cg) <= 3 * s_c[j]
            ):
                # the wall as a running mean of the pair's lines
                mx, my = 0.8 * st[1] + 0.2 * nx, 0.8 * st[2] + 0.2 * ny
                h = math.hypot(mx, my)
                st[:] = [st[0] + m - st[4], mx / h, my / h, 0.8 * st[3] + 0.2 * cg, m]
            else:
                st = self.pairs_[key] = [1, nx, ny, cg, m]
            if st[0] >= self.need:
                self.ghost_until_[key[1]] = m + self.hold
                self.ever_.add(key[1])
