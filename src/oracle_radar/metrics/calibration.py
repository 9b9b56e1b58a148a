"""Calibration errors: estimated radar poses against true ones."""

from __future__ import annotations

import numpy as np

from oracle_radar.io.poses import PoseSet
from oracle_radar.models.pose import wrap_angle


def pose_errors(
    estimated: PoseSet, truth: PoseSet, reference: str | None = None
) -> dict[str, dict[str, float]]:
    """Per radar: position error (m) and absolute orientation error (deg).

    Both sets are first expressed in the frame of ``reference`` (default: the estimated
    set's reference, else its first radar), so the comparison does not depend on the world
    frame the truth is given in.
    """
    ref = reference or estimated.reference
    if ref not in estimated.poses:
        ref = estimated.names[0]
    est = estimated.relative_to(ref)
    tru = truth.relative_to(ref)
    out: dict[str, dict[str, float]] = {}
    for name, p in est.poses.items():
        if name not in tru.poses:
            continue
        q = tru.poses[name]
        out[name] = {
            "position_m": float(np.hypot(p.x_m - q.x_m, p.y_m - q.y_m)),
            "orientation_deg": float(abs(np.rad2deg(wrap_angle(p.theta_rad - q.theta_rad)))),
        }
    return out
