"""Covariance and precision hygiene: the paper's Sec. V-A.

Operations on covariances (information decorrelation, roto-translation, propagation) can
make them indefinite or badly conditioned, and their inverses then spoil association and
fusion. Two repairs, each applied to a batch of symmetric matrices:

- PD repair (Eq. 16): if ``lambda_min <= 0``, ``P_pos = P + (-lambda_min + eps) I``.
- Ridge regularisation (Eq. 17-18): if ``cond(P) = lambda_max / lambda_min > c*``,
  ``P_reg = (P + delta I) / (1 + delta)`` with
  ``delta = (lambda_max - c* lambda_min) / (c* - 1)``, so that
  ``(lambda_max + delta) / (lambda_min + delta) = c*`` exactly (the paper's text swaps
  min/max in one sentence and writes ``c`` for ``c*``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class CovarianceRepairs:
    """Counters of how often each repair fired (reported at the end of a run)."""

    pd_repairs: int = 0
    ridge_repairs: int = 0
    checked: int = 0
    by_site: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict[str, object]:
        return {
            "checked": self.checked,
            "pd_repairs": self.pd_repairs,
            "ridge_repairs": self.ridge_repairs,
            "by_site": dict(self.by_site),
        }


def symmetrize(P: np.ndarray) -> np.ndarray:
    return 0.5 * (P + np.swapaxes(P, -1, -2))


def make_pd(
    P: np.ndarray, eps: float = 1e-9, counters: CovarianceRepairs | None = None, site: str = ""
) -> np.ndarray:
    """Eq. (16): shift the spectrum of non-positive-definite matrices.

    Parameters
    ----------
    P : (..., d, d) symmetric matrices.
    eps : the margin added above zero, relative to the largest ``|eigenvalue|`` (and at
        least ``eps`` in absolute terms), so the repair is scale-free.

    Returns
    -------
    Matrices of the same shape; those already positive definite are returned unchanged.
    """
    P = symmetrize(np.asarray(P, dtype=float))
    w = np.linalg.eigvalsh(P)
    lam_min = w[..., 0]
    scale = np.maximum(np.abs(w).max(axis=-1), 1.0)
    bad = lam_min <= eps * scale
    if counters is not None:
        n_bad = int(np.count_nonzero(bad))
        counters.checked += int(np.size(lam_min))
        counters.pd_repairs += n_bad
        if n_bad and site:
            counters.by_site[f"pd:{site}"] = counters.by_site.get(f"pd:{site}", 0) + n_bad
    if not np.any(bad):
        return P
    shift = np.where(bad, -lam_min + eps * scale, 0.0)
    d = P.shape[-1]
    return P + shift[..., None, None] * np.eye(d)


def regularize_condition(
    P: np.ndarray,
    c_max: float = 50.0,
    counters: CovarianceRepairs | None = None,
    site: str = "",
) -> np.ndarray:
    """Eq. (17)-(18): ridge-regularise positive-definite matrices whose condition number
    exceeds ``c_max``.

    Parameters
    ----------
    P : (..., d, d) symmetric positive-definite matrices.
    c_max : the bound ``c*`` (the paper uses 50).

    Returns
    -------
    Matrices with ``cond <= c_max``; well-conditioned ones are returned unchanged.
    """
    P = symmetrize(np.asarray(P, dtype=float))
    w = np.linalg.eigvalsh(P)
    lam_min, lam_max = w[..., 0], w[..., -1]
    bad = lam_max > c_max * lam_min
    if counters is not None:
        n_bad = int(np.count_nonzero(bad))
        counters.ridge_repairs += n_bad
        if n_bad and site:
            counters.by_site[f"ridge:{site}"] = counters.by_site.get(f"ridge:{site}", 0) + n_bad
    if not np.any(bad):
        return P
    delta = np.where(bad, np.maximum(0.0, (lam_max - c_max * lam_min) / (c_max - 1.0)), 0.0)
    d = P.shape[-1]
    return (P + delta[..., None, None] * np.eye(d)) / (1.0 + delta[..., None, None])


def is_psd(P: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Whether each symmetric matrix of ``(..., d, d)`` is positive semi-definite
    (smallest eigenvalue >= ``-tol * max(1, |largest eigenvalue|)``) and finite."""
    P = np.asarray(P, dtype=float)
    finite = np.isfinite(P).all(axis=(-1, -2))
    Ps = np.where(finite[..., None, None], P, 0.0)
    sym = (
        np.abs(Ps - np.swapaxes(Ps, -1, -2)).max(axis=(-1, -2))
        <= tol * np.maximum(1.0, np.abs(Ps).max(axis=(-1, -2))) + 1e-12
    )
    w = np.linalg.eigvalsh(symmetrize(Ps))
    ok = w[..., 0] >= -tol * np.maximum(1.0, np.abs(w[..., -1]))
    return finite & sym & ok
