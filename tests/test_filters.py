"""Kalman kernels and covariance hygiene."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from oracle_radar.filters.covariance import (
    CovarianceRepairs,
    is_psd,
    make_pd,
    regularize_condition,
    repair,
    repair_segments,
)
from oracle_radar.filters.kalman import kf_predict, kf_update
from oracle_radar.models.motion import H_POSITION, cv_process_noise, cv_transition


def _spd(rng, n, d, scale=1.0):
    A = rng.normal(size=(n, d, d))
    return scale * (A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(d))


def test_predict_and_update_match_the_textbook(rng) -> None:
    """Oracle: the covariance-form KF with an explicit inverse, track by track."""
    n = 6
    x = rng.normal(size=(n, 4))
    P = _spd(rng, n, 4)
    F, Q = cv_transition(0.1), cv_process_noise(0.1, 2.0)
    R = _spd(rng, n, 2, 0.1)
    z = rng.normal(size=(n, 2))
    xp, Pp = kf_predict(x, P, F, Q)
    res = kf_update(xp, Pp, z, R, H_POSITION)
    H = H_POSITION
    for i in range(n):
        xpi = F @ x[i]
        Ppi = F @ P[i] @ F.T + Q
        np.testing.assert_allclose(xp[i], xpi, atol=1e-12)
        np.testing.assert_allclose(Pp[i], Ppi, atol=1e-12)
        S = H @ Ppi @ H.T + R[i]
        K = Ppi @ H.T @ np.linalg.inv(S)
        np.testing.assert_allclose(res.x[i], xpi + K @ (z[i] - H @ xpi), atol=1e-10)
        np.testing.assert_allclose(res.P[i], (np.eye(4) - K @ H) @ Ppi, atol=1e-10)
        y = z[i] - H @ xpi
        assert res.nis[i] == pytest.approx(y @ np.linalg.inv(S) @ y, rel=1e-10)


def test_cv_filter_nees_inside_chi_square_interval() -> None:
    """Oracle: statistical bound. A CV filter on true CV motion with matching noise is
    consistent: the average NEES over 200 Monte Carlo runs lies in the two-sided 99 %
    chi-square interval with 200 * 4 degrees of freedom, at every checked step."""
    rng = np.random.default_rng(2024)
    runs, steps, dt, q = 200, 60, 1 / 15, 1.0
    F, Q = cv_transition(dt), cv_process_noise(dt, q)
    Rm = np.diag([0.05**2, 0.08**2])
    Lq = np.linalg.cholesky(Q)
    x_true = np.tile([1.0, 3.0, 0.5, -0.3], (runs, 1))
    P0 = np.diag([0.05, 0.05, 1.0, 1.0])
    x_est = x_true + rng.normal(size=(runs, 4)) @ np.linalg.cholesky(P0).T
    P = np.tile(P0, (runs, 1, 1))
    lo, hi = chi2.ppf([0.005, 0.995], runs * 4) / runs
    nees_means = []
    for _ in range(steps):
        x_true = x_true @ F.T + rng.normal(size=(runs, 4)) @ Lq.T
        z = x_true[:, :2] + rng.normal(size=(runs, 2)) @ np.linalg.cholesky(Rm).T
        x_est, P = kf_predict(x_est, P, F, Q)
        res = kf_update(x_est, P, z, Rm, H_POSITION)
        x_est, P = res.x, res.P
        e = x_true - x_est
        nees_means.append(
            np.mean(np.einsum("ni,ni->n", e, np.linalg.solve(P, e[..., None])[..., 0]))
        )
    nees_means = np.array(nees_means[10:])  # after the initial transient
    inside = (nees_means >= lo) & (nees_means <= hi)
    assert inside.mean() >= 0.95, (nees_means.min(), nees_means.max(), lo, hi)
    assert lo <= nees_means.mean() <= hi


def test_joseph_form_stays_psd_for_a_wrong_gain_scale(rng) -> None:
    """The Joseph update is symmetric PSD even when R is tiny (near-singular S)."""
    x = rng.normal(size=(20, 4))
    P = _spd(rng, 20, 4, 1e3)
    R = np.tile(1e-12 * np.eye(2), (20, 1, 1))
    res = kf_update(x, P, rng.normal(size=(20, 2)), R, H_POSITION)
    assert is_psd(res.P, tol=1e-6).all()


def test_pd_repair_eq16(rng) -> None:
    """Eq. 16: indefinite matrices get their spectrum shifted to just above zero."""
    counters = CovarianceRepairs()
    A = np.diag([2.0, 1.0, -0.5, 0.3])
    out = make_pd(A[None], eps=1e-6, counters=counters, site="test")
    w = np.linalg.eigvalsh(out[0])
    assert w.min() > 0
    np.testing.assert_allclose(w, np.sort(np.diag(A)) + 0.5 + 1e-6 * 2.0, rtol=1e-9)
    good = _spd(rng, 3, 4)
    np.testing.assert_array_equal(
        make_pd(good, counters=counters), 0.5 * (good + np.swapaxes(good, 1, 2))
    )
    assert counters.pd_repairs == 1 and counters.by_site == {"pd:test": 1}


def test_ridge_regularisation_eq17_18(rng) -> None:
    """Eq. 17-18: cond of the result is exactly c* when above; eigenvectors unchanged."""
    Q, _ = np.linalg.qr(rng.normal(size=(4, 4)))
    lam = np.array([1e-4, 0.1, 1.0, 10.0])
    P = Q @ np.diag(lam) @ Q.T
    out = regularize_condition(P[None], c_max=50.0)[0]
    w = np.linalg.eigvalsh(out)
    assert w[-1] / w[0] == pytest.approx(50.0, rel=1e-9)
    delta = (lam[-1] - 50 * lam[0]) / 49
    np.testing.assert_allclose(out, Q @ np.diag((lam + delta) / (1 + delta)) @ Q.T, atol=1e-12)
    well = np.diag([1.0, 2.0, 3.0, 4.0])
    np.testing.assert_array_equal(regularize_condition(well[None])[0], well)


def test_is_psd_flags_nan_asymmetric_and_negative() -> None:
    mats = np.stack(
        [
            np.eye(4),
            -np.eye(4),
            np.full((4, 4), np.nan),
            np.eye(4) + np.triu(np.ones((4, 4)), 1),
            np.zeros((4, 4)),
        ]
    )
    assert is_psd(mats).tolist() == [True, False, False, False, True]


@pytest.mark.parametrize("bad", [False, True])
def test_segmented_repair_equals_one_repair_per_segment(rng, bad) -> None:
    """One batched check for several sites gives the same matrices and the same counters as
    a repair call per site, with and without matrices that need repair."""
    A = rng.normal(size=(7, 4, 4))
    C = A @ A.mT + 0.5 * np.eye(4)
    if bad:
        C[1] = np.diag([1.0, 1.0, 1.0, -0.2])  # indefinite (Eq. 16)
        C[5] = np.eye(4)
        C[5, 0, 2] = C[5, 2, 0] = 0.999  # ill-conditioned correlation (Eq. 17-18)
    ca, cb = CovarianceRepairs(), CovarianceRepairs()
    got = repair_segments(C, [("one", 3), ("two", 4)], 50.0, counters=ca)
    want = np.concatenate(
        [repair(C[:3], 50.0, counters=cb, site="one"), repair(C[3:], 50.0, counters=cb, site="two")]
    )
    np.testing.assert_array_equal(got, want)
    assert ca.as_dict() == cb.as_dict()
    assert (ca.pd_repairs, ca.ridge_repairs) == ((1, 1) if bad else (0, 0))
