"""Compiled loops over batches of small matrices, and the fusion slot's steps (Numba).

A fusion slot handles a few 4 x 4 covariances at a time, where the per-call overhead of
NumPy (10-30 us for an ``inv`` or ``eigvalsh`` of a handful of matrices, a microsecond for
any call on a few elements) is most of the cost, not the arithmetic. These kernels do the
same work one matrix at a time in compiled code: the small-matrix linear algebra (inverses,
the PD and condition checks of Sec. V-A, Mahalanobis distances, prediction, change of
frame), and, built on it, each step of a slot of :class:`oracle_radar.fusion.FusionCenter`
(sensor-track preparation, prediction, previous associations, gated costs and the
per-radar Hungarian, the information-form fusion with the sensor-track memory, m/n
management, reporting, the shared area). Self-calibration's two innermost rules
(nearest-in-time pairing of two trajectories; one sample per trajectory sample among
inliers), which run some 1500 times a calibration on a few hundred samples each, are here
too. Each kernel has a NumPy / SciPy reference in ``tests/test_kernels.py``; they agree to
rounding, and the slot's steps exactly (they do the NumPy path's arithmetic in its order).

The kernels take C-contiguous arrays (the callers make them so), so each is compiled for
one signature, once, and cached on disk (``cache=True``): the first run in a fresh
environment compiles them (half a minute), later runs load them. They mostly avoid NumPy's sorts,
fancy indexing and slice assignment, which cost Numba seconds each to compile, in favour of
explicit loops, and recursion, which its disk cache does not keep.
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
def _surely_well_conditioned(M, c_max, eps):
    """Whether Gershgorin's discs prove that the symmetric (d, d) matrix ``M`` needs
    neither repair of :func:`needs_repair`: every eigenvalue lies in ``[lo, hi]``, ``lo =
    min_i (M_ii - sum_j!=i |M_ij|)``, ``hi`` the like maximum; with a margin far above the
    rounding of :func:`eig_range`, so a True here is what the eigenvalues would say (a
    False only means: compute them)."""
    d = M.shape[0]
    lo = np.inf
    hi = -np.inf
    for i in range(d):
        r = 0.0
        for j in range(d):
            if j != i:
                r += abs(M[i, j])
        lo = min(lo, M[i, i] - r)
        hi = max(hi, M[i, i] + r)
    scale = max(abs(hi), 1.0)
    if not lo > eps * scale + 1e-12 * scale:
        return False
    return c_max <= 0.0 or hi < c_max * lo * (1.0 - 1e-12)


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
        if _surely_well_conditioned(M, c_max, eps):  # most matrices: no eigenvalues
            continue
        lo, hi = eig_range(M, W)
        scale = max(max(abs(lo), abs(hi)), 1.0)
        bad_pd[k] = lo <= eps * scale
        if c_max > 0.0 and not bad_pd[k]:
            bad_cond[k] = hi > c_max * lo
        if bad_pd[k] or bad_cond[k]:
            n_bad += 1
    return Cs, bad_pd, bad_cond, n_bad


@njit(cache=True)
def _cholesky_succeeds(S, L):
    """Whether the Cholesky factorisation of the symmetric (d, d) ``S`` (into the work
    matrix ``L``) meets only positive pivots. It is backward stable, so then ``S`` is
    positive definite up to rounding of order ``1e-16 |S|``: far inside :func:`psd_mask`'s
    bound ``-tol max(1, |largest eigenvalue|)`` (a False only means: compute the
    eigenvalues)."""
    d = S.shape[0]
    for j in range(d):
        s = S[j, j]
        for m in range(j):
            s -= L[j, m] * L[j, m]
        if not s > 0.0:
            return False
        L[j, j] = np.sqrt(s)
        for i in range(j + 1, d):
            s = S[i, j]
            for m in range(j):
                s -= L[i, m] * L[j, m]
            L[i, j] = s / L[j, j]
    return True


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
    if _cholesky_succeeds(S, W):  # positive definite to rounding: far inside the bound
        return True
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
def _mahalanobis(xa, Ca, i, xb, Cb, j, L, z):
    """Squared Mahalanobis distance of row ``i`` of ``(xa, Ca)`` to row ``j`` of ``(xb,
    Cb)``, by Cholesky of the summed covariance into the work arrays ``L`` (d, d) and ``z``
    (d,); ``inf`` where that sum is not positive definite."""
    d = xa.shape[1]
    for c in range(d):
        s = Ca[i, c, c] + Cb[j, c, c]
        for m in range(c):
            s -= L[c, m] * L[c, m]
        if not s > 0.0:
            return np.inf
        L[c, c] = np.sqrt(s)
        for r in range(c + 1, d):
            s = Ca[i, r, c] + Cb[j, r, c]
            for m in range(c):
                s -= L[r, m] * L[c, m]
            L[r, c] = s / L[c, c]
    acc = 0.0
    for r in range(d):  # forward substitution L z = dx: the distance is |z|^2
        s = xa[i, r] - xb[j, r]
        for m in range(r):
            s -= L[r, m] * z[m]
        z[r] = s / L[r, r]
        acc += z[r] * z[r]
    return acc


@njit(cache=True)
def pair_mahalanobis(xa, Ca, xb, Cb):
    """Squared Mahalanobis distances ``(xa_k - xb_k)^T (Ca_k + Cb_k)^-1 (xa_k - xb_k)`` of
    paired rows (n, d) and (n, d, d) (:func:`_mahalanobis`)."""
    n, d = xa.shape[0], xa.shape[1]
    out = np.empty(n)
    L = np.empty((d, d))
    z = np.empty(d)
    for k in range(n):
        out[k] = _mahalanobis(xa, Ca, k, xb, Cb, k, L, z)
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
def _stable_order(v):
    """The stable ascending order of the few values ``v`` (insertion sort: for the handful
    of rows of a slot, and far quicker to compile than NumPy's sorts)."""
    n = v.shape[0]
    o = np.arange(n)
    for i in range(1, n):
        k = o[i]
        j = i - 1
        while j >= 0 and v[o[j]] > v[k]:
            o[j + 1] = o[j]
            j -= 1
        o[j + 1] = k
    return o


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
def close_pairs(xy, fed, since, dist):
    """Pairs ``(a, b)``, ``a < b``, of points ``xy`` (n, 2) closer than ``dist`` (row-major
    order), and whether some column of ``fed`` (n, radars) holds one slot ``>= since`` for
    both (a radar fed both tracks in one slot of the window)."""
    n = xy.shape[0]
    a = np.empty(n * (n - 1) // 2 if n > 1 else 0, dtype=np.int64)
    b = np.empty_like(a)
    both = np.zeros(a.shape[0], dtype=np.bool_)
    k = 0
    for i in range(n):
        for j in range(i + 1, n):
            dx = xy[i, 0] - xy[j, 0]
            dy = xy[i, 1] - xy[j, 1]
            if np.sqrt(dx * dx + dy * dy) < dist:
                a[k], b[k] = i, j
                for r in range(fed.shape[1]):
                    if fed[i, r] == fed[j, r] and fed[i, r] >= since:
                        both[k] = True
                k += 1
    return a[:k], b[:k], both[:k]


@njit(cache=True)
def gated_costs(xa, Ca, xb, Cb, gate):
    """The (M, N) squared Mahalanobis distances of every row of ``(xa, Ca)`` to every row
    of ``(xb, Cb)`` (:func:`pair_mahalanobis`), computed only where the pair can be inside
    ``gate``: ``|dp|^2 <= gate (tr Ca_p + tr Cb_p)`` (``p``: the position block, a lower
    bound of the distance); ``inf`` elsewhere."""
    M, N, d = xa.shape[0], xb.shape[0], xa.shape[1]
    D = np.full((M, N), np.inf)
    L = np.empty((d, d))
    z = np.empty(d)
    for i in range(M):
        ta = Ca[i, 0, 0] + Ca[i, 1, 1]
        for j in range(N):
            d0 = xa[i, 0] - xb[j, 0]
            d1 = xa[i, 1] - xb[j, 1]
            if d0 * d0 + d1 * d1 <= gate * (ta + (Cb[j, 0, 0] + Cb[j, 1, 1])):
                D[i, j] = _mahalanobis(xa, Ca, i, xb, Cb, j, L, z)
    return D


@njit(cache=True)
def _pairwise_block(a, lo, n):
    """NumPy's sum of at most 128 contiguous float64 values ``a[lo:lo + n]``: sequential
    below 8, else eight running sums added in a tree, then the tail."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r = np.empty(8)
    for k in range(8):
        r[k] = a[lo + k]
    i = 8
    while i < n - (n % 8):
        for k in range(8):
            r[k] += a[lo + i + k]
        i += 8
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True)
def _pairwise_sum(a, n):
    """NumPy's pairwise summation of ``a[:n]`` (the order ``np.sum`` adds a contiguous
    float64 array in: blocks of 128 at most, halves of a multiple of 8 above), so a sum here
    equals NumPy's to the last bit. NumPy recurses; this walks the same tree with a stack
    (Numba's disk cache does not keep recursive functions)."""
    if n <= 128:
        return _pairwise_block(a, 0, n)
    los = np.empty(128, dtype=np.int64)
    ns = np.empty(128, dtype=np.int64)
    state = np.zeros(128, dtype=np.int64)
    vals = np.empty(128)
    top, nv = 0, 0
    los[0], ns[0], state[0] = 0, n, 0
    while top >= 0:
        lo, m = los[top], ns[top]
        if m <= 128:
            vals[nv] = _pairwise_block(a, lo, m)
            nv += 1
            top -= 1
            continue
        n2 = m // 2
        n2 -= n2 % 8
        if state[top] == 0:
            state[top] = 1
            top += 1
            los[top], ns[top], state[top] = lo, n2, 0
        elif state[top] == 1:
            state[top] = 2
            top += 1
            los[top], ns[top], state[top] = lo + n2, m - n2, 0
        else:
            nv -= 1
            vals[nv - 1] = vals[nv - 1] + vals[nv]
            top -= 1
    return vals[0]


@njit(cache=True)
def lsap(cost):
    """Minimum-cost assignment of a finite (nr, nc) cost matrix: rows ``a`` (ascending)
    and columns ``b``, ``min(nr, nc)`` pairs. The shortest augmenting path algorithm
    (Crouse 2016) step for step as SciPy's ``linear_sum_assignment`` runs it, ties
    included, so both give the same pairs."""
    nr0, nc0 = cost.shape[0], cost.shape[1]
    if nr0 == 0 or nc0 == 0:
        e = np.zeros(0, dtype=np.int64)
        return e, e.copy()
    transpose = nc0 < nr0
    nr, nc = (nc0, nr0) if transpose else (nr0, nc0)
    c = np.empty((nr, nc))
    for i in range(nr):
        for j in range(nc):
            c[i, j] = cost[j, i] if transpose else cost[i, j]
    u = np.zeros(nr)
    v = np.zeros(nc)
    spc = np.empty(nc)
    path = np.full(nc, -1, dtype=np.int64)
    col4row = np.full(nr, -1, dtype=np.int64)
    row4col = np.full(nc, -1, dtype=np.int64)
    SR = np.zeros(nr, dtype=np.bool_)
    SC = np.zeros(nc, dtype=np.bool_)
    remaining = np.empty(nc, dtype=np.int64)
    for cur in range(nr):
        for it in range(nc):
            remaining[it] = nc - it - 1
        n_rem = nc
        for i in range(nr):
            SR[i] = False
        for j in range(nc):
            SC[j] = False
            spc[j] = np.inf
        min_val = 0.0
        i = cur
        sink = -1
        while sink == -1:
            index = -1
            lowest = np.inf
            SR[i] = True
            for it in range(n_rem):
                j = remaining[it]
                r = min_val + c[i, j] - u[i] - v[j]
                if r < spc[j]:
                    path[j] = i
                    spc[j] = r
                if spc[j] < lowest or (spc[j] == lowest and row4col[j] == -1):
                    lowest = spc[j]
                    index = it
            min_val = lowest
            j = remaining[index]
            if row4col[j] == -1:
                sink = j
            else:
                i = row4col[j]
            SC[j] = True
            n_rem -= 1
            remaining[index] = remaining[n_rem]
        u[cur] += min_val
        for i in range(nr):
            if SR[i] and i != cur:
                u[i] += min_val - spc[col4row[i]]
        for j in range(nc):
            if SC[j]:
                v[j] -= min_val - spc[j]
        j = sink
        while True:
            i = path[j]
            row4col[j] = i
            j, col4row[i] = col4row[i], j
            if i == cur:
                break
    a = np.empty(nr, dtype=np.int64)
    b = np.empty(nr, dtype=np.int64)
    o = _stable_order(col4row)  # transposed: by the original rows (distinct values)
    for i in range(nr):
        if transpose:
            a[i], b[i] = col4row[o[i]], o[i]
        else:
            a[i], b[i] = i, col4row[i]
    return a, b


@njit(cache=True)
def gated_assign(cost, gate):
    """:func:`oracle_radar.association.assignment.assign` compiled: the minimum-cost
    assignment among pairs with a finite cost ``<= gate``, the most such pairs first (an
    infeasible pair costs twice the summed feasible costs plus one)."""
    nr, nc = cost.shape[0], cost.shape[1]
    feas = np.zeros((nr, nc), dtype=np.bool_)
    vals = np.empty(nr * nc)
    k = 0
    for i in range(nr):
        for j in range(nc):
            if np.isfinite(cost[i, j]) and cost[i, j] <= gate:
                feas[i, j] = True
                vals[k] = abs(cost[i, j])
                k += 1
    if k == 0:
        e = np.zeros(0, dtype=np.int64)
        return e, e.copy()
    big = 2.0 * _pairwise_sum(vals, k) + 1.0
    c = np.empty((nr, nc))
    for i in range(nr):
        for j in range(nc):
            c[i, j] = cost[i, j] if feas[i, j] else big
    a, b = lsap(c)
    k = 0
    for t in range(a.shape[0]):
        if feas[a[t], b[t]]:
            a[k], b[k] = a[t], b[t]
            k += 1
    return a[:k], b[:k]


@njit(cache=True)
def assign_per_radar(D, taken, radar, prev, gate, bonus):
    """One slot's sensor-to-center assignment: costs ``D`` (central tracks x sensor
    tracks), ``taken`` (central tracks x radars: already fed this slot), each sensor
    track's radar and previous central track (``prev``, -1: none). A pair is feasible
    inside ``gate`` where its radar has not fed the central track yet. A track with one
    feasible central track that no other track of its radar can take is assigned as is
    (in row-major order); the rest are solved per radar, in radar order, by
    :func:`gated_assign` on the rows any of them can reach (with ``bonus`` taken off each
    track's previous central track). Returns central and sensor indices of the pairs."""
    M, N = D.shape[0], D.shape[1]
    R = taken.shape[1]
    feas = np.zeros((M, N), dtype=np.bool_)
    n_col = np.zeros(N, dtype=np.int64)
    n_row = np.zeros((M, R), dtype=np.int64)
    for i in range(M):
        for j in range(N):
            if D[i, j] <= gate and not taken[i, radar[j]]:
                feas[i, j] = True
                n_col[j] += 1
                n_row[i, radar[j]] += 1
    oc = np.empty(M * N, dtype=np.int64)
    os_ = np.empty(M * N, dtype=np.int64)
    k = 0
    contested = np.zeros(N, dtype=np.bool_)
    for i in range(M):
        for j in range(N):
            if feas[i, j]:
                if n_col[j] == 1 and n_row[i, radar[j]] == 1:
                    oc[k], os_[k] = i, j
                    k += 1
                else:
                    contested[j] = True
    for r in range(R):
        cols = np.flatnonzero(contested & (radar == r))
        if cols.shape[0] == 0:
            continue
        reach = np.zeros(M, dtype=np.bool_)
        for i in range(M):
            for j in cols:
                if feas[i, j]:
                    reach[i] = True
        rows = np.flatnonzero(reach)
        sub = np.empty((rows.shape[0], cols.shape[0]))
        for a in range(rows.shape[0]):
            for b in range(cols.shape[0]):
                v = D[rows[a], cols[b]]
                if bonus != 0.0:
                    same = 1.0 if prev[cols[b]] == rows[a] else 0.0
                    v = (v - bonus * same if v <= gate else np.inf) + bonus
                sub[a, b] = v
        a, b = gated_assign(sub, gate + bonus)
        for t in range(a.shape[0]):
            oc[k], os_[k] = rows[a[t]], cols[b[t]]
            k += 1
    return oc[:k], os_[:k]


@njit(cache=True)
def _outside_one(eq, x, y):
    """:func:`outside_by` of the one point ``(x, y)``."""
    out = -np.inf
    for f in range(eq.shape[0]):
        out = max(out, x * eq[f, 0] + y * eq[f, 1] + eq[f, 2])
    return out


@njit(cache=True)
def outside_by(eq, xy):
    """How far each point ``xy`` (n, 2) lies outside a convex hull with facet equations
    ``eq`` (F, 3), rows ``(nx, ny, c)`` with ``n . p + c <= 0`` inside (SciPy's
    ``ConvexHull.equations``): the largest ``n . p + c`` (m; <= 0 inside; exact off the
    corners)."""
    out = np.empty(xy.shape[0])
    for i in range(xy.shape[0]):
        out[i] = _outside_one(eq, xy[i, 0], xy[i, 1])
    return out


@njit(cache=True)
def shared_cells(xy, c, fed, since, warm, cell, eq):
    """The fusion center's shared area, one slot: of the tracks ``c`` (mask), those two or
    more radars fed in a slot ``>= since`` (columns of ``fed``; every one of them when
    ``warm``) are ``shared``, those exactly one radar fed are ``lone``. Returns both masks
    and the corners of the ``cell`` m grid cells of the shared tracks' positions ``xy``
    that lie outside the hull ``eq`` (:func:`outside_by` ``> 1e-9``; no rows: every
    corner)."""
    n = xy.shape[0]
    shared = np.zeros(n, dtype=np.bool_)
    lone = np.zeros(n, dtype=np.bool_)
    pts = np.empty((4 * n, 2))
    k = 0
    for i in range(n):
        if not c[i]:
            continue
        recent = 0
        for r in range(fed.shape[1]):
            if fed[i, r] >= since:
                recent += 1
        lone[i] = recent == 1
        if not (recent >= 2 or warm):
            continue
        shared[i] = True
        cx = np.floor(xy[i, 0] / cell)
        cy = np.floor(xy[i, 1] / cell)
        for q in range(4):
            px, py = (cx + (q % 2)) * cell, (cy + (q // 2)) * cell
            if eq.shape[0] == 0 or _outside_one(eq, px, py) > 1e-9:
                pts[k, 0], pts[k, 1] = px, py
                k += 1
    return shared, lone, pts[:k]


@njit(cache=True)
def _popcount(v):
    """Set bits of a uint64."""
    c = 0
    while v:
        v &= v - np.uint64(1)
        c += 1
    return c


@njit(cache=True)
def mn_decide(hits, age, confirmed, confirm_m, confirm_n, keep_m, keep_n):
    """The m/n rules of :mod:`oracle_radar.sensor.lifecycle` on hit histories (uint64 bit
    masks, bit 0 the latest frame), ages and confirmation flags: ``(newly confirmed,
    dead)``."""
    n = hits.shape[0]
    newly = np.zeros(n, dtype=np.bool_)
    dead = np.zeros(n, dtype=np.bool_)
    mc = np.uint64((1 << confirm_n) - 1)
    mk = np.uint64((1 << keep_n) - 1)
    for i in range(n):
        n_c = _popcount(hits[i] & mc)
        newly[i] = not confirmed[i] and n_c >= confirm_m
        if confirmed[i] or newly[i]:
            dead[i] = age[i] >= keep_n and _popcount(hits[i] & mk) < keep_m
        else:
            dead[i] = min(age[i], confirm_n) - n_c > confirm_n - confirm_m
    return newly, dead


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
def gnn_assign(ax, aC, xs, Cs, radar, prev, n_radars, gate, bonus):
    """Global-nearest-neighbour association of one slot: :func:`gated_costs` of the
    association filters ``(ax, aC)`` to the sensor tracks, then :func:`assign_per_radar`
    with no central track fed yet."""
    D = gated_costs(ax, aC, xs, Cs, gate)
    taken = np.zeros((ax.shape[0], n_radars), dtype=np.bool_)
    return assign_per_radar(D, taken, radar, prev, gate, bonus)


@njit(cache=True)
def predict_tracks(cx, cC, ax, aC, mx, mC, mt, T, tau, q):
    """One slot's predictions: central tracks and association filters by the slot ``T``,
    sensor-track memories from their times ``mt`` to ``tau`` (:func:`cv_predict`)."""
    cx, cC = cv_predict(cx, cC, np.full(cx.shape[0], T), q)
    ax, aC = cv_predict(ax, aC, np.full(ax.shape[0], T), q)
    mx, mC = cv_predict(mx, mC, tau - mt, q)
    return cx, cC, ax, aC, mx, mC


#: Slots (frames) an m/n hit history keeps, bit 0 the latest (:mod:`oracle_radar.sensor.lifecycle`).
HISTORY_BITS = 62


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


@njit(cache=True)
def report_mask(conf, fed, age, xy, m, T, unfed_s, since, dist, veto):
    """Which confirmed tracks (``conf``) a slot reports, before the shared-area rule:
    not those no radar fed (``fed``: the last slot each radar fed each track, -1 never)
    for more than ``unfed_s`` (< 0: no such rule), nor the younger (``age``) of two
    confirmed tracks closer than ``dist`` (<= 0: no such rule) in ``xy`` that no radar fed
    both of in one slot ``>= since`` (with ``veto``; without, any two), taken in order of
    the older one's age, so that a chain of three reports only its oldest. Returns the mask
    and how many tracks each rule held back (the second of all confirmed tracks)."""
    n = conf.shape[0]
    c = conf.copy()
    n_unfed = 0
    if unfed_s >= 0.0:
        for i in range(n):
            if c[i]:
                last = fed[i, 0]
                for r in range(1, fed.shape[1]):
                    last = max(last, fed[i, r])
                if (m - last) * T > unfed_s:
                    c[i] = False
                    n_unfed += 1
    n_shadow = 0
    if dist > 0.0:
        idx = np.flatnonzero(conf)
        a, b, both = close_pairs(
            np.ascontiguousarray(xy[idx]), np.ascontiguousarray(fed[idx]), since, dist
        )
        old = np.empty(a.shape[0], dtype=np.int64)
        young = np.empty(a.shape[0], dtype=np.int64)
        k = 0
        for t in range(a.shape[0]):
            if both[t] and veto:
                continue
            i, j = idx[a[t]], idx[b[t]]
            if age[i] >= age[j]:
                old[k], young[k] = i, j
            else:
                old[k], young[k] = j, i
            k += 1
        old, young = old[:k], young[:k]
        shadow = np.zeros(n, dtype=np.bool_)
        for t in _stable_order(-age[old]):  # pair order on ties
            if not shadow[old[t]]:
                shadow[young[t]] = True
        for i in range(n):
            if shadow[i]:
                n_shadow += 1
                c[i] = False
    return c, n_unfed, n_shadow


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


@njit(cache=True)
def mirror_pairs(x, P, age, idx, feeds, radar_xy, d_min, d_max, side_m, younger, chi2_max):
    """The fusion center's mirror-image candidates (:class:`~oracle_radar.fusion.ghosts.
    MirrorWatch`) among the tracks ``idx`` (states ``x`` (n, 4), covariances ``P``, ages in
    slots, ``feeds`` (n, R) which radars fed each lately, radars at ``radar_xy`` (R, 2)):
    every pair ``d_min``-``d_max`` m apart such that no radar that feeds either stands more
    than ``side_m`` beyond their perpendicular bisector on one track's side while one
    stands further than that on the other's (that one is the person ``p``, the other the
    image ``g``), the image at least ``younger`` slots younger, and the image's velocity
    within ``chi2_max`` (squared Mahalanobis, ``M P_p M + P_g``) of the person's mirrored
    in the line (``M = I - 2 n n^T``). Returns ``p``, ``g``, the unit normal ``n`` (k, 2)
    from person to image, the line's offset ``c = n . (x_p + x_g) / 2`` and the standard
    deviations of that offset and of the line's angle (rad)."""
    K = idx.shape[0]
    R = radar_xy.shape[0]
    cap = K * (K - 1) // 2 if K > 1 else 0
    po = np.empty(cap, dtype=np.int64)
    go = np.empty(cap, dtype=np.int64)
    no = np.empty((cap, 2))
    co = np.empty(cap)
    sc = np.empty(cap)
    st = np.empty(cap)
    k = 0
    for u in range(K):
        for w in range(u + 1, K):
            a, b = idx[u], idx[w]
            dx, dy = x[b, 0] - x[a, 0], x[b, 1] - x[a, 1]
            dist = np.sqrt(dx * dx + dy * dy)
            if dist < d_min or dist > d_max:
                continue
            nx, ny = dx / dist, dy / dist  # from a to b
            c = nx * (x[a, 0] + x[b, 0]) / 2 + ny * (x[a, 1] + x[b, 1]) / 2
            seen_a = seen_b = False
            a_side = b_side = False  # a radar clearly on a's / b's side
            a_far = b_far = False  # a radar beyond the margin on a's / b's side
            for r in range(R):
                if feeds[a, r]:
                    seen_a = True
                if feeds[b, r]:
                    seen_b = True
                if not (feeds[a, r] or feeds[b, r]):
                    continue
                side = nx * radar_xy[r, 0] + ny * radar_xy[r, 1] - c  # > 0: b's side
                if side < -side_m:
                    a_side = True
                    a_far = True
                if side > side_m:
                    b_side = True
                    b_far = True
            if not (seen_a and seen_b):
                continue
            if a_side and not b_far:
                p, g, sgn = a, b, 1.0
            elif b_side and not a_far:
                p, g, sgn = b, a, -1.0
            else:
                continue
            if age[g] > age[p] - younger:
                continue
            mx, my = sgn * nx, sgn * ny  # from the person to the image
            M00, M01, M11 = 1 - 2 * mx * mx, -2 * mx * my, 1 - 2 * my * my
            dvx = x[g, 2] - (M00 * x[p, 2] + M01 * x[p, 3])
            dvy = x[g, 3] - (M01 * x[p, 2] + M11 * x[p, 3])
            # S = M P_p M + P_g (velocity blocks)
            A00, A01, A11 = P[p, 2, 2], P[p, 2, 3], P[p, 3, 3]
            B00 = M00 * (M00 * A00 + M01 * A01) + M01 * (M00 * A01 + M01 * A11)
            B01 = M00 * (M01 * A00 + M11 * A01) + M01 * (M01 * A01 + M11 * A11)
            B11 = M01 * (M01 * A00 + M11 * A01) + M11 * (M01 * A01 + M11 * A11)
            S00, S01, S11 = B00 + P[g, 2, 2], B01 + P[g, 2, 3], B11 + P[g, 3, 3]
            det = S00 * S11 - S01 * S01
            if det <= 0:
                continue
            chi2 = (S11 * dvx * dvx - 2 * S01 * dvx * dvy + S00 * dvy * dvy) / det
            if chi2 > chi2_max:
                continue
            Q00 = P[p, 0, 0] + P[g, 0, 0]
            Q01 = P[p, 0, 1] + P[g, 0, 1]
            Q11 = P[p, 1, 1] + P[g, 1, 1]
            vn = mx * mx * Q00 + 2 * mx * my * Q01 + my * my * Q11
            vt = my * my * Q00 - 2 * mx * my * Q01 + mx * mx * Q11
            po[k], go[k] = p, g
            no[k, 0], no[k, 1] = mx, my
            co[k] = sgn * c
            sc[k] = 0.5 * np.sqrt(max(vn, 0.0))
            st[k] = np.sqrt(max(vt, 0.0)) / dist
            k += 1
    return po[:k], go[:k], no[:k], co[:k], sc[:k], st[:k]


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
    same = np.ones(2, dtype=np.bool_)
    fuse_information(x, C, x, C, which, x, C, same, x, C, which, 50.0, True, 1e-9)
    fuse_information(x, C, x[:0], C[:0], which, x, C, same, x, C, which, -1.0, False, 1e-9)
    tid = np.zeros(2, dtype=np.int64)
    f2 = which >= 0
    for ax, c_max in ((x, 50.0), (x[:0], -1.0)):  # with and without association filters
        m = (x.copy(), C.copy(), dt.copy(), tid.copy(), dt.copy(), dt.copy(), tid.copy())
        fuse_and_remember(
            x, C, ax, C[: len(ax)], tid, which, which, x, C, dt, tid, which, f2, f2, *m,
            0.5, c_max, c_max > 0, 1e-9,
        )  # fmt: skip
    sensor_tracks(
        x, C, tid, which, dt, tid + 1, C[:1].copy(), x[:1].copy(), 0.5, 1e4, 1e-9, 50.0, True, 1e-9
    )
    close_pairs(x[:, :2].copy(), tid.reshape(2, 1).copy(), 0, 0.35)
    D = gated_costs(x, C, x, C, 80.0)
    gated_assign(D, 80.0)
    assign_per_radar(D, np.zeros((2, 1), dtype=np.bool_), which, which, 80.0, 0.0)
    sh = shared_cells(
        x[:, :2].copy(), which >= 0, tid.reshape(2, 1).copy(), 0, True, 0.25, x[:0, :3].copy()
    )
    outside_by(np.ones((3, 3)), sh[2])
    mn_decide(np.zeros(2, dtype=np.uint64), which, which >= 0, 2, 3, 1, 10)
    previous_associations(which, which, which, dt, which, 0.5, 0.1)
    gnn_assign(x, C, x, C, which, which, 1, 80.0, 0.0)
    predict_tracks(x, C, x, C, x, C, dt, 0.1, 0.5, 0.5)
    manage_tracks(np.zeros(2, dtype=np.uint64), which >= 0, which, which >= 0, 1, 1, 1, 10)
    report_mask(
        which >= 0, tid.reshape(2, 1).copy(), which, x[:, :2].copy(), 3, 0.1, 1.0, 0, 0.35, True
    )
    best_per_key(which, dt, which >= 0, 1)
    nearest_in_time(dt, dt, 0.1)
    mirror_pairs(x, C, which, which, np.ones((2, 1), dtype=np.bool_), x[:1, :2].copy(),
                 0.6, 6.0, 0.4, 15.0, 9.21)  # fmt: skip
