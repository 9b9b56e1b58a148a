"""Central track management: m/n confirmation and deletion, and merging duplicates."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from oracle_radar.fusion import kernels, report_kernels

if TYPE_CHECKING:
    from oracle_radar.fusion.center import FusionCenter


def close_pairs(fc: FusionCenter, idx: np.ndarray, dist_m: float, veto: bool):
    """The pairs ``(a, b)`` of central tracks ``idx`` closer than ``dist_m`` (in index
    order), and whether each is vetoed as a duplicate (``veto``): a radar fed both in one
    slot of the deletion window, so it sees two people there."""
    empty = np.zeros(0, dtype=np.int64)
    if len(idx) < 2:
        return empty, empty, np.zeros(0, dtype=bool)
    tr = fc.tracks
    a, b, both = report_kernels.close_pairs(
        np.ascontiguousarray(tr.x[idx, :2]),
        np.ascontiguousarray(tr.fed[idx]),
        max(0, fc.m - fc.keep_n),
        float(dist_m),
    )
    return idx[a], idx[b], both & veto


class TrackManagement:
    """A track is confirmed after ``confirm_m`` associated slots of its last ``confirm_n``
    and deleted with fewer than ``keep_m`` in its last ``keep_n``; with ``merge_distance_m``
    the younger of two confirmed tracks closer than that is merged into the older, unless
    ``merge_veto`` and one radar fed both in one slot of the deletion window."""

    def __init__(self, confirm_m, confirm_n, keep_m, keep_n, merge_distance_m, merge_veto):
        self.confirm_m, self.confirm_n = confirm_m, confirm_n
        self.keep_m, self.keep_n = keep_m, keep_n
        self.merge_distance_m, self.merge_veto = merge_distance_m, merge_veto

    def __call__(self, fc: FusionCenter, hit: np.ndarray) -> None:
        tr, mem = fc.tracks, fc.memory
        tr.hits, tr.age, newly, dead = kernels.manage_tracks(
            tr.hits, hit, tr.age, tr.conf, self.confirm_m, self.confirm_n, self.keep_m, self.keep_n
        )
        fc.stats.confirmed += int(newly.sum())
        tr.conf |= newly
        pa = pb = vetoed = ()
        if self.merge_distance_m:
            pa, pb, vetoed = close_pairs(
                fc, np.flatnonzero(tr.conf & ~dead), self.merge_distance_m, self.merge_veto
            )
        for a, b, v in zip(pa, pb, vetoed, strict=True):
            if dead[a] or dead[b]:
                continue
            if v:
                fc.stats.merges_vetoed += 1
                continue
            old, young = (a, b) if tr.age[a] >= tr.age[b] else (b, a)
            dead[young] = True
            tr.hits[old] |= tr.hits[young]
            tr.shared[old] |= tr.shared[young]
            mem.central[mem.central == tr.id[young]] = tr.id[old]
            fc.stats.merged += 1
        if dead.any():
            fc.stats.deleted += int(dead.sum())
            tr.keep(~dead)
