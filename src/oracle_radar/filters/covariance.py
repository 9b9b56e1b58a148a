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

from oracle_radar.filters import linalg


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
    return 0.5 * (P + P.mT)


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
    *,
    scale_free: bool = False,
) -> np.ndarray:
    """Eq. (17)-(18): ridge-regularise positive-definite matrices whose condition number
    exceeds ``c_max``.

    Parameters
    ----------
    P : (..., d, d) symmetric positive-definite matrices.
    c_max : the bound ``c*`` (the paper uses 50).
    scale_free : apply the ridge to the correlation matrix ``D^-1/2 P D^-1/2``
        (``D = diag(P)``) and scale back: every variance is kept and only extreme
        correlations shrink. The paper's form (False) acts on the raw matrix, whose
        condition number depends on units: a healthy constant-velocity covariance in metres
        and metres per second (position variance 0.005 m^2, velocity variance 0.3 m^2/s^2)
        is already above 50, and ridging it distorts the information that decorrelation
        subtracts (docs/results.md, "The paper's ridge on raw covariances").

    Returns
    -------
    Matrices with ``cond <= c_max`` (of the correlation matrix when ``scale_free``);
    well-conditioned ones are returned unchanged.
    """
    P = symmetrize(np.asarray(P, dtype=float))
    if scale_free:
        sd = np.sqrt(np.clip(np.diagonal(P, axis1=-2, axis2=-1), 1e-300, None))
        corr = P / (sd[..., :, None] * sd[..., None, :])
        corr = regularize_condition(corr, c_max, counters, site)
        return corr * (sd[..., :, None] * sd[..., None, :])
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
    flat = np.ascontiguousarray(P.reshape(-1, *P.shape[-2:]))
    return linalg.psd_mask(flat, float(tol)).reshape(P.shape[:-2])


def _needs_repair(
    C: np.ndarray, c_max: float | None, scale_free: bool, eps: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """A batch of matrices symmetrised, which of them are not positive definite (Eq. 16),
    which are PD but worse conditioned than ``c_max`` (Eq. 17-18), and how many need either:
    the extreme eigenvalues of each (of its correlation matrix when ``scale_free``), in
    :func:`linalg.needs_repair`."""
    c = -1.0 if c_max is None else float(c_max)
    return linalg.needs_repair(np.ascontiguousarray(C, dtype=float), c, scale_free, eps)


def repair(
    C: np.ndarray,
    c_max: float | None = 50.0,
    *,
    scale_free: bool = True,
    counters: CovarianceRepairs | None = None,
    site: str = "",
    eps: float = 1e-9,
) -> np.ndarray:
    """PD repair (Eq. 16) and, with ``c_max``, ridge regularisation (Eq. 17-18) in one pass:
    one look at the extreme eigenvalues of each matrix finds those that need either, and
    only those are repaired (the common case, nothing to do, costs that look alone)."""
    C = np.asarray(C, dtype=float)
    if C.ndim == 2:
        return repair(C[None], c_max, scale_free=scale_free, counters=counters, site=site, eps=eps)[
            0
        ]
    if len(C) == 0:
        return symmetrize(C)
    C, bad_pd, bad_cond, n_bad = _needs_repair(C, c_max, scale_free, eps)
    if counters is not None:
        counters.checked += len(C)
    if not n_bad:
        return C
    out = C.copy()
    idx = np.flatnonzero(bad_pd | bad_cond)
    sub = C[idx]
    sub = make_pd(sub, eps=eps, counters=None)
    if counters is not None:
        n = int(bad_pd.sum())
        counters.pd_repairs += n
        if n and site:
            counters.by_site[f"pd:{site}"] = counters.by_site.get(f"pd:{site}", 0) + n
    if c_max is not None:
        sub = regularize_condition(sub, c_max, counters=counters, site=site, scale_free=scale_free)
    out[idx] = sub
    return out


def repair_segments(
    C: np.ndarray,
    sites: list[tuple[str, int]],
    c_max: float | None = 50.0,
    *,
    scale_free: bool = True,
    counters: CovarianceRepairs | None = None,
    eps: float = 1e-9,
) -> np.ndarray:
    """:func:`repair` of a batch made of consecutive segments ``(site, length)`` counted under
    their own site names, with one eigen-decomposition for the whole batch when nothing
    needs repair (the common case); the same result and counts as one call per segment."""
    C = np.asarray(C, dtype=float)
    if len(C) == 0:
        return symmetrize(C)
    C, _, _, n_bad = _needs_repair(C, c_max, scale_free, eps)
    if not n_bad:
        if counters is not None:
            counters.checked += len(C)
        return C
    out, a = [], 0
    for site, n in sites:
        kw = {"scale_free": scale_free, "counters": counters, "site": site, "eps": eps}
        out.append(repair(C[a : a + n], c_max, **kw))
        a += n
    return np.concatenate(out)
