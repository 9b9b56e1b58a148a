"""What becomes of the sensor tracks no central track took: absorbed into a confirmed
central track they duplicate, or grouped across radars into new tentative central tracks
(sensor-to-sensor association, radar after radar, Eq. 12-13)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from oracle_radar.association.assignment import assign
from oracle_radar.fusion.associate import gated_costs, pair_mahalanobis
from oracle_radar.fusion.rules import fuse_independent
from oracle_radar.fusion.slot import SlotTracks

if TYPE_CHECKING:
    from oracle_radar.fusion.center import FusionCenter


class Absorb:
    """A leftover inside ``gate`` of a confirmed central track is that person seen twice (a
    radar's duplicate, or a track its radar already gave to another central track): it
    starts nothing. Not absorbed: one the consistency check took off a central track
    (another person), and, with ``second_person_gate``, leftovers of two radars that agree
    with each other there and lie beside one central track that both radars feed this slot
    with another track (each radar sees two people there: the second person)."""

    def __init__(self, gate: float, second_person_gate: float | None) -> None:
        self.gate, self.second_person_gate = gate, second_person_gate

    def __call__(self, fc: FusionCenter, s: SlotTracks, rest: np.ndarray) -> np.ndarray:
        """The leftovers ``rest`` not absorbed."""
        tr = fc.tracks
        if not (len(rest) and tr.conf.any()):
            return rest
        ax, aC = tr.associating()
        conf = np.flatnonzero(tr.conf)
        D = gated_costs(ax[conf], aC[conf], s.xs[rest], s.Cs[rest], self.gate)
        if self.second_person_gate is not None:
            D = self._second_person(fc, s, D, conf, rest)
        near = (D.min(axis=0) <= self.gate) & ~s.ejected[rest]
        fc.stats.absorbed += int(near.sum())
        return rest[~near]

    def _second_person(self, fc: FusionCenter, s: SlotTracks, D, conf, rest) -> np.ndarray:
        """The absorb costs ``D`` (confirmed central tracks ``conf`` x leftovers ``rest``)
        with the leftovers that are a second person set to ``inf``. Two people who start
        side by side are one cluster for every radar, so one central track holds both;
        later the radars resolve them, and absorbing the second person's tracks would keep
        them under one track for good."""
        ridx, xs, Cs = s.ridx, s.xs, s.Cs
        fed = (fc.tracks.fed[conf][:, ridx[rest]] == s.m) & (D <= self.gate)
        cand = np.flatnonzero(fed.any(axis=0))
        if len(cand) < 2:
            return D
        host = np.where(fed[:, cand], D[:, cand], np.inf).argmin(axis=0)
        i, j = np.triu_indices(len(cand), 1)
        i_s, j_s = rest[cand[i]], rest[cand[j]]
        pair = (host[i] == host[j]) & (ridx[i_s] != ridx[j_s])
        if not pair.any():
            return D
        i, j, i_s, j_s = i[pair], j[pair], i_s[pair], j_s[pair]
        d2 = pair_mahalanobis(xs[i_s, :2], Cs[i_s, :2, :2], xs[j_s, :2], Cs[j_s, :2, :2])
        agree = d2 <= self.second_person_gate
        if agree.any():
            second = np.unique(cand[np.concatenate([i[agree], j[agree]])])
            D = D.copy()
            D[:, second] = np.inf
            fc.stats.second_people += len(second)
        return D


def start_tracks(fc: FusionCenter, s: SlotTracks, rest: np.ndarray, gate: float) -> int:
    """Group the leftovers ``rest`` radar after radar (a gated Hungarian against the groups
    so far, fusing matches as independent) and start a tentative central track per group.
    Returns how many started (appended to ``fc.tracks``)."""
    cfg = fc.config
    ridx, xs, Cs = s.ridx, s.xs, s.Cs
    gx = np.zeros((0, 4))
    gC = np.zeros((0, 4, 4))
    owner_of = np.full(len(s), -1, dtype=np.int64)  # group of each leftover track
    for r in np.unique(ridx[rest]):
        js = rest[ridx[rest] == r]
        take = np.zeros(len(js), dtype=bool)
        if len(gx):
            a, b = assign(gated_costs(gx, gC, xs[js], Cs[js], gate), gate)
            if len(a):
                gx[a], gC[a] = fuse_independent(
                    gx[a],
                    gC[a],
                    xs[js[b]],
                    Cs[js[b]],
                    counters=fc.repairs,
                    c_max=cfg.c_max,
                    site="ss",
                    scale_free=fc.scale_free,
                )
                owner_of[js[b]] = a
                take[b] = True
                fc.stats.ss_fused += len(a)
        new = js[~take]
        owner_of[new] = len(gx) + np.arange(len(new))
        gx = np.concatenate([gx, xs[new]])
        gC = np.concatenate([gC, Cs[new]])
    n_new = len(gx)
    ids = np.arange(fc.next_id, fc.next_id + n_new, dtype=np.int64)
    fc.next_id += n_new
    fed = np.full((n_new, len(fc.poses)), -1, dtype=np.int64)
    fed[owner_of[rest], ridx[rest]] = fc.m
    fc.tracks.append(gx, gC, ids, fed)
    fc.stats.started += n_new
    fc.memory.store(
        s.keys[rest],
        xs[rest],
        Cs[rest],
        s.tau,
        ids[owner_of[rest]],
        np.full(len(rest), s.tau),
        s.var[rest],
    )
    return n_new
