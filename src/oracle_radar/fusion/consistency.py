"""The consistency check (``consistency_gate``): two radars' tracks given to one central
track that disagree for several slots in a row see two people; the one further from the
central track's prediction is taken off it, and joins another central track or starts one.

A radar in front of three people walking abreast sees two blobs, each between two people;
glued to one central track with another radar's view of one of them, they pull it between
the two. A track taken off while its radar coasts it (its reported position variance grew
by :data:`COAST_GROWTH` since its last message) starts nothing: it is a lost track drifting
off.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from oracle_radar.association.assignment import assign
from oracle_radar.fusion.associate import gated_costs, pair_mahalanobis
from oracle_radar.fusion.config import COAST_GROWTH
from oracle_radar.fusion.slot import Pairs, SlotTracks

if TYPE_CHECKING:
    from oracle_radar.fusion.center import FusionCenter


class ConsistencyCheck:
    """``gate``: the squared Mahalanobis distance (on the two tracks' own covariances) past
    which two tracks disagree; ``strike_n``: slots in a row of disagreement that take a
    track off. A track taken off (not coasting) first joins another central track its radar
    does not feed, inside ``join_gate``, if none of that track's members disagrees with it."""

    def __init__(self, gate: float, strike_n: int, join_gate: float) -> None:
        self.gate, self.strike_n, self.join_gate = gate, strike_n, join_gate

    def __call__(self, fc: FusionCenter, s: SlotTracks, pairs: Pairs) -> Pairs:
        """The slot's pairs after the check and the join; the sensor tracks left free are
        marked unused again, those not coasting as ejected (they may start tracks)."""
        if len(pairs) < 2:
            return pairs
        pc, ps, strike, gone, gone_c, coasting = self._eject(fc, s, pairs)
        moved, moved_c = gone[~coasting], gone_c[~coasting]
        if len(moved):
            jc, js = self._rejoin(fc, s, pc, ps, moved, moved_c)
            if len(js):
                pc, ps = np.concatenate([pc, jc]), np.concatenate([ps, js])
                strike = np.concatenate([strike, np.zeros(len(js), dtype=np.int64)])
                gone, moved = np.setdiff1d(gone, js), np.setdiff1d(moved, js)
        s.used[gone] = False
        s.ejected[moved] = True
        return Pairs(pc, ps, strike)

    def _eject(self, fc: FusionCenter, s: SlotTracks, pairs: Pairs):
        """Returns the pairs kept, their strike counts (kept in the sensor-track memory),
        the sensor tracks taken off, the central tracks they were taken off and which of
        them are coasting."""
        pc, ps = pairs.pc, pairs.ps
        out = self._disagreeing(fc, s, pc, ps)
        strike = np.zeros(len(ps), dtype=np.int64)
        if not out.any():  # the common slot: nobody disagrees, every strike count resets
            none = np.zeros(0, dtype=np.int64)
            return pc, ps, strike, none, none, np.zeros(0, dtype=bool)
        mem, found, midx = fc.memory, s.found, s.midx
        f = out & found[ps]
        strike[f] = mem.strike[midx[ps[f]]]
        strike[out] += 1
        out &= strike >= self.strike_n
        gone = ps[out]
        coasting = found[gone].copy()
        coasting[coasting] = s.var[gone[coasting]] > mem.var[midx[gone[coasting]]] * COAST_GROWTH
        fc.stats.ejected += len(gone)
        fc.stats.ejected_coasting += int(coasting.sum())
        return pc[~out], ps[~out], strike[~out], gone, pc[out], coasting

    def _rejoin(self, fc: FusionCenter, s: SlotTracks, pc, ps, moved, moved_c):
        """Central tracks for the sensor tracks ``moved`` just taken off the central tracks
        ``moved_c``: a radar's track that moved from one person to the next belongs to the
        next person's central track, if there is one. It joins a central track inside the
        gate (association filters, one Hungarian) that its radar does not feed this slot and
        none of whose members disagrees with it; the rest start tracks of their own (a
        person no central track holds yet, as when a radar resolves a third person its
        neighbours blur into two). Returns the new pairs."""
        ax, aC = fc.tracks.associating()
        xs, Cs, ridx = s.xs, s.Cs, s.ridx
        empty = np.zeros(0, dtype=np.int64)
        M, G = len(ax), len(moved)
        if not (M and G):
            return empty, empty
        D = gated_costs(ax, aC, xs[moved], Cs[moved], self.join_gate)
        D[moved_c, np.arange(G)] = np.inf
        feeds = np.zeros((M, len(fc.poses)), dtype=bool)
        feeds[pc, ridx[ps]] = True
        D[feeds[:, ridx[moved]]] = np.inf
        k, g = np.nonzero(np.isfinite(D[pc]))  # member k of a candidate central track
        if len(k):
            sk, sg = ps[k], moved[g]
            d2 = pair_mahalanobis(xs[sk, :2], Cs[sk, :2, :2], xs[sg, :2], Cs[sg, :2, :2])
            veto = np.zeros((M, G), dtype=bool)
            np.logical_or.at(veto, (pc[k], g), d2 > self.gate)
            D[veto] = np.inf
        a, b = assign(D, self.join_gate)
        fc.stats.rejoined += len(b)
        return a.astype(np.int64), moved[b]

    def _disagreeing(self, fc: FusionCenter, s: SlotTracks, pc, ps) -> np.ndarray:
        """Which pairs ``(pc, ps)`` to take off their central track because two radars'
        tracks given to it disagree: of every two tracks of one central track further apart
        than the gate, the one further from the central track's prediction. One track per
        radar goes to a central track, so two such tracks are two radars' views."""
        xs, Cs = s.xs, s.Cs
        ax, aC = fc.tracks.associating()
        n = len(pc)
        out = np.zeros(n, dtype=bool)
        o = np.argsort(pc, kind="stable")
        g = pc[o]
        ii, jj = [], []
        for k in range(1, n):
            same = np.flatnonzero(g[k:] == g[:-k])
            if not len(same):
                break
            ii.append(o[same])
            jj.append(o[same + k])
        if not ii:
            return out
        i, j = np.concatenate(ii), np.concatenate(jj)
        si, sj = ps[i], ps[j]
        d2 = pair_mahalanobis(xs[si, :2], Cs[si, :2, :2], xs[sj, :2], Cs[sj, :2, :2])
        bad = d2 > self.gate
        if not bad.any():
            return out
        i, j = i[bad], j[bad]
        # the distance of each pair's two tracks to the prediction of their central track
        u = np.unique(np.concatenate([i, j]))
        dpred = np.zeros(n)
        dpred[u] = pair_mahalanobis(
            xs[ps[u], :2], Cs[ps[u], :2, :2], ax[pc[u], :2], aC[pc[u], :2, :2]
        )
        out[np.where(dpred[i] >= dpred[j], i, j)] = True
        return out
