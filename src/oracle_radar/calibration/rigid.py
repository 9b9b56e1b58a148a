"""Closed-form 2-D rigid fit (Kabsch / Umeyama; Sorkine's note cited by the paper).

Minimises ``sum_k w_k || R p_k + t - q_k ||^2`` over proper rotations ``R`` (det = +1) and
translations ``t`` (the squared form: the paper's Eq. 1 writes plain norms, but the SVD
solution it uses minimises squares). With centroids ``p0, q0`` and cross-covariance
``H = sum w (p - p0)(q - q0)^T = U S V^T``: ``R = V diag(1, det(V U^T)) U^T``,
``t = q0 - R p0``; the ``det`` factor rules out reflections.
"""

from __future__ import annotations

import numpy as np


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


def fit_rigid_with_range_bias(
    p: np.ndarray,
    q: np.ndarray,
    w: np.ndarray | None = None,
    *,
    max_bias_m: float = 0.3,
    iterations: int = 10,
    prior_m: float = 0.0,
    prior_std_m: float | None = None,
    samples_per_independent: float = 1.0,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Rigid fit that also estimates a common range bias ``b`` of both radars.

    A radar sees the near surface of a body, so its centroid lies ``b`` short of the body's
    centre along the line of sight: ``p_true = p + b u_p`` with ``u_p = p / |p|`` (points in
    each radar's own frame, radar at the origin). The model
    ``q + b u_q = R(theta) (p + b u_p) + t`` is solved jointly for ``(theta, t, b)`` by
    Gauss-Newton from the Kabsch solution at ``b = prior_m`` (an alternation between Kabsch
    and ``b`` converges slowly because ``t`` absorbs part of ``b``), with backtracking, and
    ``b`` kept in ``[0, max_bias_m]`` (a step that would leave it re-solves the pose with
    ``b`` at the bound).

    ``b`` is observable only when the radars see people from different sides; when it is
    not, the normal equations are near singular in ``b`` and it stays near where it starts.
    With ``prior_std_m``, the fit is then redone with the Gaussian prior
    ``b ~ N(prior_m, prior_std_m^2)`` in the units of the data: its weight is the first
    fit's residual variance over ``prior_std_m^2`` (so noiseless data are fitted exactly),
    times ``samples_per_independent`` (tracker residuals are correlated in time, so the
    samples carry that many times less information than their count says).
    """
    w = np.ones(len(p)) if w is None else np.asarray(w, dtype=float)
    up = p / np.maximum(np.linalg.norm(p, axis=1, keepdims=True), 1e-9)
    uq = q / np.maximum(np.linalg.norm(q, axis=1, keepdims=True), 1e-9)
    b = float(np.clip(prior_m, 0.0, max_bias_m))
    R, t = fit_rigid(p + b * up, q + b * uq, w)
    th = float(np.arctan2(R[1, 0], R[0, 0]))
    sw = np.sqrt(w)
    eps = 1e-6 * max(float(w.sum()), 1.0)

    def residual(th: float, t: np.ndarray, b: float) -> np.ndarray:
        return (p + b * up) @ rotation_matrix(th).T + t - (q + b * uq)

    def gauss_newton(th: float, t: np.ndarray, b: float, lam: float):
        def cost(r: np.ndarray, b: float) -> float:
            return float(w @ (r**2).sum(axis=1)) + lam * (b - prior_m) ** 2

        ridge = np.diag([0.0, 0.0, 0.0, lam + eps])
        r = residual(th, t, b)
        f = cost(r, b)
        for _ in range(iterations):
            c, s_ = np.cos(th), np.sin(th)
            R = np.array([[c, -s_], [s_, c]])
            dR = np.array([[-s_, -c], [c, -s_]])
            J = np.empty((len(p), 2, 4))
            J[:, :, 0] = (p + b * up) @ dR.T
            J[:, :, 1] = [1.0, 0.0]
            J[:, :, 2] = [0.0, 1.0]
            J[:, :, 3] = up @ R.T - uq
            Jw = (J * sw[:, None, None]).reshape(-1, 4)
            rw = (r * sw[:, None]).ravel()
            g = Jw.T @ rw
            g[3] += lam * (b - prior_m)
            step = -np.linalg.solve(Jw.T @ Jw + ridge, g)
            b_new = b + step[3]
            if not 0.0 <= b_new <= max_bias_m:
                # b at its bound: the other three parameters re-solved with b held there (a
                # clipped joint step would move theta and t for a b that was not taken)
                b_new = float(np.clip(b_new, 0.0, max_bias_m))
                rw3 = rw + Jw[:, 3] * (b_new - b)
                step[:3] = -np.linalg.solve(Jw[:, :3].T @ Jw[:, :3], Jw[:, :3].T @ rw3)
                step[3] = b_new - b
            # backtracking: a Gauss-Newton step far from the optimum can overshoot
            for _half in range(12):
                r_new = residual(th + step[0], t + step[1:3], b + step[3])
                f_new = cost(r_new, b + step[3])
                if f_new <= f:
                    break
                step = 0.5 * step
            else:
                break
            th, t = th + step[0], t + step[1:3]
            b = float(np.clip(b + step[3], 0.0, max_bias_m))
            r, f = r_new, f_new
            if np.abs(step).max() < 1e-7:
                break
        return th, t, b, float(w @ (r**2).sum(axis=1))

    th, t, b, f = gauss_newton(th, t, b, 0.0)
    if prior_std_m:
        lam = samples_per_independent * f / max(2 * len(p) - 4, 1) / prior_std_m**2
        if lam > 0:
            th, t, b, f = gauss_newton(th, t, b, lam)
    return rotation_matrix(th), t, b


def rotation_matrix(theta_rad: float) -> np.ndarray:
    c, s_ = np.cos(theta_rad), np.sin(theta_rad)
    return np.array([[c, -s_], [s_, c]])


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
    briefly follows someone else) lose their pull. ``bias_prior``: the ``prior_m`` and
    ``prior_weight`` of :func:`fit_rigid_with_range_bias`. Returns ``R, t, b, w``."""
    w = w0.copy()
    R, t, b = np.eye(2), np.zeros(2), 0.0
    for _ in range(iterations):
        if with_bias:
            R, t, b = fit_rigid_with_range_bias(p, q, w, **(bias_prior or {}))
        else:
            R, t = fit_rigid(p, q, w)
        r = bias_residuals(p, q, R, t, b)
        w = w0 / (1.0 + (r / scale_m) ** 2)
    return R, t, b, w


def bias_residuals(
    p: np.ndarray, q: np.ndarray, R: np.ndarray, t: np.ndarray, b: float
) -> np.ndarray:
    """Residual norms of the model ``q + b u_q = R (p + b u_p) + t`` (m)."""
    up = p / np.maximum(np.linalg.norm(p, axis=1, keepdims=True), 1e-9)
    uq = q / np.maximum(np.linalg.norm(q, axis=1, keepdims=True), 1e-9)
    return np.linalg.norm((p + b * up) @ R.T + t - (q + b * uq), axis=1)
