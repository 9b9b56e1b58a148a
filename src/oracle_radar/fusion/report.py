"""Which confirmed central tracks a slot reports: a chain of filters, each taking some off.

Every track stays tracked whatever the filters say (a track not reported in one slot keeps
its id and is reported again once they let it through). In order:

1. :class:`Unfed` and duplicates: a track no radar fed for ``unfed_report_s``; the younger
   of two closer than ``suppress_distance_m`` that no radar fed both of (one person);
2. :class:`Newcomers`: a track younger than ``newcomer_s`` that at most one radar feeds,
   within ``newcomer_distance_m`` of an older reported track that two other radars feed
   without it (one radar's second track of a person);
3. :class:`MirrorImages`: a wall reflection's ghost, told by geometry (``mirror_s``);
4. :class:`PairBounces`: a bounce between two people that one radar tracks, told by
   geometry (``bounce_s``);
5. :class:`SharedArea`: a track only one radar ever fed, further than ``shared_margin_m``
   outside the area the radars share (learned as the run goes);
6. :class:`Boundary`: a track outside the room's walls or the floor plan's rooms.

Then :class:`Stitch` gives the reported tracks their ids: a track's own, or that of a
reported track lost a moment before where it could have walked to (one person whose track
the center ended and started again).
"""

from __future__ import annotations

import math
from collections import deque
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from oracle_radar.association.assignment import assign
from oracle_radar.fusion import report_kernels
from oracle_radar.fusion.ghosts import MirrorWatch
from oracle_radar.fusion.region import inside

if TYPE_CHECKING:
    from oracle_radar.fusion.center import FusionCenter

#: The grid (m) on which the area the radars share is remembered.
SHARED_CELL_M = 0.25


class Hull(NamedTuple):
    """A convex polygon (:func:`~oracle_radar.fusion.report_kernels.convex_hull`)."""

    points: np.ndarray  # its vertices (k, 2), counter-clockwise
    equations: np.ndarray  # (k, 3): n . p + c <= 0 inside, as SciPy's ConvexHull's


class Unfed:
    """The first filter: the confirmed tracks, less those unfed for ``unfed_s`` (None: no
    limit) and the younger of two closer than ``suppress_m`` (0: none) unless one radar fed
    both in the deletion window (``veto``)."""

    def __init__(self, unfed_s: float | None, suppress_m: float | None, veto: bool) -> None:
        self.unfed_s = -1.0 if unfed_s is None else float(unfed_s)
        self.suppress_m = float(suppress_m or 0.0)
        self.veto = bool(veto)

    def __call__(self, fc: FusionCenter, m: int, c: np.ndarray | None) -> np.ndarray:
        tr = fc.tracks
        c, n_unfed, n_shadow = report_kernels.report_mask(
            tr.conf,
            tr.fed,
            tr.age,
            np.ascontiguousarray(tr.x[:, :2]),
            m,
            fc.T,
            self.unfed_s,
            max(0, fc.m - fc.keep_n),
            self.suppress_m,
            self.veto,
        )
        fc.stats.unfed += n_unfed
        fc.stats.suppressed += n_shadow
        return c


class Newcomers:
    """Tracks younger than ``young_s`` that at most one radar fed in this slot, within
    ``distance_m`` of an older track that is reported and that ``witnesses`` radars fed in
    this slot without feeding the young one: until a second radar feeds it or it has lived
    ``young_s``, such a track is one radar's second track of a person the others see as one
    (a radar's tracker splits a person, or its track left the central track for a moment),
    far more often than a second person whom only one radar sees. The witnesses make the
    reason hold: radars that see the older track from elsewhere and see nothing beside it;
    a second person is hidden from two radars at once far less often than from one. The
    tracks it holds back stay tracked and are reported once they are no longer newcomers."""

    def __init__(self, young_s: float, distance_m: float, witnesses: int = 2) -> None:
        self.young_s, self.d2 = float(young_s), float(distance_m) ** 2
        self.witnesses = int(witnesses)

    def __call__(self, fc: FusionCenter, m: int, c: np.ndarray) -> np.ndarray:
        tr = fc.tracks
        young = c & (tr.age * fc.T < self.young_s)
        if not young.any():  # most slots: no young confirmed track at all
            return c
        now = tr.fed == m  # (tracks, radars): fed in this slot
        new = young & (now.sum(axis=1) <= 1)
        if not new.any():
            return c
        ni, ci = np.flatnonzero(new), np.flatnonzero(c)
        d = tr.x[ni, None, :2] - tr.x[None, ci, :2]
        near = np.einsum("ijk,ijk->ij", d, d) < self.d2
        near &= tr.age[ci][None, :] > tr.age[ni][:, None]
        # radars that fed the older track and not the young one
        seen = (now[ci][None, :, :] & ~now[ni][:, None, :]).sum(axis=2)
        held = ni[(near & (seen >= self.witnesses)).any(axis=1)]
        if not len(held):
            return c
        fc.stats.newcomers += len(held)
        c = c.copy()  # c may be the tracks' own conf column
        c[held] = False
        return c


class PairBounces:
    """Tracks that one radar alone feeds where a bounce between two people would show them
    to it: the path radar -> one person -> the other -> radar returns from half its length,
    beyond both, between their directions, for as long as the two stay close. Such a track
    held that place for ``bounce_s`` (younger than both people's tracks, which that radar
    also feeds) is a ghost while it goes on, and for half a second after."""

    #: Two people further apart than this (m) give no bounce strong enough to track.
    PAIR_MAX_M = 1.5
    #: How far off the bounce's range and direction a ghost's track may lie (m): a body's
    #: depth and a track's error.
    TOLERANCE_M = 0.4
    HOLD_S = 0.5
    GAP_S = 0.3

    def __init__(self, bounce_s: float, slot_s: float) -> None:
        self.need = max(1, math.ceil(bounce_s / slot_s - 1e-9))
        self.hold = max(1, math.ceil(self.HOLD_S / slot_s - 1e-9))
        self.gap = max(1, math.ceil(self.GAP_S / slot_s - 1e-9))
        self.held_: dict[int, list[int]] = {}  # id -> [slots held, last slot]
        self.until_: dict[int, int] = {}  # ghost id -> last slot it is one

    def __call__(self, fc: FusionCenter, m: int, c: np.ndarray) -> np.ndarray:
        tr = fc.tracks
        conf = np.flatnonzero(tr.conf)
        if len(conf) >= 3:
            # the types warm_up compiled it for
            hit = report_kernels.bounce_images(
                np.ascontiguousarray(tr.x[conf, :2], np.float64),
                np.ascontiguousarray(tr.age[conf], np.int64),
                np.ascontiguousarray(tr.fed[conf] >= max(0, fc.m - fc.keep_n), np.bool_),
                np.ascontiguousarray(fc.radar_xy, np.float64),
                self.PAIR_MAX_M,
                self.TOLERANCE_M,
            )
            for tid in tr.id[conf[hit]].tolist():
                st = self.held_.get(tid)
                if st is not None and m - st[1] <= self.gap:
                    st[0] += m - st[1]
                    st[1] = m
                else:
                    st = self.held_[tid] = [1, m]
                if st[0] >= self.need:
                    self.until_[tid] = m + self.hold
        if self.held_:
            self.held_ = {k: v for k, v in self.held_.items() if m - v[1] <= self.gap}
        if self.until_:
            self.until_ = {k: u for k, u in self.until_.items() if u >= m}
        if not self.until_:
            return c
        ghost = np.isin(tr.id, np.fromiter(self.until_, dtype=np.int64))
        fc.stats.bounces += int((ghost & c).sum())
        return c & ~ghost


class MirrorImages:
    """Tracks that have been the mirror image of an older track across one line for
    ``mirror_s``, with no radar feeding either beyond it (:class:`MirrorWatch`)."""

    def __init__(self, watch: MirrorWatch) -> None:
        self.watch = watch

    def __call__(self, fc: FusionCenter, m: int, c: np.ndarray) -> np.ndarray:
        tr = fc.tracks
        since = max(0, fc.m - fc.keep_n)
        ghost = self.watch.update(m, tr.id, tr.x, tr.C, tr.age, tr.conf, tr.fed, since)
        if ghost.any():
            fc.stats.mirrored += int((ghost & c).sum())
            c = c & ~ghost
        return c


class SharedArea:
    """Tracks that only one radar has ever fed (in the deletion window of every slot) and
    that lie further than ``margin_m`` outside the area the radars share: the convex hull of
    the places (:data:`SHARED_CELL_M` cells) where two or more radars fed one confirmed
    track, learned as the run goes (in its first deletion window from every confirmed
    track: a warm-up). One radar alone sees a wall reflection's ghost behind the wall, where
    no two radars ever agree on anyone. With a :class:`MirrorWatch` (``mirror``) a track's
    places widen the area only once it has gone ``mirror_s`` without being a mirror image:
    two radars may see an image at once before it is recognised."""

    def __init__(self, margin_m: float, mirror: MirrorWatch | None) -> None:
        self.margin_m, self.mirror = margin_m, mirror
        self.hull: Hull | None = None  # None until two radars first share a track
        self._pending: deque = deque()  # (slot, ids, positions) kept back from the area
        self._counted: set[int] = set()  # ids of tracks kept back long enough once

    def __call__(self, fc: FusionCenter, m: int, c: np.ndarray) -> np.ndarray:
        lone = self._outside(fc, c)
        fc.stats.outside_shared += int(lone.sum())
        return c & ~lone

    def _outside(self, fc: FusionCenter, c: np.ndarray) -> np.ndarray:
        tr = fc.tracks
        # (fed is -1 for a radar that never fed the track: not recent in the first slots)
        warm = fc.m < fc.keep_n and len(fc.poses) >= 2
        hull = self.hull
        shared, lone, pts = report_kernels.shared_cells(
            np.ascontiguousarray(tr.x[:, :2]),
            c,
            tr.fed,
            max(0, fc.m - fc.keep_n),
            warm,
            SHARED_CELL_M,
            np.zeros((0, 3)) if hull is None else hull.equations,
        )
        if self.mirror is not None and not warm:
            pts, shared = self._delayed_cells(fc, shared)
        if len(pts):  # a cell's corners always span an area; only those outside widen it
            if hull is not None:
                pts = np.concatenate([hull.points, pts])
            self.hull = Hull(*report_kernels.convex_hull(pts))
        tr.shared |= shared
        lone &= ~tr.shared
        if self.hull is None or not lone.any():
            return np.zeros(len(c), dtype=bool)
        idx = np.flatnonzero(lone)
        out = np.zeros(len(c), dtype=bool)
        xy = np.ascontiguousarray(tr.x[idx, :2])
        out[idx] = report_kernels.outside_by(self.hull.equations, xy) > self.margin_m
        return out

    def _delayed_cells(self, fc: FusionCenter, shared: np.ndarray):
        """The shared tracks ``shared`` of this slot kept back for ``mirror_s``: returns the
        corners of the grid cells of those kept back that long whose track has not been a
        mirror image since and that lie outside the shared area, and which of the current
        tracks have been kept back that long for the first time (they count as shared from
        then on)."""
        tr, mw = fc.tracks, self.mirror
        idx = np.flatnonzero(shared)
        if len(idx):
            self._pending.append((fc.m, tr.id[idx].tolist(), tr.x[idx, :2].copy()))
        xy, fresh = [], []
        while self._pending and self._pending[0][0] <= fc.m - mw.need:
            _, ids, pos = self._pending.popleft()
            ok = [k for k, i in enumerate(ids) if i not in mw.ever_]
            if ok:
                xy.append(pos if len(ok) == len(ids) else pos[ok])
                fresh += [ids[k] for k in ok if ids[k] not in self._counted]
        if not xy:
            return np.zeros((0, 2)), np.zeros(len(shared), dtype=bool)
        if fresh:  # (a track's shared flag, once set, stays: only new ids need looking up)
            self._counted.update(fresh)
            now = (tr.id[:, None] == np.array(fresh, dtype=np.int64)[None, :]).any(axis=1)
        else:
            now = np.zeros(len(shared), dtype=bool)
        eq = np.zeros((0, 3)) if self.hull is None else self.hull.equations
        pos = xy[0] if len(xy) == 1 else np.concatenate(xy)
        return report_kernels.cells_outside(pos, SHARED_CELL_M, eq), now


class Boundary:
    """Tracks outside every polygon of ``polygons`` (the room's walls, a floor plan's
    rooms; central frame)."""

    def __init__(self, polygons: list[np.ndarray]) -> None:
        self.polygons = polygons

    def __call__(self, fc: FusionCenter, m: int, c: np.ndarray) -> np.ndarray:
        shown = np.flatnonzero(c)
        xy = fc.tracks.x[shown, :2]
        out = shown[~np.any([inside(xy, p) for p in self.polygons], axis=0)]
        fc.stats.outside += len(out)
        c = c.copy()  # c may be the tracks' own conf column
        c[out] = False
        return c


def gap_links(xy, lost, t: float, max_m: float, walk_m_s: float):
    """Which lost track each new position ``xy`` (n, 2+) takes up: ``lost`` is a list of
    ``(t_lost, state)``; a pair is possible where the new position lies within the reach of
    someone who walked off from the lost one (``max_m`` plus ``walk_m_s`` per second since
    ``t_lost``), and the pairs are the one assignment nearest first (distance over reach).
    Returns ``(rows into xy, indices into lost)``. The gap rule of :class:`Stitch` and of
    the building map."""
    lost_xy = np.array([x[:2] for _, x in lost])
    reach = max_m + walk_m_s * (t - np.array([tl for tl, _ in lost], dtype=float))
    d = np.linalg.norm(np.asarray(xy)[:, None, :2] - lost_xy[None, :, :], axis=2)
    return assign(np.where(d <= reach[None, :], d / reach[None, :], np.inf), 1.0)


class Stitch:
    """The ids a slot reports. A central track keeps the id it was first reported under. A
    track reported for the first time takes up the id of a track that stopped being
    reported at most ``stitch_s`` before, where that track could have walked to since
    (``max_m`` plus ``walk_m_s`` per second from where it was last reported; nearest first,
    one Hungarian on distance over reach); with ``deleted_only`` only the ids of tracks the
    center has ended (not of those a report filter holds back). Otherwise it is reported
    under its own central id. A track reported again after a pause takes its id back, or a
    new one (an unused central id) if another track has taken it up meanwhile.

    The center ends a track whose person no radar has fed for ``keep_s`` and starts another
    when they are seen again; people do not appear from nowhere in the middle of a room, so
    a new track where a lost one could be is far more often that person than somebody else.
    The same rule links a building's areas across a blind stretch
    (:class:`~oracle_radar.fusion.building.BuildingMap`)."""

    def __init__(
        self, stitch_s: float, max_m: float, walk_m_s: float, deleted_only: bool = True
    ) -> None:
        self.stitch_s, self.max_m, self.walk_m_s = float(stitch_s), float(max_m), float(walk_m_s)
        self.deleted_only = bool(deleted_only)
        self.label: dict[int, int] = {}  # central id -> the id it was last reported under
        self.lost: dict[int, tuple[float, np.ndarray, int]] = {}  # id -> (t, state, holder)
        self._ids = np.zeros(0, dtype=np.int64)  # the central ids reported in the last slot
        self._out = np.zeros(0, dtype=np.int64)  # ... and the ids they were reported under
        self._x = np.zeros((0, 4))
        self._t = -np.inf

    def __call__(self, fc: FusionCenter, t: float, ids: np.ndarray, x: np.ndarray) -> np.ndarray:
        if np.array_equal(ids, self._ids):  # most slots: the same tracks as before
            self._x, self._t = x, t
            return self._out.copy()
        before = dict(zip(self._ids.tolist(), range(len(self._ids)), strict=True))
        now = ids.tolist()
        shown = set(now)
        for cid, k in before.items():
            if cid not in shown:
                self.lost[int(self._out[k])] = (self._t, self._x[k], cid)
        self.lost = {k: v for k, v in self.lost.items() if t - v[0] <= self.stitch_s}
        out = np.zeros(len(ids), dtype=np.int64)
        in_use = set()
        for j, cid in enumerate(now):
            if cid in before:
                out[j] = self._out[before[cid]]
                in_use.add(int(out[j]))
        for j, cid in enumerate(now):
            if cid in before or cid not in self.label:
                continue
            lab = self.label[cid]
            if lab in in_use:  # taken up by another track while this one was not reported
                lab = fc.next_id
                fc.next_id += 1
                fc.stats.stitch_renamed += 1
            self.lost.pop(lab, None)
            out[j] = lab
            in_use.add(lab)
        born = [j for j, cid in enumerate(now) if cid not in self.label]
        if born and self.lost:
            self._take_up(fc, t, born, ids, x, out)
        for j in born:
            if not out[j]:
                out[j] = ids[j]
        for j, cid in enumerate(now):
            self.label[cid] = int(out[j])
        if len(self.label) > 4 * len(fc.tracks.id) + 64:  # forget ended tracks now and then
            alive = set(fc.tracks.id.tolist())
            self.label = {k: v for k, v in self.label.items() if k in alive}
        self._ids, self._out, self._x, self._t = ids, out, x, t
        return out.copy()

    def _take_up(self, fc: FusionCenter, t, born, ids, x, out) -> None:
        labs = list(self.lost)
        if self.deleted_only:
            alive = set(fc.tracks.id.tolist())
            labs = [lab for lab in labs if self.lost[lab][2] not in alive]
            if not labs:
                return
        lost = [self.lost[lab][:2] for lab in labs]
        r, c = gap_links(x[born], lost, t, self.max_m, self.walk_m_s)
        for u, w in zip(r, c, strict=True):
            out[born[u]] = labs[w]
            del self.lost[labs[w]]
            fc.stats.stitched += 1
