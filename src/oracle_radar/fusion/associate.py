"""Sensor-to-center association: which central track each of a slot's sensor tracks feeds.

Both methods take one track of each radar per central track at most and mark the sensor
tracks they give away in :attr:`SlotTracks.used`:

- :class:`GnnAssociation` (the default, ``association="gnn"``): every slot, one gated
  Hungarian per radar on the Mahalanobis costs to the central tracks' association filters;
- :class:`PaperAssociation` (``"paper"``, Sec. IV-B): previous associations still inside
  the gate are kept, the rest are assigned on costs to the estimates, decorrelated for pairs
  fused within T_th (rule "decorrelation").
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from oracle_radar.association import kernels
from oracle_radar.filters import linalg
from oracle_radar.fusion.rules import precision, safe
from oracle_radar.fusion.slot import Pairs, SlotTracks

if TYPE_CHECKING:
    from oracle_radar.fusion.center import FusionCenter


def gated_costs(xa, Ca, xb, Cb, gate: float) -> np.ndarray:
    """The (M, N) squared Mahalanobis distances, computed only for pairs that can be
    inside ``gate`` (``inf`` elsewhere): a pair's distance is at least
    ``|dp|^2 / (tr Ca_p + tr Cb_p)`` (``p``: the position block), a cheap bound that
    prunes most pairs of a large scene before any 4x4 solve."""
    c = np.ascontiguousarray
    return kernels.gated_costs(c(xa), c(Ca), c(xb), c(Cb), float(gate))


def pair_mahalanobis(xa, Ca, xb, Cb) -> np.ndarray:
    """The squared Mahalanobis distance of each pair ``(xa[k], xb[k])`` on ``Ca[k] + Cb[k]``."""
    c = np.ascontiguousarray
    return linalg.pair_mahalanobis(c(xa), c(Ca), c(xb), c(Cb))


class GnnAssociation:
    """Global nearest neighbour on the association filters, one Hungarian per radar."""

    def __init__(self, gate: float) -> None:
        self.gate = gate

    def __call__(self, fc: FusionCenter, s: SlotTracks) -> Pairs:
        ax, aC = fc.tracks.associating()
        pc, ps = kernels.gnn_assign(ax, aC, s.xs, s.Cs, s.ridx, len(fc.poses), self.gate)
        s.used[ps] = True
        fc.stats.sc_assigned += len(ps)
        return Pairs(pc, ps)


class PaperAssociation:
    """The paper's order: kept associations first, then a Hungarian per radar on the rest,
    with decorrelated costs (``decorrelate``) for pairs fused within T_th."""

    def __init__(self, gate: float, decorrelate: bool) -> None:
        self.gate, self.decorrelate = gate, decorrelate

    def __call__(self, fc: FusionCenter, s: SlotTracks) -> Pairs:
        tr = fc.tracks
        M = len(tr)
        ci, ridx, xs, Cs = s.ci, s.ridx, s.xs, s.Cs
        # previous associations still inside the gate are kept
        js = np.flatnonzero(ci >= 0)
        kept_c = kept_s = np.zeros(0, dtype=np.int64)
        if len(js):
            d = pair_mahalanobis(tr.x[ci[js]], tr.C[ci[js]], xs[js], Cs[js])
            js = js[d <= self.gate]
            # one track of each radar per central track: keep the first
            _, first = np.unique(ci[js] * 4096 + ridx[js], return_index=True)
            kept_s, kept_c = js[first], ci[js[first]]
            s.used[kept_s] = True
            fc.stats.sc_kept += len(kept_s)
        # the rest: Mahalanobis costs (decorrelated for pairs fused within T_th with the
        # "decorrelation" rule), Hungarian per radar, the gate on the cost itself
        rs = np.flatnonzero(~s.used)
        new_c = new_s = np.zeros(0, dtype=np.int64)
        if len(rs):
            ax, aC = tr.associating()
            D = gated_costs(ax, aC, xs[rs], Cs[rs], self.gate)
            if self.decorrelate:
                D = self._decorrelated(fc, D, rs, s)
            taken = np.zeros((M, len(fc.poses)), dtype=bool)
            taken[kept_c, ridx[kept_s]] = True
            # a track with one feasible central track that no other track of its radar can
            # take is assigned as is; one Hungarian per radar solves the contested rest
            c, j = kernels.assign_per_radar(D, taken, ridx[rs], self.gate)
            if len(c):
                new_c, new_s = c, rs[j]
                s.used[new_s] = True
                fc.stats.sc_assigned += len(new_s)
        return Pairs(np.concatenate([kept_c, new_c]), np.concatenate([kept_s, new_s]))

    @staticmethod
    def _decorrelated(fc: FusionCenter, D, rs, s: SlotTracks) -> np.ndarray:
        """Replace the cost of pairs fused within T_th by the distance between the central
        track without the sensor's previous information and the sensor's new estimate."""
        k = np.flatnonzero(s.recent[rs] & (s.ci[rs] >= 0))
        if not len(k):
            return D
        tr, mem, cfg = fc.tracks, fc.memory, fc.config
        js = rs[k]
        rows = s.ci[js]
        mi = s.midx[js]
        Pc, Pbar = precision(tr.C[rows]), precision(mem.C[mi])
        Pdec = safe(Pc - Pbar, fc.repairs, "decorrelated-cost", cfg.c_max, fc.scale_free)
        y = (Pc @ tr.x[rows][..., None])[..., 0] - (Pbar @ mem.x[mi][..., None])[..., 0]
        Cdec = precision(Pdec)
        xdec = (Cdec @ y[..., None])[..., 0]
        D = D.copy()
        D[rows, k] = pair_mahalanobis(xdec, Cdec, s.xs[js], s.Cs[js])
        return D
