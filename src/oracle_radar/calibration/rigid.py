"""Closed-form 2-D rigid fit (Kabsch / Umeyama; Sorkine's note cited by the paper).

Minimises ``sum_k w_k || R p_k + t - q_k ||^2`` over proper rotations ``R`` (det = +1) and
translations ``t`` (the squared form: the paper's Eq. 1 writes plain norms, but the SVD
solution it uses minimises squares). With centroids ``p0, q0`` and cross-covariance
``H = sum w (p - p0)(q - q0)^T = U S V^T``: ``R = V diag(1, det(V U^T)) U^T``,
``t = q0 - R p0``; the ``det`` factor rules out reflections.
"""

from __future__ import annotations

import math

import numpy as np

from oracle_radar.models.pose import rotation


def fit_rigid(
    p: np.ndarray, q: np.ndarray, w: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Best rotation ``R`` (2, 2) and translation ``t`` (2,) with ``R p + t ≈ q``.

    Parameters
    ----------
    p, q : (k, 2) corresponding points (``p`` in the radar's frame, ``q`` in the reference's).
    w : (k,) non-negative weights, or None for equal weights.
    """
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    w = np.ones(len(p)) if w is None else np.asarray(w, dtype=float)
    ws = w.sum()
    p0 = (w[:, None] * p).sum(0) / ws
    q0 = (w[:, None] * q).sum(0) / ws
    H = ((p - p0) * w[:, None]).T @ (q - q0)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R = Vt.T @ np.diag([1.0, d]) @ U.T
    return R, q0 - R @ p0


def residuals(p: np.ndarray, q: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Per-point residual norms ``|| R p + t - q ||`` (m)."""
    return np.linalg.norm(p @ R.T + t - q, axis=1)


def unit_vectors(p: np.ndarray) -> np.ndarray:
    """Each point's direction from its radar (the origin); 0 at the origin. ``p``: (..., 2)."""
    return p / np.maximum(np.linalg.norm(p, axis=-1, keepdims=True), 1e-9)


def fit_rigid_with_range_bias(
    p: np.ndarray,
    q: np.ndarray,
    w: np.ndarray | None = None,
    *,
    max_bias_m: float = 0.3,
    prior_m: float = 0.0,
    prior_std_m: float | None = None,
    samples_per_independent: float = 1.0,
    up: np.ndarray | None = None,
    uq: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Rigid fit that also estimates a common range bias ``b`` of both radars.

    A radar sees the near surface of a body, so its centroid lies ``b`` short of the body's
    centre along the line of sight: ``p_true = p + b u_p`` with ``u_p = p / |p|`` (points in
    each radar's own frame, radar at the origin). The model
    ``q + b u_q = R(theta) (p + b u_p) + t`` is solved for ``(theta, t, b)`` with ``b`` in
    ``[0, max_bias_m]``, exactly: for a fixed ``b`` the best ``(theta, t)`` is the Kabsch
    solution, and its cost is ``f(b) = S_p(b) + S_q(b) - 2 |(alpha(b), beta(b))|``, where the
    centred sums of squares ``S`` and the cross-covariance terms ``alpha = H_xx + H_yy``,
    ``beta = H_xy - H_yx`` are quadratics in ``b`` whose coefficients are a few weighted sums
    over the samples. So the profile ``f(b)`` costs nothing to evaluate: it is minimised on a
    grid over the bounds, then by Newton steps on its analytic derivatives (the global
    minimum in the bounds up to the grid's resolution, 0.01 m, between separate minima).

    ``b`` is observable only when the radars see people from different sides; when it is
    not, ``f`` is nearly flat. With ``prior_std_m``, the Gaussian prior
    ``b ~ N(prior_m, prior_std_m^2)`` is added in the units of the data: its weight is the
    data-only fit's residual variance over ``prior_std_m^2`` (so noiseless data are fitted
    exactly), times ``samples_per_independent`` (tracker residuals are correlated in time,
    so the samples carry that many times less information than their count says).
    ``up, uq``: the points' :func:`unit_vectors`, when already at hand.
    """
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    w = np.ones(len(p)) if w is None else np.asarray(w, dtype=float)
    up = unit_vectors(p) if up is None else up
    uq = unit_vectors(q) if uq is None else uq
    ws = w.sum()
    # centred about the weighted means, so the centroid's own dependence on b drops out
    X = np.hstack([p, up, q, uq])
    X = X - (w @ X) / ws
    G = (X * w[:, None]).T @ X  # 8 x 8 weighted Gram matrix of (p, u_p, q, u_q)
    P, U, Q, V = slice(0, 2), slice(2, 4), slice(4, 6), slice(6, 8)

    # S(b) = s0 + 2 b s1 + b^2 s2 for both point sets together; H(b) = H0 + b H1 + b^2 H2
    s0 = float(np.trace(G[P, P]) + np.trace(G[Q, Q]))
    s1 = float(np.trace(G[P, U]) + np.trace(G[Q, V]))
    s2 = float(np.trace(G[U, U]) + np.trace(G[V, V]))
    H0, H1, H2 = G[P, Q], G[P, V] + G[U, Q], G[U, V]
    ab = np.array([[h[0, 0] + h[1, 1], h[0, 1] - h[1, 0]] for h in (H0, H1, H2)])  # (3, 2)
    lo, hi = 0.0, float(max_bias_m)

    def profile(b: np.ndarray) -> np.ndarray:
        a = ab[0] + np.multiply.outer(b, ab[1]) + np.multiply.outer(b**2, ab[2])
        return s0 + 2 * b * s1 + b**2 * s2 - 2 * np.hypot(a[..., 0], a[..., 1])

    def minimise(lam: float) -> float:
        grid = np.linspace(lo, hi, max(round((hi - lo) / 0.01) + 1, 2))
        f = profile(grid) + lam * (grid - prior_m) ** 2
        k = int(np.argmin(f))
        b = float(grid[k])
        left, right = float(grid[max(k - 1, 0)]), float(grid[min(k + 1, len(grid) - 1)])
        # (in Python floats: a few scalar operations, where NumPy's per-call cost on
        # 2-vectors was most of a calibration's time)
        (a0x, a0y), (a1x, a1y), (a2x, a2y) = ab.tolist()
        for _ in range(30):  # Newton on f'(b) = 0 inside the bracket around the grid minimum
            ax, ay = a0x + b * a1x + b * b * a2x, a0y + b * a1y + b * b * a2y
            dax, day = a1x + 2 * b * a2x, a1y + 2 * b * a2y
            n = math.hypot(ax, ay)
            if n < 1e-300:
                break
            dn = (ax * dax + ay * day) / n  # d|a|/db
            g = 2 * s1 + 2 * b * s2 - 2 * dn + 2 * lam * (b - prior_m)
            h = 2 * s2 - 2 * (dax * dax + day * day + 2 * (ax * a2x + ay * a2y) - dn * dn) / n
            h += 2 * lam
            if h <= 0:
                break
            b_new = min(max(b - g / h, left), right)
            if abs(b_new - b) < 1e-12:
                b = b_new
                break
            b = b_new
        return b

    b = minimise(0.0)
    if prior_std_m:
        f = max(float(profile(np.array(b))), 0.0)
        lam = samples_per_independent * f / max(2 * len(p) - 4, 1) / prior_std_m**2
        if lam > 0:
            b = minimise(lam)
    a = ab[0] + b * ab[1] + b * b * ab[2]
    R = rotation(float(np.arctan2(a[1], a[0])))
    pb, qb = p + b * up, q + b * uq
    t = (w @ qb) / ws - R @ ((w @ pb) / ws)
    return R, t, b


def robust_fit(
    p: np.ndarray,
    q: np.ndarray,
    w0: np.ndarray,
    *,
    scale_m: float = 0.1,
    with_bias: bool = True,
    iterations: int = 8,
    bias_prior: dict[str, float] | None = None,
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """Iteratively reweighted rigid fit (Cauchy weights ``1 / (1 + (r / scale)^2)`` times the
    prior weights ``w0``): points of momentary track errors (a merged cluster, a track that
    briefly follows someone else) lose their pull. ``bias_prior``: the prior keywords of
    :func:`fit_rigid_with_range_bias` (``prior_m``, ``prior_std_m``,
    ``samples_per_independent``). Returns ``R, t, b, w``."""
    w = w0.copy()
    R, t, b = np.eye(2), np.zeros(2), 0.0
    up, uq = unit_vectors(p), unit_vectors(q)
    for _ in range(iterations):
        if with_bias:
            R, t, b = fit_rigid_with_range_bias(p, q, w, up=up, uq=uq, **(bias_prior or {}))
        else:
            R, t = fit_rigid(p, q, w)
        r = bias_residuals(p, q, R, t, b, up, uq)
        w = w0 / (1.0 + (r / scale_m) ** 2)
    return R, t, b, w


def bias_residuals(
    p: np.ndarray,
    q: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    b: float,
    up: np.ndarray | None = None,
    uq: np.ndarray | None = None,
) -> np.ndarray:
    """Residual norms of the model ``q + b u_q = R (p + b u_p) + t`` (m); ``up, uq``: the
    points' :func:`unit_vectors`, when already at hand."""
    if b == 0.0:
        d = p @ R.T + t - q
    else:
        up = unit_vectors(p) if up is None else up
        uq = unit_vectors(q) if uq is None else uq
        d = (p + b * up) @ R.T + t - (q + b * uq)
    return np.sqrt((d * d).sum(axis=1))


def kabsch_sse(p: np.ndarray, q: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Weighted sum of squared residuals of the best rigid fit of ``p`` to ``q``, in closed
    form (2-D: ``S_p + S_q - 2 |(H_xx + H_yy, H_xy - H_yx)|`` with ``H`` the centred
    cross-covariance); ``p`` may carry leading batch axes (``(..., k, 2)``), one fit each."""
    ws = w.sum()
    pc = p - np.einsum("k,...kd->...d", w, p)[..., None, :] / ws
    qc = q - (w @ q) / ws
    H = np.einsum("k,...ki,kj->...ij", w, pc, qc)
    sp = np.einsum("k,...kd,...kd->...", w, pc, pc)
    sq = float(np.einsum("k,kd,kd->", w, qc, qc))
    a = np.hypot(H[..., 0, 0] + H[..., 1, 1], H[..., 0, 1] - H[..., 1, 0])
    return np.maximum(sp + sq - 2 * a, 0.0)
