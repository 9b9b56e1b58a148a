"""Batched linear Kalman filter kernels.

All functions are pure and work on a batch of ``n`` tracks at once: states ``x`` of shape
``(n, d)`` and covariances ``P`` of shape ``(n, d, d)``. ``F`` and ``Q`` may be shared
``(d, d)`` or per track ``(n, d, d)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def kf_predict(
    x: np.ndarray, P: np.ndarray, F: np.ndarray, Q: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Kalman prediction.

    ``x' = F x``, ``P' = F P F^T + Q``.

    Parameters
    ----------
    x : (n, d) states.  P : (n, d, d) covariances.
    F : (d, d) or (n, d, d) transition.  Q : (d, d) or (n, d, d) process noise.

    Returns
    -------
    x_pred : (n, d), P_pred : (n, d, d)
    """
    x_pred = (F @ x[..., None])[..., 0]
    P_pred = F @ P @ F.mT + Q
    return x_pred, 0.5 * (P_pred + P_pred.mT)


@dataclass(frozen=True)
class UpdateResult:
    """Output of :func:`kf_update`.

    Attributes
    ----------
    x : (n, d) posterior states.  P : (n, d, d) posterior covariances.
    y : (n, m) innovations ``z - H x``.  S : (n, m, m) innovation covariances.
    nis : (n,) normalised innovation squared ``y^T S^-1 y`` (chi-square with m dof when the
        filter is consistent).
    """

    x: np.ndarray
    P: np.ndarray
    y: np.ndarray
    S: np.ndarray
    nis: np.ndarray


def kf_update(
    x: np.ndarray, P: np.ndarray, z: np.ndarray, R: np.ndarray, H: np.ndarray
) -> UpdateResult:
    """Kalman update in Joseph form.

    ::

        y = z - H x
        S = H P H^T + R
        K = P H^T S^-1                      (solved, never inverted)
        x+ = x + K y
        P+ = (I - K H) P (I - K H)^T + K R K^T   # Joseph form: symmetric PSD for any gain

    Parameters
    ----------
    x : (n, d)  P : (n, d, d)  z : (n, m)  R : (m, m) or (n, m, m)  H : (m, d)

    Returns
    -------
    UpdateResult
    """
    Ht = H.T
    y = z - x @ Ht
    PHt = P @ Ht  # (n, d, m)
    S = H @ PHt + R
    S = 0.5 * (S + S.mT)
    # K = P H^T S^-1  <=>  S K^T = H P^T = (P H^T)^T ; S is symmetric.
    Kt = np.linalg.solve(S, PHt.mT)  # (n, m, d)
    K = Kt.mT
    x_post = x + (K @ y[..., None])[..., 0]
    I_KH = np.eye(x.shape[-1]) - K @ H
    P_post = I_KH @ P @ I_KH.mT + K @ R @ Kt
    P_post = 0.5 * (P_post + P_post.mT)
    nis = np.einsum("ni,ni->n", y, np.linalg.solve(S, y[..., None])[..., 0])
    return UpdateResult(x_post, P_post, y, S, nis)
