"""Compiled self-calibration kernels (Numba): nearest-in-time pairing of two trajectories
and one sample per trajectory sample among inliers, which run some 1500 times a
calibration on a few hundred samples each."""

from __future__ import annotations

import numpy as np
from numba import njit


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
