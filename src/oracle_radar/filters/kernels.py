"""Compiled loops over batches of small matrices (Numba).

A fusion slot handles a few 4 x 4 covariances at a time, where the per-call overhead of
NumPy's batched linear algebra (10-30 us for an ``inv`` or ``eigvalsh`` of a handful of
matrices) is most of the cost, not the arithmetic. These kernels do the same work one
matrix at a time in compiled code. Self-calibration's two innermost rules (nearest-in-time
pairing of two trajectories; one sample per trajectory sample among inliers), which run
some 1500 times a calibration on a few hundred samples each, are here too. Each kernel has
a NumPy / SciPy reference in ``tests/test_kernels.py``; they agree to rounding (the two
calibration rules exactly: they only compare numbers).

The kernels take C-contiguous float64 arrays (the wrappers in :mod:`covariance`,
:mod:`kalman` and :mod:`oracle_radar.fusion.rules` make them so), so each is compiled for
one signature, once, and cached on disk (``cache=True``): the first run in a fresh
environment compiles them (a few seconds), later runs load them.
"""

from __future__ import annotations

from functools import cache

import numpy as np
from numba import njit


@njit(cache=True)
def inv_sym(C):
    """Symmetrised inverses of (n, d, d) matrices: ``0.5 (A^-1 + A^-T)``, Gauss-Jordan
    elimination with partial pivoting. A singular matrix gives ``inf`` / ``nan`` rows
    (callers pass positive-definite matrices)."""
    n, d = C.shape[0], C.shape[1]
    out = np.empty_like(C)
    a = np.empty((d, 2 * d))
    for k in range(n):
        for i in range(d):
            for j in range(d):
                a[i, j] = C[k, i, j]
                a[i, d + j] = 1.0 if i == j else 0.0
        for c in range(d):
            p = c
            big = abs(a[c, c])
            for r in range(c + 1, d):
                if abs(a[r, c]) > big:
                    big = abs(a[r, c])
                    p = r
            if p != c:
                for j in range(2 * d):
                    t = a[c, j]
                    a[c, j] = a[p, j]
                    a[p, j] = t
            piv = a[c, c]
            for j in range(2 * d):
                a[c, j] /= piv
            for r in range(d):
                if r != c:
                    f = a[r, c]
                    if f != 0.0:
                        for j in range(2 * d):
                            a[r, j] -= f * a[c, j]
        for i in range(d):
            for j in range(d):
                out[k, i, j] = 0.5 * (a[i, d + j] + a[j, d + i])
    return out


@njit(cache=True)
def eig_range(A, W):
    """Smallest and largest eigenvalue of the symmetric (d, d) matrix ``A`` (only its upper
    triangle is read) by cyclic Jacobi rotations on the work matrix ``W`` (d, d): accurate
    to rounding, and for d = 4 a few sweeps of six rotations, with no allocation or LAPACK
    call per matrix."""
    d = A.shape[0]
    for i in range(d):
        for j in range(i, d):
            W[i, j] = A[i, j]
            W[j, i] = A[i, j]
    for _sweep in range(50):
        off = 0.0
        diag = 0.0
        for i in range(d):
            diag += W[i, i] * W[i, i]
            for j in range(i + 1, d):
                off += W[i, j] * W[i, j]
        if off <= 1e-36 * diag or off == 0.0:
            break
        for p in range(d - 1):
            for q in range(p + 1, d):
                apq = W[p, q]
                if apq == 0.0:
                    continue
                theta = (W[q, q] - W[p, p]) / (2.0 * apq)
                t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / np.sqrt(t * t + 1.0)
                s = t * c
                for k in range(d):  # W <- W J (columns p, q)
                    wkp, wkq = W[k, p], W[k, q]
                    W[k, p] = c * wkp - s * wkq
                    W[k, q] = s * wkp + c * wkq
                for k in range(d):  # W <- J^T W (rows p, q)
                    wpk, wqk = W[p, k], W[q, k]
                    W[p, k] = c * wpk - s * wqk
                    W[q, k] = s * wpk + c * wqk
                W[p, q] = 0.0
                W[q, p] = 0.0
    lo = W[0, 0]
    hi = W[0, 0]
    for i in range(1, d):
        lo = min(lo, W[i, i])
        hi = max(hi, W[i, i])
    return lo, hi


@njit(cache=True)
def needs_repair(C, c_max, scale_free, eps):
    """Of (n, d, d) matrices, symmetrised, which are not positive definite (smallest
    eigenvalue ``<= eps * max(1, |largest|)``, Eq. 16) and which are PD but have a
    condition number above ``c_max`` (Eq. 17-18; ``c_max <= 0``: none), on the correlation
    matrix when ``scale_free``. A matrix with a non-finite entry is neither (as NumPy's
    ``eigvalsh`` gives NaN for it). Returns the symmetrised matrices ``0.5 (C + C^T)``, the
    two masks and how many matrices are in either."""
    n, d = C.shape[0], C.shape[1]
    Cs = np.empty_like(C)
    bad_pd = np.zeros(n, dtype=np.bool_)
    bad_cond = np.zeros(n, dtype=np.bool_)
    n_bad = 0
    M = np.empty((d, d))
    W = np.empty((d, d))
    sd = np.empty(d)
    for k in range(n):
        finite = True
        for i in range(d):
            for j in range(d):
                v = 0.5 * (C[k, i, j] + C[k, j, i])
                Cs[k, i, j] = v
                if not np.isfinite(v):
                    finite = False
        if not finite:
            continue
        for i in range(d):
            sd[i] = np.sqrt(max(Cs[k, i, i], 1e-300)) if scale_free else 1.0
        for i in range(d):
            for j in range(d):
                M[i, j] = Cs[k, i, j] / (sd[i] * sd[j]) if scale_free else Cs[k, i, j]
        lo, hi = eig_range(M, W)
        scale = max(max(abs(lo), abs(hi)), 1.0)
        bad_pd[k] = lo <= eps * scale
        if c_max > 0.0 and not bad_pd[k]:
            bad_cond[k] = hi > c_max * lo
        if bad_pd[k] or bad_cond[k]:
            n_bad += 1
    return Cs, bad_pd, bad_cond, n_bad


@njit(cache=True)
def _psd_one(P, tol, S, W):
    """:func:`psd_mask` of one (d, d) matrix, with work matrices ``S`` and ``W``."""
    d = P.shape[0]
    big = 0.0
    asym = 0.0
    for i in range(d):
        for j in range(d):
            v = P[i, j]
            if not np.isfinite(v):
                return False
            big = max(big, abs(v))
            asym = max(asym, abs(v - P[j, i]))
    if asym > tol * max(1.0, big) + 1e-12:
        return False
    for i in range(d):
        for j in range(d):
            S[i, j] = 0.5 * (P[i, j] + P[j, i])
    lo, hi = eig_range(S, W)
    return lo >= -tol * max(1.0, abs(hi))


@njit(cache=True)
def psd_mask(P, tol):
    """Whether each (n, d, d) matrix is finite, symmetric to ``tol`` relative to its largest
    entry (and ``1e-12`` absolute), and positive semi-definite: smallest eigenvalue of its
    symmetric part ``>= -tol * max(1, |largest eigenvalue|)``."""
    n, d = P.shape[0], P.shape[1]
    out = np.zeros(n, dtype=np.bool_)
    S = np.empty((d, d))
    W = np.empty((d, d))
    for k in range(n):
        out[k] = _psd_one(P[k], tol, S, W)
    return out


@njit(cache=True)
def valid_tracks(x, C, bound, tol):
    """Which tracks (n, d), (n, d, d) may be fused: every state entry finite and within
    ``bound``, every covariance entry within ``bound**2``, the covariance symmetric positive
    semi-definite (:func:`psd_mask`)."""
    n, d = C.shape[0], C.shape[1]
    out = np.zeros(n, dtype=np.bool_)
    S = np.empty((d, d))
    W = np.empty((d, d))
    b2 = bound * bound
    for k in range(n):
        ok = True
        for i in range(x.shape[1]):
            if not abs(x[k, i]) <= bound:  # NaN fails too
                ok = False
        for i in range(d):
            for j in range(d):
                if not abs(C[k, i, j]) <= b2:
                    ok = False
        out[k] = ok and _psd_one(C[k], tol, S, W)
    return out


@njit(cache=True)
def pair_mahalanobis(xa, Ca, xb, Cb):
    """Squared Mahalanobis distances ``(xa_k - xb_k)^T (Ca_k + Cb_k)^-1 (xa_k - xb_k)`` of
    paired rows (n, d) and (n, d, d), by Cholesky of the summed covariance; ``inf`` where
    it is not positive definite."""
    n, d = xa.shape[0], xa.shape[1]
    out = np.empty(n)
    L = np.empty((d, d))
    z = np.empty(d)
    for k in range(n):
        ok = True
        for j in range(d):
            s = Ca[k, j, j] + Cb[k, j, j]
            for m in range(j):
                s -= L[j, m] * L[j, m]
            if not s > 0.0:
                ok = False
                break
            L[j, j] = np.sqrt(s)
            for i in range(j + 1, d):
                s = Ca[k, i, j] + Cb[k, i, j]
                for m in range(j):
                    s -= L[i, m] * L[j, m]
                L[i, j] = s / L[j, j]
        if not ok:
            out[k] = np.inf
            continue
        acc = 0.0
        for i in range(d):  # forward substitution L z = dx: the distance is |z|^2
            s = xa[k, i] - xb[k, i]
            for m in range(i):
                s -= L[i, m] * z[m]
            z[i] = s / L[i, i]
            acc += z[i] * z[i]
        out[k] = acc
    return out


@njit(cache=True)
def cv_predict(x, C, dt, q):
    """Constant-velocity prediction of (n, 4) states and (n, 4, 4) covariances by ``dt``
    (n,) s: ``F x``, ``F C F^T + Q(|dt|)`` with the white-noise acceleration ``Q`` of PSD
    ``q`` (:mod:`oracle_radar.models.motion`), symmetrised."""
    n = x.shape[0]
    xo = np.empty_like(x)
    Co = np.empty_like(C)
    A = np.empty((4, 4))
    for k in range(n):
        h = dt[k]
        xo[k, 0] = x[k, 0] + h * x[k, 2]
        xo[k, 1] = x[k, 1] + h * x[k, 3]
        xo[k, 2] = x[k, 2]
        xo[k, 3] = x[k, 3]
        # A = F C: rows 0, 1 gain h times rows 2, 3
        for j in range(4):
            A[0, j] = C[k, 0, j] + h * C[k, 2, j]
            A[1, j] = C[k, 1, j] + h * C[k, 3, j]
            A[2, j] = C[k, 2, j]
            A[3, j] = C[k, 3, j]
        # F C F^T = A F^T: columns 0, 1 gain h times columns 2, 3
        for i in range(4):
            Co[k, i, 0] = A[i, 0] + h * A[i, 2]
            Co[k, i, 1] = A[i, 1] + h * A[i, 3]
            Co[k, i, 2] = A[i, 2]
            Co[k, i, 3] = A[i, 3]
        a = abs(h)
        q11, q12, q22 = q * a**3 / 3.0, q * a**2 / 2.0, q * a
        for p in range(2):
            Co[k, p, p] += q11
            Co[k, p, p + 2] += q12
            Co[k, p + 2, p] += q12
            Co[k, p + 2, p + 2] += q22
        for i in range(4):
            for j in range(i + 1, 4):
                s = 0.5 * (Co[k, i, j] + Co[k, j, i])
                Co[k, i, j] = s
                Co[k, j, i] = s
    return xo, Co


@njit(cache=True)
def matvec(A, x):
    """``A_k x_k`` for (n, d, d) and (n, d)."""
    n, d = x.shape[0], x.shape[1]
    out = np.zeros((n, d))
    for k in range(n):
        for i in range(d):
            s = 0.0
            for j in range(d):
                s += A[k, i, j] * x[k, j]
            out[k, i] = s
    return out


@njit(cache=True)
def to_frame_and_predict(x, C, R, t, which, dt, q):
    """Tracks (n, 4), (n, 4, 4) moved into another frame, ``R_k x + t_k`` and
    ``R_k C R_k^T`` with ``k = which`` (n,) indexing (m, 4, 4) rotations and (m, 4)
    offsets, then :func:`cv_predict` by ``dt`` (n,)."""
    n = x.shape[0]
    xr = np.empty_like(x)
    Cr = np.empty_like(C)
    A = np.empty((4, 4))
    for k in range(n):
        r = which[k]
        for i in range(4):
            s = t[r, i]
            for j in range(4):
                s += R[r, i, j] * x[k, j]
            xr[k, i] = s
        for i in range(4):
            for j in range(4):
                s = 0.0
                for m in range(4):
                    s += R[r, i, m] * C[k, m, j]
                A[i, j] = s
        for i in range(4):
            for j in range(4):
                s = 0.0
                for m in range(4):
                    s += A[i, m] * R[r, j, m]
                Cr[k, i, j] = s
    return cv_predict(xr, Cr, dt, q)


@njit(cache=True)
def scatter_add(P, y, rows, dP, dy):
    """In place: ``P[rows[k]] += dP[k]`` and ``y[rows[k]] += dy[k]`` (rows may repeat)."""
    d = y.shape[1]
    for k in range(rows.shape[0]):
        r = rows[k]
        for i in range(d):
            y[r, i] += dy[k, i]
            for j in range(d):
                P[r, i, j] += dP[k, i, j]


@njit(cache=True)
def best_per_key(keys, r, mask, n_keys):
    """Of the samples where ``mask`` holds, per key in ``0..n_keys-1`` the one of least
    ``r`` (the lowest index on ties): a boolean mask. Self-calibration's one-sample-per-
    trajectory-sample rule, which NumPy does with a sort."""
    best = np.full(n_keys, -1, dtype=np.int64)
    for i in range(keys.shape[0]):
        if mask[i]:
            k = keys[i]
            if best[k] < 0 or r[i] < r[best[k]]:
                best[k] = i
    out = np.zeros(keys.shape[0], dtype=np.bool_)
    for k in range(n_keys):
        if best[k] >= 0:
            out[best[k]] = True
    return out


@njit(cache=True)
def nearest_in_time(t_ref, t_other, tol_s):
    """Pairs ``(i, j)`` of each reference time with the other time nearest to it (the
    earlier on a tie), within ``tol_s``, each other time kept once for its nearest
    reference time (the earliest on a tie): indices ``i`` ascending, ``j`` and the time
    differences ``d``. Both time arrays increase."""
    n, m = t_ref.shape[0], t_other.shape[0]
    jj = np.empty(n, dtype=np.int64)
    dd = np.empty(n)
    ok = np.zeros(n, dtype=np.bool_)
    best = np.full(m, -1, dtype=np.int64)
    for i in range(n):
        j = np.searchsorted(t_other, t_ref[i])
        j0 = min(max(j - 1, 0), m - 1)
        j1 = min(max(j, 0), m - 1)
        d0 = abs(t_ref[i] - t_other[j0])
        d1 = abs(t_ref[i] - t_other[j1])
        jj[i] = j1 if d1 < d0 else j0
        dd[i] = min(d0, d1)
        if dd[i] <= tol_s:
            ok[i] = True
            b = best[jj[i]]
            if b < 0 or dd[i] < dd[b]:
                best[jj[i]] = i
    oi = np.empty(n, dtype=np.int64)
    oj = np.empty(n, dtype=np.int64)
    od = np.empty(n)
    k = 0
    for i in range(n):
        if ok[i] and best[jj[i]] == i:
            oi[k], oj[k], od[k] = i, jj[i], dd[i]
            k += 1
    return oi[:k], oj[:k], od[:k]


@cache
def warm_up() -> None:
    """Compile (in a fresh environment) or load from the disk cache every kernel now, once
    per process, so that the first fusion slot does not pay for it (a live service would
    otherwise be late with its first slots)."""
    C = np.tile(np.eye(4), (2, 1, 1))
    x = np.zeros((2, 4))
    dt = np.ones(2)
    which = np.zeros(2, dtype=np.int64)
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
    best_per_key(which, dt, which >= 0, 1)
    nearest_in_time(dt, dt, 0.1)
