"""Compiled steps of a fusion slot (Numba): sensor-track preparation, prediction, previous
associations, the information-form fusion with the sensor-track memory and m/n management
(the reporting filters' kernels are in :mod:`~oracle_radar.fusion.report_kernels`); and
:func:`warm_up`, which compiles or loads every kernel a fusion run uses before its first
slot. The slot's steps do the NumPy path's
arithmetic in its order (``tests/test_kernels.py``, ``oracle bench digest``)."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from functools import cache
from pathlib import Path

import numpy as np
from numba import njit

from oracle_radar.association.kernels import assign_per_radar, gated_assign, gated_costs, gnn_assign
from oracle_radar.calibration.kernels import best_per_key, nearest_in_time
from oracle_radar.filters.linalg import (
    HISTORY_BITS,
    _stable_order,
    cv_predict,
    inv_sym,
    matvec,
    mn_decide,
    needs_repair,
    pair_mahalanobis,
    psd_mask,
    scatter_add,
    to_frame_and_predict,
    valid_tracks,
)
from oracle_radar.fusion.report_kernels import (
    bounce_images,
    cells_outside,
    close_pairs,
    convex_hull,
    mirror_pairs,
    outside_by,
    report_mask,
    shared_cells,
)


@njit(cache=True)
def fuse_information(cx, cC, ax, aC, pc, xs, Cs, same, mx, mC, mi, c_max, scale_free, eps):
    """A slot's sensor-to-center fusion in information form, all pairs at once, in place:
    each central track ``pc[k]`` of ``(cx, cC)`` gains ``P_s - P_bar`` and ``P_s x_s -
    P_bar x_bar`` of pair ``k`` (sensor track ``(xs[k], Cs[k])``; ``P_bar`` from the
    sensor's previous estimate, rows ``mi`` of ``(mx, mC)`` in turn, only where
    ``same[k]``), and, when ``ax`` has rows, the association filters ``pc[k]`` of ``(ax,
    aC)`` gain ``P_s`` and ``P_s x_s``. The central precisions are symmetrised, inverted,
    and the covariances symmetrised, exactly as the NumPy path of :class:`FusionCenter`
    does. The repairs of Sec. V-A are left to that path: when a central precision or a
    fused covariance needs PD repair or ridge regularisation (``c_max <= 0``: no ridge),
    nothing is changed and -1 returned. Returns how many tracks were fused (of each
    kind)."""
    o = _stable_order(pc)  # u: the central tracks fused, ascending; pos: each pair's
    u = np.empty(pc.shape[0], dtype=np.int64)
    pos = np.empty(pc.shape[0], dtype=np.int64)
    n = 0
    for k in o:
        if n == 0 or u[n - 1] != pc[k]:
            u[n] = pc[k]
            n += 1
        pos[k] = n - 1
    J = 2 if ax.shape[0] > 0 else 1
    R = J * n
    X = np.empty((R, 4))
    C = np.empty((R, 4, 4))
    for i in range(n):
        for a in range(4):
            X[i, a] = cx[u[i], a]
            if J == 2:
                X[n + i, a] = ax[u[i], a]
            for b in range(4):
                C[i, a, b] = cC[u[i], a, b]
                if J == 2:
                    C[n + i, a, b] = aC[u[i], a, b]
    Pu = inv_sym(C)
    P = Pu.copy()
    y = matvec(Pu, X)
    Ps = inv_sym(Cs)
    dys = matvec(Ps, xs)
    dP = Ps.copy()
    dy = dys.copy()
    S = mi.shape[0]
    if S > 0:
        mCs = np.empty((S, 4, 4))
        mxs = np.empty((S, 4))
        for k in range(S):
            for a in range(4):
                mxs[k, a] = mx[mi[k], a]
                for b in range(4):
                    mCs[k, a, b] = mC[mi[k], a, b]
        Pbar = inv_sym(mCs)
        ybar = matvec(Pbar, mxs)
        b = 0
        for k in range(pos.shape[0]):
            if same[k]:
                for i in range(4):
                    dy[k, i] -= ybar[b, i]
                    for j in range(4):
                        dP[k, i, j] -= Pbar[b, i, j]
                b += 1
    scatter_add(P, y, pos, dP, dy)
    if J == 2:
        pos2 = np.empty_like(pos)
        for k in range(pos.shape[0]):
            pos2[k] = pos[k] + n
        scatter_add(P, y, pos2, Ps, dys)
    Pn = np.empty((n, 4, 4))
    for i in range(n):
        for a in range(4):
            for b in range(4):
                Pn[i, a, b] = P[i, a, b]
    Pc, _, _, nb = needs_repair(Pn, c_max, scale_free, eps)
    if nb:
        return -1
    for i in range(n):
        for a in range(4):
            for b in range(4):
                P[i, a, b] = Pc[i, a, b]
    Cn, _, _, nb = needs_repair(inv_sym(P), c_max, scale_free, eps)
    if nb:
        return -1
    xn = matvec(Cn, y)
    for i in range(n):
        for a in range(4):
            cx[u[i], a] = xn[i, a]
            if J == 2:
                ax[u[i], a] = xn[n + i, a]
            for b in range(4):
                cC[u[i], a, b] = Cn[i, a, b]
                if J == 2:
                    aC[u[i], a, b] = Cn[n + i, a, b]
    return n


@njit(cache=True)
def fuse_and_remember(
    cx, cC, ax, aC, cid, pc, ps, xs, Cs, var, strike, midx, found, recent,
    mx, mC, mt, mcentral, mfused_t, mvar, mstrike, tau, c_max, scale_free, eps,
):  # fmt: skip
    """A slot's sensor-to-center fusion by the "decorrelation" rule, in place: pair ``k``
    fuses sensor track ``ps[k]`` (of ``xs, Cs``) into central track ``pc[k]``, with the
    sensor's previous estimate taken out (:func:`fuse_information`) where the memory row
    ``midx`` of that track was ``found``, fused ``recent`` -ly and into this central track
    (id ``cid[pc[k]]``); then each pair's memory row keeps the track's state, covariance,
    reported variance, strike count and central id, at ``tau``, when every pair's row
    exists. Returns how many central tracks were fused (-1: a repair is due, nothing
    changed), how many pairs were decorrelated, and whether the memory was written."""
    K = pc.shape[0]
    same = np.zeros(K, dtype=np.bool_)
    n_same = 0
    all_found = True
    for k in range(K):
        s = ps[k]
        if found[s]:
            same[k] = recent[s] and mcentral[midx[s]] == cid[pc[k]]
        else:
            all_found = False
        if same[k]:
            n_same += 1
    mi = np.empty(n_same, dtype=np.int64)
    b = 0
    for k in range(K):
        if same[k]:
            mi[b] = midx[ps[k]]
            b += 1
    xk = np.empty((K, 4))
    Ck = np.empty((K, 4, 4))
    for k in range(K):
        for i in range(4):
            xk[k, i] = xs[ps[k], i]
            for j in range(4):
                Ck[k, i, j] = Cs[ps[k], i, j]
    n = fuse_information(cx, cC, ax, aC, pc, xk, Ck, same, mx, mC, mi, c_max, scale_free, eps)
    if n < 0 or not all_found:
        return n, n_same, False
    for k in range(K):
        r = midx[ps[k]]
        for i in range(4):
            mx[r, i] = xk[k, i]
            for j in range(4):
                mC[r, i, j] = Ck[k, i, j]
        mt[r] = tau
        mcentral[r] = cid[pc[k]]
        mfused_t[r] = tau
        mvar[r] = var[ps[k]]
        mstrike[r] = strike[k]
    return n, n_same, True


@njit(cache=True)
def sensor_tracks(x, C, tids, radar, dt, counts, R, t, q, bound, tol, c_max, scale_free, eps):
    """A slot's sensor tracks made ready to associate, from track sets of ``counts`` tracks
    each (the rows of ``x``, ``C``, ``tids`` in turn), set ``i`` from radar ``radar[i]``
    and ``dt[i]`` s before the slot: those :func:`valid_tracks` passes with an id in ``[0,
    2**32)`` (the rest are dropped: ``ok`` says which), moved into the central frame and
    propagated (:func:`to_frame_and_predict`), their covariances symmetrised as
    :func:`needs_repair` does. Returns ``ok``, and of the kept tracks the radar index, the
    memory key ``radar << 32 | id``, the states, covariances, reported position variances
    (trace of the position block, before the move), and how many covariances need a Sec.
    V-A repair (the caller repairs them)."""
    n = x.shape[0]
    r_all = np.empty(n, dtype=np.int64)
    dt_all = np.empty(n)
    k = 0
    for i in range(counts.shape[0]):
        for _ in range(counts[i]):
            r_all[k] = radar[i]
            dt_all[k] = dt[i]
            k += 1
    ok = valid_tracks(x, C, bound, tol)
    n_ok = 0
    for k in range(n):
        if tids[k] < 0 or tids[k] >= 4294967296:
            ok[k] = False
        if ok[k]:
            n_ok += 1
    xk = np.empty((n_ok, 4))
    Ck = np.empty((n_ok, 4, 4))
    rk = np.empty(n_ok, dtype=np.int64)
    dk = np.empty(n_ok)
    keys = np.empty(n_ok, dtype=np.int64)
    var = np.empty(n_ok)
    j = 0
    for k in range(n):
        if not ok[k]:
            continue
        for a in range(4):
            xk[j, a] = x[k, a]
            for b in range(4):
                Ck[j, a, b] = C[k, a, b]
        rk[j] = r_all[k]
        dk[j] = dt_all[k]
        keys[j] = (r_all[k] << 32) | tids[k]
        var[j] = C[k, 0, 0] + C[k, 1, 1]
        j += 1
    xp, Cp = to_frame_and_predict(xk, Ck, R, t, rk, dk, q)
    Cs, _, _, n_bad = needs_repair(Cp, c_max, scale_free, eps)
    return ok, rk, keys, xp, Cs, var, n_bad


@njit(cache=True)
def previous_associations(cid, mkey, mcentral, mfused_t, keys, tau, t_th):
    """For each sensor track ``keys`` (n,): its row in the memory (sorted ``mkey``; ``idx``
    and whether ``found``), the index among the central ids ``cid`` (sorted) of the central
    track it was last fused into (-1: none, or that track is gone), and whether that
    fusion was within ``t_th`` of ``tau`` (``recent``)."""
    n, L, M = keys.shape[0], mkey.shape[0], cid.shape[0]
    idx = np.searchsorted(mkey, keys)
    found = np.zeros(n, dtype=np.bool_)
    ci = np.full(n, -1, dtype=np.int64)
    recent = np.zeros(n, dtype=np.bool_)
    for k in range(n):
        i = idx[k]
        if i < L and mkey[i] == keys[k]:
            found[k] = True
            recent[k] = (tau - mfused_t[i]) <= t_th
            prev = mcentral[i]
            if prev >= 0:
                c = np.searchsorted(cid, prev)
                if c < M and cid[c] == prev:
                    ci[k] = c
    return idx, found, ci, recent


@njit(cache=True)
def predict_tracks(cx, cC, ax, aC, mx, mC, mt, T, tau, q):
    """One slot's predictions: central tracks and association filters by the slot ``T``,
    sensor-track memories from their times ``mt`` to ``tau`` (:func:`cv_predict`)."""
    cx, cC = cv_predict(cx, cC, np.full(cx.shape[0], T), q)
    ax, aC = cv_predict(ax, aC, np.full(ax.shape[0], T), q)
    mx, mC = cv_predict(mx, mC, tau - mt, q)
    return cx, cC, ax, aC, mx, mC


@njit(cache=True)
def manage_tracks(hits, hit, age, confirmed, confirm_m, confirm_n, keep_m, keep_n):
    """One slot of m/n track management: this slot's ``hit`` shifted into the histories
    (62 slots kept), every age one up, then :func:`mn_decide`. Returns the histories, the
    ages, and the newly confirmed and dead masks."""
    n = hits.shape[0]
    h = np.empty(n, dtype=np.uint64)
    a = np.empty(n, dtype=np.int64)
    keep = np.uint64((1 << HISTORY_BITS) - 1)
    for i in range(n):
        h[i] = ((hits[i] << np.uint64(1)) | np.uint64(1 if hit[i] else 0)) & keep
        a[i] = age[i] + 1
    newly, dead = mn_decide(h, a, confirmed, confirm_m, confirm_n, keep_m, keep_n)
    return h, a, newly, dead


def _samples():
    """Small inputs of the kernels' dtypes and layouts, as a fusion run passes them."""
    C = np.tile(np.eye(4), (2, 1, 1))
    which = np.zeros(2, dtype=np.int64)
    return C, np.zeros((2, 4)), np.ones(2), which, np.zeros(2, dtype=np.int64), which >= 0


def _warm_covariances() -> None:
    C, x, dt, which, tid, _ = _samples()
    inv_sym(C)
    needs_repair(C, 50.0, True, 1e-9)
    needs_repair(C, -1.0, False, 1e-9)
    psd_mask(C, 1e-9)
    valid_tracks(x, C, 1e6, 1e-9)
    pair_mahalanobis(x, C, x, C)
    pair_mahalanobis(x[:, :2].copy(), C[:, :2, :2].copy(), x[:, :2].copy(), C[:, :2, :2].copy())
    cv_predict(x, C, dt, 0.5)
    to_frame_and_predict(x, C, C[:1].copy(), x[:1].copy(), which, dt, 0.5)
    scatter_add(C.copy(), x.copy(), which, C, x)
    matvec(C, x)
    sensor_tracks(
        x, C, tid, which, dt, tid + 1, C[:1].copy(), x[:1].copy(), 0.5, 1e4, 1e-9, 50.0, True, 1e-9
    )


def _warm_fusion() -> None:
    C, x, dt, which, tid, f2 = _samples()
    same = np.ones(2, dtype=np.bool_)
    fuse_information(x, C, x, C, which, x, C, same, x, C, which, 50.0, True, 1e-9)
    fuse_information(x, C, x[:0], C[:0], which, x, C, same, x, C, which, -1.0, False, 1e-9)
    for ax, c_max in ((x, 50.0), (x[:0], -1.0)):  # with and without association filters
        m = (x.copy(), C.copy(), dt.copy(), tid.copy(), dt.copy(), dt.copy(), tid.copy())
        fuse_and_remember(
            x, C, ax, C[: len(ax)], tid, which, which, x, C, dt, tid, which, f2, f2, *m,
            0.5, c_max, c_max > 0, 1e-9,
        )  # fmt: skip
    mn_decide(np.zeros(2, dtype=np.uint64), which, which >= 0, 2, 3, 1, 10)
    previous_associations(which, which, which, dt, which, 0.5, 0.1)
    predict_tracks(x, C, x, C, x, C, dt, 0.1, 0.5, 0.5)
    manage_tracks(np.zeros(2, dtype=np.uint64), which >= 0, which, which >= 0, 1, 1, 1, 10)


def _warm_association() -> None:
    C, x, _, which, tid, _ = _samples()
    close_pairs(x[:, :2].copy(), tid.reshape(2, 1).copy(), 0, 0.35)
    D = gated_costs(x, C, x, C, 80.0)
    gated_assign(D, 80.0)
    assign_per_radar(D, np.zeros((2, 1), dtype=np.bool_), which, 80.0)
    gnn_assign(x, C, x, C, which, 1, 80.0)


def _warm_report() -> None:
    C, x, dt, which, tid, _ = _samples()
    sh = shared_cells(
        x[:, :2].copy(), which >= 0, tid.reshape(2, 1).copy(), 0, True, 0.25, x[:0, :3].copy()
    )
    outside_by(np.ones((3, 3)), sh[2])
    convex_hull(np.eye(3)[:, :2].copy())
    cells_outside(x[:, :2].copy(), 0.25, x[:0, :3].copy())
    report_mask(
        which >= 0, tid.reshape(2, 1).copy(), which, x[:, :2].copy(), 3, 0.1, 1.0, 0, 0.35, True
    )
    best_per_key(which, dt, which >= 0, 1)
    nearest_in_time(dt, dt, 0.1)
    mirror_pairs(x, C, which, which, np.ones((2, 1), dtype=np.bool_), x[:1, :2].copy(),
                 0.6, 6.0, 0.4, 15.0, 9.21)  # fmt: skip
    bounce_images(x[:, :2].copy(), which, np.ones((2, 1), dtype=np.bool_), x[:1, :2].copy(),
                  1.5, 0.4)  # fmt: skip


#: Every kernel a fusion run calls, in groups compiled by parallel processes on the first
#: run in an environment, and how long each takes to compile alone (s, with an empty cache
#: on the 2-core machine of docs/results.md): the processes take them longest first, each
#: the next one into the process with the least so far.
_GROUPS = (_warm_covariances, _warm_fusion, _warm_association, _warm_report)
_COMPILE_S = (9.7, 15.0, 11.6, 16.1)

#: The processes compiling groups into the disk cache (:func:`compile_in_background`).
_compiling: list[subprocess.Popen] = []


def _compile_groups(groups: list[int]) -> None:
    """What a compiling process runs: its groups, which Numba writes to its disk cache."""
    for g in groups:
        _GROUPS[g]()


def _kernels():
    """The compiled functions that the groups of :data:`_GROUPS` call (those they call in
    turn are compiled with them)."""
    from numba.core.registry import CPUDispatcher

    names = dict.fromkeys(n for group in _GROUPS for n in group.__code__.co_names)
    return [f for n in names if isinstance(f := globals().get(n), CPUDispatcher)]


def uncached() -> list[str]:
    """The kernels the groups call that have no index in Numba's disk cache yet: every one
    on the first run in an environment (none once they are cached; one whose source changed
    since still has its old index, and is compiled where it is called)."""
    out = []
    for f in _kernels():
        index = getattr(
            getattr(getattr(f, "_cache", None), "_cache_file", None), "_index_path", None
        )
        if index is None:  # a Numba whose cache keeps its index elsewhere: say nothing
            return []
        if not os.path.exists(index):
            out.append(f.py_func.__qualname__)
    return out


def compile_in_background(workers: int | None = None, groups: list[int] | None = None) -> bool:
    """On the first run in an environment (:func:`uncached`), start compiling the kernels
    into Numba's disk cache in ``workers`` other processes (by default one per core, at most
    one per group of :data:`_GROUPS`) and return True: the caller goes on with other work
    (``oracle demo`` simulates meanwhile), and :func:`warm_up` waits for them, then loads
    every kernel from the cache. Returns False, starting nothing, where every kernel is
    cached already, compiling has begun, or this process has warmed up. ``groups``: only
    these of :data:`_GROUPS` (all by default)."""
    if _compiling or _warm_up.cache_info().currsize or not uncached():
        return False
    todo = list(range(len(_GROUPS))) if groups is None else list(groups)
    n = max(1, min(workers or os.cpu_count() or 1, len(todo)))
    # where this process's oracle_radar lies, for a process that would not find it (an
    # interpreter started without this one's path); last, so as to shadow nothing
    src = str(Path(__file__).resolve().parents[2])
    shares: list[list[int]] = [[] for _ in range(n)]
    for g in sorted(todo, key=lambda g: -_COMPILE_S[g]):
        min(shares, key=lambda share: sum(_COMPILE_S[i] for i in share)).append(g)
    for share in shares:
        code = (
            f"import sys; sys.path.append({src!r}); "
            f"from oracle_radar.fusion import kernels; kernels._compile_groups({share})"
        )
        _compiling.append(
            subprocess.Popen(
                [sys.executable, "-c", code],
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
    return True


#: How many :func:`interpreted` blocks are open in this process.
_python = 0


@contextmanager
def interpreted() -> Iterator[None]:
    """Run every compiled function of this package as the Python function it is compiled
    from, for as long as the block lasts, and nothing compiles or waits for compiling:
    for a short run on the first use of an environment, where compiling every kernel
    takes longer than the run itself (``oracle demo``, :func:`oracle_radar.demo.run_demo`).
    The same code does the same arithmetic, only slower (``tests/test_kernels.py``
    compares the fused slots both ways). Each module's name for a kernel (its own, and
    the names other modules imported, before the block or inside it) is the Python
    function inside and the kernel again after it."""
    from numba.core.registry import CPUDispatcher

    global _python

    def ours():
        return [
            vars(m)
            for name, m in list(sys.modules.items())
            if m is not None and name.partition(".")[0] == "oracle_radar"
        ]

    kernel_of = {}
    for names in ours():
        for k, v in list(names.items()):
            if isinstance(v, CPUDispatcher):
                kernel_of[id(v.py_func)] = v
                names[k] = v.py_func
    _python += 1
    try:
        yield
    finally:
        _python -= 1
        if not _python:
            for names in ours():
                for k, v in list(names.items()):
                    if callable(v) and id(v) in kernel_of and kernel_of[id(v)].py_func is v:
                        names[k] = kernel_of[id(v)]


def warm_up() -> None:
    """Compile (in a fresh environment) or load from the disk cache every kernel now, once
    per process, so that the first fusion slot does not pay for it (a live service would
    otherwise be late with its first slots). On the first run in an environment the
    groups compile in parallel processes (:func:`compile_in_background`), and this one
    waits for them; what they did not leave in the cache (a process that failed) is
    compiled here, with a warning. Inside :func:`interpreted`, nothing."""
    if not _python:
        _warm_up()


@cache
def _warm_up() -> None:
    compile_in_background()
    failed = sum(p.wait() != 0 for p in _compiling)
    _compiling.clear()
    if failed:
        warnings.warn(
            f"compiling the kernels in {failed} other process(es) failed; compiling "
            "them here instead",
            RuntimeWarning,
            stacklevel=2,
        )
    for group in _GROUPS:
        group()
