"""2-D rigid poses (SE(2)) and their action on points, states and covariances.

A pose ``(x, y, theta)`` of radar ``s`` in frame ``F`` maps radar coordinates into ``F``::

    p_F = R(theta) @ p_s + [x, y]

with ``R(theta) = [[cos, -sin], [sin, cos]]`` and ``theta`` counter-clockwise (radians here,
degrees in files). Velocities rotate with ``R``; a 4x4 state covariance with
``blkdiag(R, R)`` (the paper's Eq. 6-7).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def rotation(theta_rad: float) -> np.ndarray:
    """The 2x2 rotation matrix ``R(theta)``."""
    c, s = np.cos(theta_rad), np.sin(theta_rad)
    return np.array([[c, -s], [s, c]])


def wrap_angle(theta_rad: float | np.ndarray) -> float | np.ndarray:
    """Wrap an angle to ``[-pi, pi)``."""
    return (np.asarray(theta_rad) + np.pi) % (2.0 * np.pi) - np.pi


@dataclass(frozen=True)
class Pose2D:
    """A rigid 2-D pose: position ``(x_m, y_m)`` and heading ``theta_rad`` (CCW)."""

    x_m: float = 0.0
    y_m: float = 0.0
    theta_rad: float = 0.0

    @classmethod
    def from_deg(cls, x_m: float, y_m: float, theta_deg: float) -> Pose2D:
        return cls(float(x_m), float(y_m), float(np.deg2rad(theta_deg)))

    @classmethod
    def from_matrix(cls, R: np.ndarray, t: np.ndarray) -> Pose2D:
        """From a rotation matrix and translation; the angle is ``atan2(R10, R00)``."""
        return cls(float(t[0]), float(t[1]), float(np.arctan2(R[1, 0], R[0, 0])))

    @property
    def theta_deg(self) -> float:
        return float(np.rad2deg(self.theta_rad))

    @property
    def R(self) -> np.ndarray:
        return rotation(self.theta_rad)

    @property
    def t(self) -> np.ndarray:
        return np.array([self.x_m, self.y_m])

    def compose(self, other: Pose2D) -> Pose2D:
        """``self ∘ other``: first map by ``other``, then by ``self``."""
        t = self.R @ other.t + self.t
        return Pose2D(float(t[0]), float(t[1]), float(wrap_angle(self.theta_rad + other.theta_rad)))

    def inverse(self) -> Pose2D:
        R_inv = self.R.T
        t = -R_inv @ self.t
        return Pose2D(float(t[0]), float(t[1]), float(wrap_angle(-self.theta_rad)))

    def apply_points(self, p: np.ndarray) -> np.ndarray:
        """Map points of shape ``(..., 2)`` from the local frame into the parent frame."""
        p = np.asarray(p, dtype=float)
        return p @ self.R.T + self.t

    def apply_states(self, x: np.ndarray) -> np.ndarray:
        """Map CV states ``[x, y, vx, vy]`` of shape ``(..., 4)`` into the parent frame."""
        x = np.asarray(x, dtype=float)
        R = self.R
        out = np.empty_like(x)
        out[..., 0:2] = x[..., 0:2] @ R.T + self.t
        out[..., 2:4] = x[..., 2:4] @ R.T
        return out

    def apply_covs(self, P: np.ndarray) -> np.ndarray:
        """Rotate 4x4 state covariances ``(..., 4, 4)``: ``Rb P Rb^T``, ``Rb = blkdiag(R, R)``."""
        Rb = np.kron(np.eye(2), self.R)
        return Rb @ np.asarray(P, dtype=float) @ Rb.T
