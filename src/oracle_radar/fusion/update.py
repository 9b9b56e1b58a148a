"""The update: fuse every sensor-to-center pair of a slot into its central track (and into
its association filter), and remember what each sensor track sent.

In information form the paper's sequential fusion of one radar after another is a sum, so
all pairs are fused at once: ``P = P_c + sum_s (P_s - P_bar_s)``, ``y = P_c x_c + sum_s (P_s
x_s - P_bar_s x_bar_s)`` (``P_bar`` only for pairs fused into this central track within
T_th: information decorrelation, Eq. 14-15; Eq. 12-13 otherwise). Covariance intersection
(rule "ci") is pairwise and runs round by round. The "decorrelation" rule is compiled
(:func:`kernels.fuse_and_remember`) unless a Sec. V-A repair is due; the NumPy path then
repairs and counts it, with the same arithmetic in the same order.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from oracle_radar.filters import linalg
from oracle_radar.filters.covariance import repair_segments
from oracle_radar.fusion import kernels
from oracle_radar.fusion.rules import fuse_ci, precision, safe
from oracle_radar.fusion.slot import Pairs, SlotTracks

if TYPE_CHECKING:
    from oracle_radar.fusion.center import FusionCenter


def fuse_pairs(fc: FusionCenter, s: SlotTracks, pairs: Pairs) -> None:
    """Fuse the slot's pairs by ``fc.config.rule`` and remember the fused sensor tracks."""
    cfg = fc.config
    if cfg.rule != "ci" and _fuse_compiled(fc, s, pairs):
        return
    tr, mem = fc.tracks, fc.memory
    pc, ps = pairs.pc, pairs.ps
    xs_, Cs_ = s.xs[ps], s.Cs[ps]
    jobs = []
    if cfg.rule == "ci":
        _fuse_ci_rounds(fc, pc, xs_, Cs_)
        Ps = precision(Cs_) if tr.assoc else None
    else:
        same = np.zeros(len(pc), dtype=bool)
        fm = s.found[ps] & s.recent[ps]
        same[fm] = mem.central[s.midx[ps[fm]]] == tr.id[pc[fm]]
        fc.stats.decorrelated_fusions += int(same.sum())
        fc.stats.independent_fusions += int((~same).sum())
        mi = s.midx[ps[same]]
        Ps = precision(Cs_)
        dP = Ps.copy()
        dy = linalg.matvec(Ps, xs_)
        if same.any():
            Pbar = precision(mem.C[mi])
            dP[same] -= Pbar
            dy[same] -= linalg.matvec(Pbar, mem.x[mi])
        jobs.append((tr.x, tr.C, dP, dy, "sc"))
    if tr.assoc:
        # the association filters: every pair fused as if independent
        jobs.append((tr.ax, tr.aC, Ps, linalg.matvec(Ps, xs_), None))
    if jobs:
        _add_information(fc, pc, jobs)
    _remember(fc, s, pairs)


def _remember(fc: FusionCenter, s: SlotTracks, pairs: Pairs) -> None:
    """Each fused sensor track's memory: its state and covariance now, its central track,
    its reported variance and strike count (the memory is as the slot looked it up: the
    fusion is its first change)."""
    ps = pairs.ps
    fc.memory.store(
        s.keys[ps],
        s.xs[ps],
        s.Cs[ps],
        s.tau,
        fc.tracks.id[pairs.pc],
        s.tau,
        s.var[ps],
        pairs.strike,
        found_at=(s.midx[ps], s.found[ps]),
    )


def _fuse_compiled(fc: FusionCenter, s: SlotTracks, pairs: Pairs) -> bool:
    """The "decorrelation" rule's fusion and memory, compiled. False (nothing changed) when
    a precision or covariance needs a Sec. V-A repair."""
    cfg, tr, mem = fc.config, fc.tracks, fc.memory
    ax, aC = tr.filters()
    n, n_same, stored = kernels.fuse_and_remember(
        tr.x,
        tr.C,
        ax,
        aC,
        tr.id,
        pairs.pc,
        pairs.ps,
        s.xs,
        s.Cs,
        s.var,
        pairs.strike,
        s.midx,
        s.found,
        s.recent,
        mem.x,
        mem.C,
        mem.t,
        mem.central,
        mem.fused_t,
        mem.var,
        mem.strike,
        s.tau,
        -1.0 if cfg.c_max is None else float(cfg.c_max),
        fc.scale_free,
        1e-9,
    )
    if n < 0:
        return False
    fc.repairs.checked += (3 if tr.assoc else 2) * n  # as safe(), repair_segments()
    fc.stats.decorrelated_fusions += n_same
    fc.stats.independent_fusions += len(pairs) - n_same
    if not stored:  # a sensor track new to the memory: rows are added
        _remember(fc, s, pairs)
    return True


def _add_information(fc: FusionCenter, pc, jobs) -> None:
    """In place, for each job ``(x, C, dP, dy, site)``: rows ``pc`` of the tracks ``(x, C)``
    gain the information ``(dP, dy)`` (summed per track). ``site``: the repair counters'
    name, the precision repaired too; None: only the covariance (``dP`` is a sum of positive
    definite precisions). The jobs share ``pc`` and are solved as one batch."""
    cfg = fc.config
    u = np.unique(pc)
    n = len(u)
    Pu = precision(np.concatenate([C[u] for _x, C, *_ in jobs]))
    P = Pu.copy()
    y = linalg.matvec(Pu, np.concatenate([x[u] for x, *_ in jobs]))
    pos = np.searchsorted(u, pc)
    for k, (_x, _C, dP, dy, _site) in enumerate(jobs):
        linalg.scatter_add(P, y, pos + k * n, np.ascontiguousarray(dP), dy)
    for k, (*_, site) in enumerate(jobs):
        if site is not None:
            seg = slice(k * n, (k + 1) * n)
            P[seg] = safe(P[seg], fc.repairs, f"{site}:precision", cfg.c_max, fc.scale_free)
    Cn = repair_segments(
        precision(P),
        [(f"{site or 'assoc'}:covariance", n) for *_, site in jobs],
        cfg.c_max,
        scale_free=fc.scale_free,
        counters=fc.repairs,
    )
    for k, (x, C, *_) in enumerate(jobs):
        Ck = Cn[k * n : (k + 1) * n]
        x[u] = linalg.matvec(Ck, y[k * n : (k + 1) * n])
        C[u] = Ck


def _fuse_ci_rounds(fc: FusionCenter, pc, xs_, Cs_) -> None:
    """Covariance intersection is pairwise: fuse each central track with its matched sensor
    tracks one round at a time (round k takes every central's k-th match)."""
    tr = fc.tracks
    order = np.argsort(pc, kind="stable")
    pcs = pc[order]
    rank = np.arange(len(pcs)) - np.searchsorted(pcs, pcs)
    for k in range(int(rank.max()) + 1 if len(rank) else 0):
        sel = order[rank == k]
        c = pc[sel]
        tr.x[c], tr.C[c] = fuse_ci(
            tr.x[c],
            tr.C[c],
            xs_[sel],
            Cs_[sel],
            counters=fc.repairs,
            c_max=fc.config.c_max,
            scale_free=fc.scale_free,
        )
        fc.stats.ci_fusions += len(sel)
