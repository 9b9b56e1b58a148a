"""Track-to-track fusion rules (the paper's Sec. IV-B-3), batched over pairs.

All kernels take states ``x`` (n, 4) and covariances ``C`` (n, 4, 4) and return the fused
``(x, C)``. Precision ``P = C^-1`` everywhere is a compiled Gauss-Jordan inverse with partial
pivoting (:func:`oracle_radar.filters.linalg.inv_sym`), and every result passes
through the PD repair and ridge regularisation of Sec. V-A when given a counter.

- :func:`fuse_independent` (Eq. 12-13): ``C = (P_a + P_b)^-1``,
  ``x = C (P_a x_a + P_b x_b)``: two estimates with independent errors (two sensor tracks; a
  central and a sensor track whose last fusion is older than ``T_th``).
- information decorrelation (Eq. 14-15) is the slot's batched update
  (:mod:`oracle_radar.fusion.update`): the central track already contains the sensor's
  earlier estimate ``(x_bar, C_bar)``; only the new information is added: ``C = (P_c + P_s
  - P_bar)^-1``, ``x = C (P_c x_c + P_s x_s - P_bar x_bar)``. The difference of precisions
  can be indefinite, hence the repair.
- :func:`fuse_ci` (covariance intersection, Julier & Uhlmann 1997): ``P = w P_a + (1-w) P_b``,
  ``x = P^-1 (w P_a x_a + (1-w) P_b x_b)`` with ``w`` minimising ``trace(P^-1)``; consistent for
  any unknown correlation between the two.
"""

from __future__ import annotations

import numpy as np

from oracle_radar.filters import linalg
from oracle_radar.filters.covariance import CovarianceRepairs, repair


def precision(C: np.ndarray) -> np.ndarray:
    """``C^-1`` for a batch of symmetric positive-definite matrices, symmetrised (Gauss-Jordan
    in :func:`linalg.inv_sym`)."""
    C = np.asarray(C, dtype=float)
    flat = np.ascontiguousarray(C.reshape(-1, *C.shape[-2:]))
    return linalg.inv_sym(flat).reshape(C.shape)


def safe(
    C: np.ndarray,
    counters: CovarianceRepairs | None,
    site: str,
    c_max: float | None,
    scale_free: bool = True,
) -> np.ndarray:
    """PD repair (Eq. 16) then, if ``c_max``, ridge regularisation (Eq. 17-18) of the
    correlation matrix (``scale_free``, our default) or of the raw matrix (the paper's)."""
    return repair(C, c_max, scale_free=scale_free, counters=counters, site=site)


def _from_information(Pf: np.ndarray, y: np.ndarray, counters, site, c_max, scale_free=True):
    Pf = safe(Pf, counters, site + ":precision", c_max, scale_free)
    C = precision(Pf)  # the inverse of a precision is a covariance
    C = safe(C, counters, site + ":covariance", c_max, scale_free)
    x = (C @ y[..., None])[..., 0]
    return x, C


def fuse_independent(
    xa, Ca, xb, Cb, *, counters=None, c_max=None, site="independent", scale_free=True
):
    """Eq. (12)-(13)."""
    Pa, Pb = precision(Ca), precision(Cb)
    y = (Pa @ xa[..., None])[..., 0] + (Pb @ xb[..., None])[..., 0]
    return _from_information(Pa + Pb, y, counters, site, c_max, scale_free)


#: Candidate weights of covariance intersection (then refined around the best).
_CI_GRID = np.linspace(0.0, 1.0, 21)


def fuse_ci(xa, Ca, xb, Cb, *, counters=None, c_max=None, site="ci", scale_free=True):
    """Covariance intersection with ``w`` minimising the trace of the fused covariance
    (a 21-point grid, then a parabola through the best three), batched."""
    Pa, Pb = precision(Ca), precision(Cb)
    n = len(xa)
    if n == 0:
        return xa.copy(), Ca.copy()
    w = _CI_GRID[None, :, None, None]
    Pw = w * Pa[:, None] + (1 - w) * Pb[:, None]  # (n, g, 4, 4)
    tr = np.trace(np.linalg.inv(Pw + 1e-12 * np.eye(4)), axis1=-2, axis2=-1)  # (n, g)
    k = np.clip(tr.argmin(axis=1), 1, len(_CI_GRID) - 2)
    rows = np.arange(n)
    a, b, c = tr[rows, k - 1], tr[rows, k], tr[rows, k + 1]
    den = a - 2 * b + c
    h = _CI_GRID[1] - _CI_GRID[0]
    off = np.where(den > 0, 0.5 * (a - c) / np.where(den > 0, den, 1.0), 0.0)
    wb = np.clip(_CI_GRID[k] + np.clip(off, -1, 1) * h, 0.0, 1.0)
    wb = np.where(tr[rows, k] <= tr.min(axis=1) + 1e-15, wb, _CI_GRID[tr.argmin(axis=1)])
    W = wb[:, None, None]
    Pf = W * Pa + (1 - W) * Pb
    y = W[:, :, 0] * (Pa @ xa[..., None])[..., 0] + (1 - W[:, :, 0]) * (Pb @ xb[..., None])[..., 0]
    return _from_information(Pf, y, counters, site, c_max, scale_free)
