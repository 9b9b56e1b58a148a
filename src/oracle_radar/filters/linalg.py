"""Compiled small-matrix linear algebra (Numba): inverses, the PD and condition checks of
Sec. V-A, Mahalanobis distances, CV prediction, change of frame, information sums, and the
m-of-n decision of track logic.

A fusion slot handles a few 4 x 4 covariances at a time, where the per-call overhead of
NumPy (10-30 us for an ``inv`` or ``eigvalsh`` of a handful of matrices, a microsecond for
any call on a few elements) is most of the cost, not the arithmetic; these kernels do the
same work one matrix at a time in compiled code. Each has a NumPy / SciPy reference in
``tests/test_kernels.py``.

The kernels (here and in the association's, fusion's and calibration's ``kernels``
modules) take C-contiguous arrays (the callers make them so), so each is compiled for one
signature, once, and cached on disk (``cache=True``): the first run in a fresh environment
compiles them, later runs load them. They mostly avoid NumPy's sorts, fancy indexing and
slice assignment, which cost Numba seconds each to compile, in favour of explicit loops,
and recursion, which its disk cache does not keep. Numba's cache checks only the file a
kernel is defined in: a kernel of another module that calls one of these keeps its cached
code after this file changes, so clear the caches after editing it (``find src -name
'*.nbi' -delete``; a fresh checkout has none).
"""

from __future__ import annotations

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


#: Slots (frames) an m/n hit history keeps, bit 0 the latest (:mod:`oracle_radar.sensor.lifecycle`).
HISTORY_BITS = 62
