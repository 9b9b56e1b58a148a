"""Mahalanobis distances between two sets of Gaussian estimates, batched."""

from __future__ import annotations

import numpy as np


def mahalanobis_matrix(
    xa: np.ndarray, Pa: np.ndarray, xb: np.ndarray, Pb: np.ndarray
) -> np.ndarray:
    """Squared Mahalanobis distances of every pair ``(i, j)``.

    ``d_ij = (xa_i - xb_j)^T (Pa_i + Pb_j)^-1 (xa_i - xb_j)`` (the paper's Eq. 10-11), with
    the inverse applied by ``solve``.

    Parameters
    ----------
    xa : (M, d)  Pa : (M, d, d)  xb : (N, d)  Pb : (N, d, d)

    Returns
    -------
    D : (M, N) squared distances; ``inf`` where the summed covariance is singular.
    """
    M, N = len(xa), len(xb)
    if M == 0 or N == 0:
        return np.zeros((M, N))
    diff = xa[:, None, :] - xb[None, :, :]  # (M, N, d)
    S = Pa[:, None, :, :] + Pb[None, :, :, :]  # (M, N, d, d)
    try:
        sol = np.linalg.solve(S, diff[..., None])[..., 0]
        return np.einsum("mnd,mnd->mn", diff, sol)
    except np.linalg.LinAlgError:
        out = np.full((M, N), np.inf)
        for i in range(M):  # rare path: isolate the singular pairs
            for j in range(N):
                try:
                    out[i, j] = diff[i, j] @ np.linalg.solve(S[i, j], diff[i, j])
                except np.linalg.LinAlgError:
                    pass
        return out


def innovation_mahalanobis(z: np.ndarray, zhat: np.ndarray, S: np.ndarray) -> np.ndarray:
    """Squared Mahalanobis distances of measurements ``z`` (N, m) to predicted measurements
    ``zhat`` (M, m) with innovation covariances ``S`` (M, m, m): an (M, N) matrix."""
    M, N = len(zhat), len(z)
    if M == 0 or N == 0:
        return np.zeros((M, N))
    diff = z[None, :, :] - zhat[:, None, :]  # (M, N, m)
    L = np.linalg.cholesky(S)  # (M, m, m)
    # Solve L u = diff for each track: u = L^-1 diff, d = |u|^2.
    u = np.linalg.solve(L[:, None, :, :], diff[..., None])[..., 0]
    return np.einsum("mnk,mnk->mn", u, u)
