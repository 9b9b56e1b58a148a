"""Compiled association kernels (Numba): gated Mahalanobis costs, the Hungarian algorithm
(``lsap``, checked against SciPy's), and the per-radar assignment of a fusion slot."""

from __future__ import annotations

import numpy as np
from numba import njit

from oracle_radar.filters.linalg import _mahalanobis, _pairwise_sum, _stable_order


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
def assign_per_radar(D, taken, radar, gate):
    """One slot's sensor-to-center assignment: costs ``D`` (central tracks x sensor
    tracks), ``taken`` (central tracks x radars: already fed this slot) and each sensor
    track's radar. A pair is feasible
    inside ``gate`` where its radar has not fed the central track yet. A track with one
    feasible central track that no other track of its radar can take is assigned as is
    (in row-major order); the rest are solved per radar, in radar order, by
    :func:`gated_assign` on the rows any of them can reach. Returns central and sensor
    indices of the pairs."""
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
                sub[a, b] = D[rows[a], cols[b]]
        a, b = gated_assign(sub, gate)
        for t in range(a.shape[0]):
            oc[k], os_[k] = rows[a[t]], cols[b[t]]
            k += 1
    return oc[:k], os_[:k]


@njit(cache=True)
def gnn_assign(ax, aC, xs, Cs, radar, n_radars, gate):
    """Global-nearest-neighbour association of one slot: :func:`gated_costs` of the
    association filters ``(ax, aC)`` to the sensor tracks, then :func:`assign_per_radar`
    with no central track fed yet."""
    D = gated_costs(ax, aC, xs, Cs, gate)
    taken = np.zeros((ax.shape[0], n_radars), dtype=np.bool_)
    return assign_per_radar(D, taken, radar, gate)
