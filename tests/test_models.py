"""Motion, measurement and pose models against textbook recomputation and properties."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad_vec
from scipy.linalg import block_diag, expm

from oracle_radar.models.motion import cv_process_noise, cv_transition
from oracle_radar.models.pose import Pose2D, rotation
from oracle_radar.models.radar import polar_measurement_cov

angles = st.floats(-np.pi, np.pi)
coords = st.floats(-20, 20)


def test_transition_is_the_matrix_exponential_of_the_cv_generator() -> None:
    """Oracle: F(dt) = expm(A dt) for the CV generator A (SciPy)."""
    A = np.zeros((4, 4))
    A[0, 2] = A[1, 3] = 1.0
    for dt in (0.0, 0.0667, 1.3, -0.4):
        np.testing.assert_allclose(cv_transition(dt), expm(A * dt), atol=1e-12)
    batch = cv_transition(np.array([0.1, 0.2]))
    assert batch.shape == (2, 4, 4)
    np.testing.assert_allclose(batch[1], expm(A * 0.2), atol=1e-12)


def test_process_noise_integrates_the_white_acceleration() -> None:
    """Oracle: Q(dt) = int_0^dt F(s) G q G^T F(s)^T ds, by SciPy quadrature."""
    q, dt = 1.7, 0.35
    G = np.zeros((4, 2))
    G[2, 0] = G[3, 1] = 1.0
    Q_num, _ = quad_vec(
        lambda s: cv_transition(s) @ G @ (q * np.eye(2)) @ G.T @ cv_transition(s).T, 0.0, dt
    )
    np.testing.assert_allclose(cv_process_noise(dt, q), Q_num, rtol=1e-10, atol=1e-14)
    # symmetric PSD, and negative steps add noise too
    np.testing.assert_allclose(cv_process_noise(-dt, q), cv_process_noise(dt, q))
    assert np.linalg.eigvalsh(cv_process_noise(dt, q)).min() > 0


@settings(max_examples=200, deadline=None)
@given(coords, coords, angles, coords, coords, angles, coords, coords)
def test_compose_and_inverse(x1, y1, a1, x2, y2, a2, px, py) -> None:
    """Property: (A∘B)(p) = A(B(p)) and A^-1(A(p)) = p."""
    A, B = Pose2D(x1, y1, a1), Pose2D(x2, y2, a2)
    p = np.array([[px, py]])
    np.testing.assert_allclose(
        A.compose(B).apply_points(p), A.apply_points(B.apply_points(p)), atol=1e-9
    )
    np.testing.assert_allclose(A.inverse().apply_points(A.apply_points(p)), p, atol=1e-9)


def test_spec_convention_boresight() -> None:
    """formats.md: a radar at the origin looking along +y has theta = 0; theta is CCW."""
    p = Pose2D.from_deg(1.0, 2.0, 90.0)
    # the radar's boresight (its +y) points along world -x after a +90 deg CCW turn
    np.testing.assert_allclose(p.apply_points(np.array([[0.0, 1.0]])), [[0.0, 2.0]], atol=1e-12)
    np.testing.assert_allclose(p.R, [[0, -1], [1, 0]], atol=1e-12)


def test_state_and_covariance_transform_match_blkdiag(rng) -> None:
    """Oracle: the paper's Eq. 6-7 with blkdiag(R, R) built by SciPy."""
    pose = Pose2D(0.5, -1.0, 0.7)
    x = rng.normal(size=(5, 4))
    A = rng.normal(size=(5, 4, 4))
    P = A @ np.swapaxes(A, 1, 2)
    Rb = block_diag(rotation(0.7), rotation(0.7))
    tb = np.array([0.5, -1.0, 0.0, 0.0])
    np.testing.assert_allclose(pose.apply_states(x), x @ Rb.T + tb, atol=1e-12)
    np.testing.assert_allclose(pose.apply_covs(P), Rb @ P @ Rb.T, atol=1e-12)


def test_polar_covariance_matches_monte_carlo(rng) -> None:
    """Oracle: the sample covariance of polar noise pushed through (r sin a, r cos a);
    tolerance: 5 % (200k samples, small noise so the linearisation holds)."""
    r0, a0, sr, sa = 4.0, np.deg2rad(35.0), 0.05, np.deg2rad(1.0)
    r = r0 + rng.normal(0, sr, 200_000)
    a = a0 + rng.normal(0, sa, 200_000)
    xy = np.column_stack([r * np.sin(a), r * np.cos(a)])
    C = polar_measurement_cov(np.array([[r0 * np.sin(a0), r0 * np.cos(a0)]]), sr, sa)[0]
    np.testing.assert_allclose(C, np.cov(xy.T), rtol=0.05, atol=1e-5)


@pytest.mark.parametrize("theta", [0.0, 1.0, -2.5])
def test_from_matrix_recovers_signed_angle(theta) -> None:
    p = Pose2D.from_matrix(rotation(theta), np.array([1.0, 2.0]))
    assert p.theta_rad == pytest.approx(theta)
