"""The building map: one identity per person across the areas of a building.

Each area of a site (:class:`~oracle_radar.io.site.Area`) is fused by its own fusion center
from its own radars; areas meet where a radar belongs to two of them, so near their border
one person is a track of both. The map takes the areas' reported tracks of each slot (floor
coordinates) and gives every person one building-wide id:

1. **Links.** An area track keeps the building id it was linked to (``(area, id) -> id``).
2. **Hand-over.** An area track not linked yet joins a building track that another area
   reports in the same slot, within ``gate`` (squared Mahalanobis on the positions) and
   ``max_m``: the same person, seen by the next area before the last one lets go. One
   Hungarian per area, and a building track takes one track of each area at most.
3. **Gaps.** Left over, and on its area's floor, it takes up a building track that no area
   has reported for at most ``stitch_s``, where that track could have walked to (``max_m``
   plus ``walk_m_s`` per second from where the map last reported it): a person crossing a
   blind stretch between two areas, or an area's track of them that ended and started again
   (areas report their tracks' own ids, :func:`area_config`). The areas themselves are
   not asked to stitch, because the map sees every area's tracks at once.
4. **Otherwise** it starts a new building id; beyond its area's floor it stays unlinked
   (it is not reported there anyway, item 7), so an edge radar's stray track never takes
   up somebody's id nor makes up a new person.
5. **Duplicates.** Two building tracks that no area reports both of, within the hand-over's
   gate for ``merge_s``: one person whom two areas started apart (someone standing in the
   overlap from the start); the younger id folds into the older.
6. **Splits.** A building track whose areas' tracks drift further apart than ``split_m``
   (or that holds two tracks of one area) is two people: the track nearest where the
   building track would be now (moving on from where it was last reported) keeps it, the
   others leave (and link again as above). An area's track that went unreported for a
   while and comes back elsewhere is what leaves, not the one that followed the person.
7. **Who answers where.** A building track is reported only where one of its areas'
   tracks lies on that area's floor (its polygon, grown by ``floor_margin_m``): beyond its
   floor an area sees with the few radars at its edge, and its tracks there serve the
   hand-over, not the report. An area without a floor answers everywhere.

A person seen by two areas is reported once, their tracks fused by covariance
intersection (:func:`~oracle_radar.fusion.rules.fuse_ci`): the two areas share radars, so
their errors are correlated by an amount nobody knows, which is what CI is consistent for.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from oracle_radar.association.assignment import assign
from oracle_radar.fusion.config import FusionConfig
from oracle_radar.fusion.region import Polygon
from oracle_radar.fusion.report import gap_links
from oracle_radar.fusion.rules import fuse_ci
from oracle_radar.fusion.slot import SlotOutput


@dataclass
class BuildingStats:
    """What the map did: links by hand-over, across a gap, new ids, merges, splits."""

    slots: int = 0
    handovers: int = 0
    gap_links: int = 0
    started: int = 0
    merged: int = 0
    split: int = 0
    reported_once: int = 0  # person-slots that two or more areas reported, reported once
    outside_floor: int = 0  # track-slots not reported: no area reported them on its floor
    seconds: float = 0.0  # time spent in the map's steps

    def as_dict(self) -> dict[str, float]:
        return dict(self.__dict__)


@dataclass
class _Link:
    bid: int
    since: float  # when the link was made
    seen: float  # when the area last reported the track


@dataclass
class BuildingMap:
    """One building-wide id per person from the areas' slot outputs (module text), on
    slots of ``slot_s``."""

    slot_s: float = 1 / 15
    gate: float = 13.8  # chi-square 2 dof, 99.9 %
    max_m: float = 1.0
    stitch_s: float = FusionConfig.stitch_s  # the fusion center's gap, for the map's
    walk_m_s: float = 1.5
    merge_s: float = 0.5
    split_m: float = 1.0
    memory_s: float = 5.0
    floors: Mapping[str, np.ndarray] = field(default_factory=dict)
    floor_margin_m: float = 0.5
    stats: BuildingStats = field(default_factory=BuildingStats)

    def __post_init__(self) -> None:
        self.links: dict[tuple[str, int], _Link] = {}
        self.born: dict[int, float] = {}  # building id -> when it started
        self.last: dict[int, tuple[float, np.ndarray]] = {}  # id -> (t, state) last reported
        self.together: dict[tuple[int, int], int] = {}  # (older, younger) -> slots close
        self._floors: dict[str, Polygon] = {}
        self.next_id = 1

    def step(self, t: float, outputs: Mapping[str, SlotOutput]) -> SlotOutput:
        """The building's tracks at ``t`` from each area's output of that slot."""
        t_start = time.perf_counter()
        self.stats.slots += 1
        rows = [
            (area, int(i), out.states[k], out.covs[k])
            for area, out in outputs.items()
            for k, i in enumerate(out.ids.tolist())
        ]
        bids = [self._linked(t, area, i) for area, i, _, _ in rows]
        own = self._owned(rows)  # each row's area answers for it there
        self._split(t, rows, bids)
        self._hand_over(t, rows, bids, own)
        self._merge(rows, bids)
        out = self._report(t, rows, bids, own)
        self.stats.seconds += time.perf_counter() - t_start
        return out

    # ------------------------------------------------------------------ linking
    def _linked(self, t: float, area: str, i: int) -> int | None:
        link = self.links.get((area, i))
        if link is None:
            return None
        link.seen = t
        return link.bid

    def _link(self, t: float, area: str, i: int, bid: int) -> None:
        self.links[(area, i)] = _Link(bid, t, t)

    def _split(self, t: float, rows, bids) -> None:
        """One area's two tracks on one id, or areas' tracks of one id too far apart: the
        track nearest where the building track would be now keeps it (of two as near, the
        link made first), the others leave."""
        by_bid: dict[int, list[int]] = {}
        for k, b in enumerate(bids):
            if b is not None:
                by_bid.setdefault(b, []).append(k)
        for b, ks in by_bid.items():
            if len(ks) < 2 or self._agree(rows, ks):
                continue
            ks = sorted(ks, key=lambda k: (self._off(t, b, rows[k]), self.links[rows[k][:2]].since))
            keep = [ks[0]]
            for k in ks[1:]:
                same_area = any(rows[j][0] == rows[k][0] for j in keep)
                far = any(
                    np.linalg.norm(rows[j][2][:2] - rows[k][2][:2]) > self.split_m for j in keep
                )
                if same_area or far:
                    del self.links[rows[k][:2]]
                    bids[k] = None
                    self.stats.split += 1
                else:
                    keep.append(k)

    def _agree(self, rows, ks) -> bool:
        """Whether the rows ``ks`` of one building id come from distinct areas and lie
        within ``split_m`` of each other (nothing to split, whatever the order)."""
        if len({rows[k][0] for k in ks}) < len(ks):
            return False
        xy = [(float(rows[k][2][0]), float(rows[k][2][1])) for k in ks]
        return all(
            math.hypot(a[0] - b[0], a[1] - b[1]) <= self.split_m
            for n, a in enumerate(xy)
            for b in xy[n + 1 :]
        )

    def _off(self, t: float, bid: int, row) -> float:
        """How far ``row`` lies from where building track ``bid`` would be now, moving on
        from where it was last reported at its velocity (0 if it has not been reported)."""
        last = self.last.get(bid)
        if last is None:
            return 0.0
        tl, x = last
        return float(np.hypot(*(row[2][:2] - x[:2] - x[2:4] * (t - tl))))

    def _hand_over(self, t: float, rows, bids, own: np.ndarray) -> None:
        """Links for the rows not linked yet, area after area, first the rows on their
        area's floor: to a building track another area reports now (those linked earlier
        in this slot included), else to one lost within ``stitch_s``, else a new id; then
        the rows beyond their floor, to a building track reported now or to nothing."""
        todo = [k for k, b in enumerate(bids) if b is None]
        if not todo:
            return
        areas_of: dict[int, set[str]] = {}
        at: dict[int, int] = {}  # building id -> a row reporting it now
        for k, b in enumerate(bids):
            if b is not None:
                areas_of.setdefault(b, set()).add(rows[k][0])
                at.setdefault(b, k)
        names = sorted({rows[k][0] for k in todo})
        for on_floor, area in [(True, a) for a in names] + [(False, a) for a in names]:
            ks = [k for k in todo if rows[k][0] == area and bool(own[k]) == on_floor]
            if not ks:
                continue
            cand = [b for b in at if area not in areas_of[b]]
            if cand:
                D = self._costs([rows[k] for k in ks], [rows[at[b]] for b in cand])
                r, c = assign(D, self.gate)
                for u, w in zip(r, c, strict=True):
                    bids[ks[u]] = cand[w]
                    self.stats.handovers += 1
            left = [k for k in ks if bids[k] is None] if on_floor else []
            lost = self._lost(t, bids) if left else []
            if lost:
                xy = np.array([rows[k][2][:2] for k in left])
                r, c = gap_links(xy, [self.last[b] for b in lost], t, self.max_m, self.walk_m_s)
                for u, w in zip(r, c, strict=True):
                    bids[left[u]] = lost[w]
                    self.stats.gap_links += 1
            for k in left:
                if bids[k] is None:
                    bids[k] = self.next_id
                    self.born[self.next_id] = t
                    self.next_id += 1
                    self.stats.started += 1
            for k in ks:
                if bids[k] is not None:
                    self._link(t, area, rows[k][1], bids[k])
                    areas_of.setdefault(bids[k], set()).add(area)
                    at.setdefault(bids[k], k)

    def _lost(self, t: float, bids) -> list[int]:
        """The building ids reported within ``stitch_s`` that no row holds now."""
        now = set(bids)
        return [
            b for b, (tl, _) in self.last.items() if b not in now and 0 < t - tl <= self.stitch_s
        ]

    def _costs(self, ra: list, rb: list) -> np.ndarray:
        """The (len(ra), len(rb)) squared Mahalanobis distances of the rows' positions
        (``inf`` beyond ``max_m``)."""
        if not ra or not rb:
            return np.full((len(ra), len(rb)), np.inf)
        xa = np.array([r[2][:2] for r in ra])
        xb = np.array([r[2][:2] for r in rb])
        Ca = np.array([r[3][:2, :2] for r in ra])
        Cb = np.array([r[3][:2, :2] for r in rb])
        return _mahalanobis(xa, Ca, xb, Cb, self.max_m)

    def _merge(self, rows, bids) -> None:
        """Two building ids reported by disjoint areas within the gate for ``merge_s``
        slots: the younger folds into the older."""
        by_bid: dict[int, list[int]] = {}
        for k, b in enumerate(bids):
            if b is not None:
                by_bid.setdefault(b, []).append(k)
        ids = sorted(by_bid, key=lambda b: (self.born.get(b, 0.0), b))
        close: dict[tuple[int, int], int] = {}
        if len(ids) >= 2:
            bit = {a: 1 << n for n, a in enumerate(sorted({r[0] for r in rows}))}
            mask = np.array([sum({bit[rows[k][0]] for k in by_bid[b]}) for b in ids])
            D = self._costs([rows[by_bid[b][0]] for b in ids], [rows[by_bid[b][0]] for b in ids])
            ok = (D <= self.gate) & ((mask[:, None] & mask[None, :]) == 0)
            for u, w in zip(*np.nonzero(np.triu(ok, 1)), strict=True):
                a, b = ids[u], ids[w]
                close[(a, b)] = self.together.get((a, b), 0) + 1
        self.together = close
        need = max(1, round(self.merge_s / self.slot_s))
        gone: set[int] = set()
        for (a, b), n in close.items():
            if n < need or a in gone or b in gone:
                continue
            for k in by_bid[b]:
                bids[k] = a
            for link in self.links.values():
                if link.bid == b:
                    link.bid = a
            gone.add(b)
            self.last.pop(b, None)
            self.stats.merged += 1

    # ------------------------------------------------------------------ output
    def _report(self, t: float, rows, bids, own: np.ndarray) -> SlotOutput:
        groups: dict[int, list[int]] = {}
        for k, b in enumerate(bids):
            if b is not None:
                groups.setdefault(b, []).append(k)
        ids = np.array(sorted(groups), dtype=np.int64)
        x = np.zeros((len(ids), 4))
        C = np.zeros((len(ids), 4, 4))
        shown = np.ones(len(ids), dtype=bool)
        members = [groups[b] for b in ids.tolist()]
        for n, ks in enumerate(members):
            shown[n] = own[ks].any()
            x[n], C[n] = rows[ks[0]][2], rows[ks[0]][3]
        # covariance intersection, batched: every group's next track, round after round
        for r in range(1, max((len(ks) for ks in members), default=0)):
            sel = [n for n, ks in enumerate(members) if len(ks) > r]
            xb = np.array([rows[members[n][r]][2] for n in sel])
            Cb = np.array([rows[members[n][r]][3] for n in sel])
            x[sel], C[sel] = fuse_ci(x[sel], C[sel], xb, Cb)
        self.stats.reported_once += sum(1 for ks in members if len(ks) > 1)
        for n, b in enumerate(ids.tolist()):
            if shown[n]:
                self.last[b] = (t, x[n].copy())
        # forget what has been gone for long
        old = t - self.memory_s
        self.links = {k: v for k, v in self.links.items() if v.seen >= old}
        self.last = {b: v for b, v in self.last.items() if v[0] >= t - self.stitch_s}
        # beyond every floor: groups no area answers for, and rows linked to nobody
        self.stats.outside_floor += int((~shown).sum()) + sum(b is None for b in bids)
        return SlotOutput(t, ids[shown], x[shown], C[shown])

    def _owned(self, rows) -> np.ndarray:
        """Whether each row's area answers for it: the row lies on the area's floor (grown
        by ``floor_margin_m``), or the area has no floor."""
        out = np.ones(len(rows), dtype=bool)
        if not self.floors:
            return out
        by_area: dict[str, list[int]] = {}
        for k, r in enumerate(rows):
            by_area.setdefault(r[0], []).append(k)
        for area, ks in by_area.items():
            if area not in self.floors:
                continue
            floor = self._floors.get(area)
            if floor is None:  # its edges, once
                floor = self._floors[area] = Polygon(self.floors[area])
            xy = np.array([rows[k][2][:2] for k in ks])
            out[ks] = floor.inside(xy) | (floor.distance(xy) <= self.floor_margin_m)
        return out


def _mahalanobis(xa, Ca, xb, Cb, max_m: float) -> np.ndarray:
    """Squared Mahalanobis distances of every pair of 2-D points ``xa`` (n, 2), ``xb``
    (m, 2) on ``Ca[i] + Cb[j]`` (closed-form 2x2 inverse); ``inf`` further than ``max_m``
    or on a singular sum."""
    d = xa[:, None, :] - xb[None, :, :]
    S = Ca[:, None] + Cb[None, :]
    det = S[..., 0, 0] * S[..., 1, 1] - S[..., 0, 1] * S[..., 1, 0]
    dx, dy = d[..., 0], d[..., 1]
    num = S[..., 1, 1] * dx * dx - (S[..., 0, 1] + S[..., 1, 0]) * dx * dy + S[..., 0, 0] * dy * dy
    with np.errstate(divide="ignore", invalid="ignore"):
        m = num / det
    bad = (det <= 0) | ~np.isfinite(m) | (dx * dx + dy * dy > max_m * max_m)
    return np.where(bad, np.inf, m)


class FusedAreas(NamedTuple):
    """What :func:`fuse_areas` returns: the building's slots, each area's own slots and
    the CPU seconds its fusion took, and the map (its stats)."""

    slots: list[SlotOutput]
    per_area: dict[str, list[SlotOutput]]
    cpu_s: dict[str, float]
    map: BuildingMap


def _fuse_area(job) -> list[tuple[list[SlotOutput], float]]:
    from oracle_radar.fusion.offline import fuse_messages

    msgs, poses, cfg, t0 = job
    t = time.process_time()
    slots, _ = fuse_messages(msgs, poses, cfg, t0=t0)
    return [(slots, time.process_time() - t)]


def area_config(config, n_areas: int):
    """The fusion settings of one of ``n_areas`` areas: ``config`` itself for one, else
    with the area's own tracks' ids reported as they are (``stitch_s`` None). The map keeps
    each area id's link to a building id, so an area that gave an ended person's id to
    whoever walks in next at its edge, from the next area, would hand that person's
    building id on; the map joins the gaps itself (``stitch_s``), with every area's tracks
    in view. On the grid hall (``oracle bench building``, IDF1 with stitching inside the
    areas against without) the large floor's 4 / 16 areas lose 0.7 / 0.4 points (seed 0)
    and 1.1 / 2.1 (seed 1), the small floor's 4 areas gain 2.6 and 3.2."""
    from dataclasses import replace

    if n_areas <= 1 or config.stitch_s is None:
        return config
    return replace(config, stitch_s=None)


def fuse_areas(
    messages,
    poses,
    areas: Mapping[str, tuple[str, ...]],
    config=None,
    *,
    building: BuildingMap | None = None,
    runner: Callable | None = None,
) -> FusedAreas:
    """Offline: each area fused by its own fusion center from its radars' messages alone
    (poses in one frame, the floor's), all on one slot grid, then the building map over
    their slots (each area with :func:`area_config`). ``runner(fn, jobs)``
    runs the areas' fusions (default: one after another in this process; a process pool
    runs them as separate processes would)."""
    from oracle_radar.io.recording import median_frame_period

    msgs = [m for m in messages if m.has_tracks]
    if not msgs:
        raise ValueError("no track sets to fuse")
    cfg = area_config(config or FusionConfig(), len(areas))
    if cfg.slot_s is None:
        cfg = FusionConfig(**{**cfg.__dict__, "slot_s": median_frame_period(msgs)})
    poses = dict(getattr(poses, "poses", poses))
    t0 = min(m.t for m in msgs) - cfg.slot_s
    jobs = []
    for name, radars in areas.items():
        missing = [r for r in radars if r not in poses]
        if missing:
            raise KeyError(f"area {name!r}: no pose for radar(s) {', '.join(missing)}")
        mine = set(radars)
        jobs.append(([m for m in msgs if m.radar in mine], {r: poses[r] for r in radars}, cfg, t0))
    run = runner or (lambda fn, items: [r for x in items for r in fn(x)])
    done = run(_fuse_area, jobs)
    per_area = {name: d[0] for name, d in zip(areas, done, strict=True)}
    cpu_s = {name: d[1] for name, d in zip(areas, done, strict=True)}
    bmap = building or BuildingMap()
    bmap.slot_s = cfg.slot_s
    by_slot: dict[int, dict[str, SlotOutput]] = {}
    for name, slots in per_area.items():
        for s in slots:
            by_slot.setdefault(round((s.t - t0) / cfg.slot_s), {})[name] = s
    out = [bmap.step(t0 + k * cfg.slot_s, by_slot[k]) for k in sorted(by_slot)]
    return FusedAreas(out, per_area, cpu_s, bmap)
