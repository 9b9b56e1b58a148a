"""Radar measurement noise in polar and Cartesian coordinates.

An FMCW MIMO radar measures range with a resolution set by its bandwidth and azimuth with a
resolution that degrades as ``1 / cos(azimuth)`` away from boresight. In the radar's frame
(``y`` along boresight, azimuth ``= atan2(x, y)``) a point at range ``r`` and azimuth ``a`` is
``(x, y) = (r sin a, r cos a)``; its Cartesian covariance follows from the Jacobian
``J = d(x, y) / d(r, a)``::

    C_xy = J diag(sigma_r^2, sigma_a^2) J^T,   J = [[sin a, r cos a], [cos a, -r sin a]]
"""

from __future__ import annotations

import numpy as np


def polar_measurement_cov(
    xy_m: np.ndarray, sigma_r_m: float | np.ndarray, sigma_az_rad: float | np.ndarray
) -> np.ndarray:
    """Cartesian 2x2 covariance of polar noise at points ``xy_m`` of shape ``(n, 2)``.

    Returns an array of shape ``(n, 2, 2)``.
    """
    xy = np.atleast_2d(np.asarray(xy_m, dtype=float))
    r = np.hypot(xy[:, 0], xy[:, 1])
    a = np.arctan2(xy[:, 0], xy[:, 1])
    J = np.empty((len(xy), 2, 2))
    J[:, 0, 0] = np.sin(a)
    J[:, 0, 1] = r * np.cos(a)
    J[:, 1, 0] = np.cos(a)
    J[:, 1, 1] = -r * np.sin(a)
    D = np.zeros((len(xy), 2, 2))
    D[:, 0, 0] = np.broadcast_to(np.asarray(sigma_r_m, dtype=float) ** 2, len(xy))
    D[:, 1, 1] = np.broadcast_to(np.asarray(sigma_az_rad, dtype=float) ** 2, len(xy))
    return J @ D @ np.swapaxes(J, -1, -2)
