"""DBSCAN (Ester et al., 1996) on a KD-tree.

Same definition as ``sklearn.cluster.DBSCAN`` with the Euclidean metric: a point is *core*
when at least ``min_samples`` points (itself included) lie within ``eps``; clusters are the
connected components of core points under the ``eps``-neighbour relation, and a non-core
point within ``eps`` of a core point joins that core point's cluster (the nearest one when
it borders several); the rest is noise (label -1). Written on SciPy's ``cKDTree`` and
``connected_components`` because radar frames are small (tens of points) and the per-call
overhead of a general estimator dominates there.
"""

from __future__ import annotations

import numpy as np

#: Below this many points the dense path (an n x n distance matrix) is faster.
DENSE_MAX_POINTS = 300


def _dense_dbscan(X: np.ndarray, eps: float, min_samples: int) -> np.ndarray:
    n = len(X)
    d2 = ((X[:, None, :] - X[None, :, :]) ** 2).sum(-1)
    adj = d2 <= eps * eps
    core = adj.sum(1) >= min_samples
    labels = np.full(n, -1, dtype=np.int64)
    if not core.any():
        return labels
    ci = np.flatnonzero(core)
    A = adj[np.ix_(ci, ci)]
    lab = np.arange(len(ci))
    while True:  # min-label propagation over the core graph: converges in <= diameter steps
        new = np.where(A, lab[None, :], len(ci)).min(axis=1)
        new = new[new]  # pointer jumping halves the remaining path length
        if np.array_equal(new, lab):
            break
        lab = new
    _, comp = np.unique(lab, return_inverse=True)
    labels[ci] = comp
    border = np.flatnonzero(~core)
    if len(border):
        bd = np.where(adj[np.ix_(border, ci)], d2[np.ix_(border, ci)], np.inf)
        j = bd.argmin(axis=1)
        ok = np.isfinite(bd[np.arange(len(border)), j])
        labels[border[ok]] = comp[j[ok]]
    return labels


def dbscan(X: np.ndarray, eps: float, min_samples: int) -> np.ndarray:
    """Cluster labels of the rows of ``X`` (shape ``(n, d)``): ``0..k-1``, or -1 for noise.

    Cluster numbering follows the smallest point index of each cluster's core points.
    """
    X = np.asarray(X, dtype=float)
    n = len(X)
    labels = np.full(n, -1, dtype=np.int64)
    if n == 0:
        return labels
    if n <= DENSE_MAX_POINTS:
        return _dense_dbscan(X, eps, min_samples)
    # (imported here: a command that fuses the radars' own tracks never clusters points)
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    tree = cKDTree(X)
    pairs = tree.query_pairs(eps, output_type="ndarray")  # (m, 2), i < j, dist <= eps
    degree = np.ones(n, dtype=np.int64)
    if len(pairs):
        np.add.at(degree, pairs[:, 0], 1)
        np.add.at(degree, pairs[:, 1], 1)
    core = degree >= min_samples
    if not core.any():
        return labels
    cc = pairs[core[pairs[:, 0]] & core[pairs[:, 1]]] if len(pairs) else pairs
    core_idx = np.flatnonzero(core)
    remap = np.full(n, -1, dtype=np.int64)
    remap[core_idx] = np.arange(len(core_idx))
    g = coo_matrix(
        (np.ones(len(cc)), (remap[cc[:, 0]], remap[cc[:, 1]])) if len(cc) else ([], ([], [])),
        shape=(len(core_idx), len(core_idx)),
    )
    _, comp = connected_components(g, directed=False)
    labels[core_idx] = comp
    # Border points: nearest core neighbour within eps.
    border = np.flatnonzero(~core)
    if len(border) and len(pairs):
        core_tree = cKDTree(X[core_idx])
        d, j = core_tree.query(X[border], k=1, distance_upper_bound=eps * (1 + 1e-12))
        ok = np.isfinite(d)
        labels[border[ok]] = comp[j[ok]]
    return labels
