"""Constant-velocity (CV) motion model in the ground plane.

State ``x = [x, y, vx, vy]`` (m, m/s). The process noise is the continuous white-noise
acceleration model (Bar-Shalom, *Estimation with Applications to Tracking*, Sec. 6.2.2):
an acceleration of power spectral density ``q`` (m^2/s^3) on each axis, integrated
exactly over ``dt``.
"""

from __future__ import annotations

import numpy as np

_EYE4 = np.eye(4)


def cv_transition(dt_s: float | np.ndarray) -> np.ndarray:
    """State transition ``F(dt)`` of the CV model.

    Parameters
    ----------
    dt_s : float or array of shape (n,)
        Time step(s) in seconds; may be negative (retrodiction) or zero.

    Returns
    -------
    F : array of shape (4, 4), or (n, 4, 4) for an array of steps.
    """
    dt = np.asarray(dt_s, dtype=float)
    F = np.empty((*dt.shape, 4, 4))
    F[...] = _EYE4
    F[..., 0, 2] = dt
    F[..., 1, 3] = dt
    return F


def cv_process_noise(dt_s: float | np.ndarray, q: float) -> np.ndarray:
    """Process noise ``Q(dt)`` of the continuous white-noise acceleration model.

    Per axis, with ``q`` the acceleration PSD (m^2/s^3)::

        Q_axis = q * [[dt^3/3, dt^2/2],
                      [dt^2/2, dt    ]]

    Parameters
    ----------
    dt_s : float or array of shape (n,)
        Time step(s) in seconds. ``|dt|`` is used, so that propagating backwards in time
        also adds uncertainty.
    q : float
        Acceleration power spectral density, m^2/s^3.

    Returns
    -------
    Q : array of shape (4, 4), or (n, 4, 4).
    """
    dt = np.abs(np.asarray(dt_s, dtype=float))
    Q = np.zeros((*dt.shape, 4, 4))
    q11 = q * dt**3 / 3.0
    q12 = q * dt**2 / 2.0
    q22 = q * dt
    for pos, vel in ((0, 2), (1, 3)):
        Q[..., pos, pos] = q11
        Q[..., pos, vel] = q12
        Q[..., vel, pos] = q12
        Q[..., vel, vel] = q22
    return Q


#: Observation matrix of a position measurement: ``z = H x`` picks ``[x, y]``.
H_POSITION = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
