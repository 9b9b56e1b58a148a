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
        ghost = np.zeros(n, dtype=bool)
        if self.ghost_until_:
            self.ghost_until_ = {i: u for i, u in self.ghost_until_.items() if u >= m}
            for j in range(n):
                ghost[j] = int(ids[j]) in self.ghost_until_
        return ghost

    def _pairs(self, m, ids, x, P, age, idx, feeds) -> None:
        a, b = np.triu_indices(len(idx), 1)
        a, b = idx[a], idx[b]
        d = x[b, :2] - x[a, :2]
        dist = np.hypot(d[:, 0], d[:, 1])
        ok = (dist >= MIRROR_MIN_M) & (dist <= MIRROR_MAX_M)
        if not ok.any():
            return
        a, b, d, dist = a[ok], b[ok], d[ok], dist[ok]
        nrm = d / dist[:, None]  # from a to b
        c = np.einsum("ij,ij->i", nrm, (x[a, :2] + x[b, :2]) / 2)
        side = (self.radar_xy @ nrm.T - c).T  # (pairs, R): > 0 on b's side
        # b is a's image: no radar that sees either stands beyond the line on b's side (a
        # radar sees an image through the wall, by a bounce, and hangs on the wall or in
        # the room: the line's estimate is a few tenths of a metre off), and one stands
        # clearly on a's side; and the other way round
        who = feeds[a] | feeds[b]
        b_image = np.where(who, side < MIRROR_SIDE_M, True).all(axis=1) & (
            who & (side < -MIRROR_SIDE_M)
        ).any(axis=1)
        a_image = np.where(who, side > -MIRROR_SIDE_M, True).all(axis=1) & (
            who & (side > MIRROR_SIDE_M)
        ).any(axis=1)
        seen = feeds[a].any(axis=1) & feeds[b].any(axis=1)
        for k in np.flatnonzero((a_image | b_image) & seen):
            p, g = (a[k], b[k]) if b_image[k] else (b[k], a[k])
            if age[g] > age[p] - self.younger:
                continue
            n_pg = nrm[k] if b_image[k] else -nrm[k]  # from the person towards the image
            t_pg = np.array([-n_pg[1], n_pg[0]])
            # the image's velocity against the person's mirrored in the line
            M = np.eye(2) - 2 * np.outer(n_pg, n_pg)  # the reflection (M = M^T = M^-1)
            dv = x[g, 2:4] - M @ x[p, 2:4]
            S = M @ P[p, 2:4, 2:4] @ M + P[g, 2:4, 2:4]
            if dv @ np.linalg.solve(S, dv) > MIRROR_CHI2:
                continue
            # the line from this slot's pair, and how far it may be off the running mean:
            # its offset c = n . (p + g) / 2 and its angle (tangent error over the distance)
            Pp = P[p, :2, :2] + P[g, :2, :2]
            s_c = 0.5 * math.sqrt(n_pg @ Pp @ n_pg)
            s_th = math.sqrt(t_pg @ Pp @ t_pg) / dist[k]
            key = (int(ids[p]), int(ids[g]))
            cg = float(n_pg @ (x[p, :2] + x[g, :2]) / 2)
            st = self.pairs_.get(key)
            if (
                st is not None
                and m - st[4] <= self.gap
                and math.acos(min(1.0, st[1] * n_pg[0] + st[2] * n_pg[1])) <= 3 * s_th
                and abs(st[3] - cg) <= 3 * s_c
            ):
                # the wall as a running mean of the pair's lines
                nx, ny = 0.8 * st[1] + 0.2 * n_pg[0], 0.8 * st[2] + 0.2 * n_pg[1]
                h = math.hypot(nx, ny)
                st[:] = [st[0] + m - st[4], nx / h, ny / h, 0.8 * st[3] + 0.2 * cg, m]
            else:
                st = self.pairs_[key] = [1, n_pg[0], n_pg[1], cg, m]
            if st[0] >= self.need:
                self.ghost_until_[key[1]] = m + self.hold
                self.ever_.add(key[1])
