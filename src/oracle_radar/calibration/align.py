"""Time alignment of two trajectories (the paper's Sec. IV-A-1).

Each sample of the reference trajectory is paired with the sample of the other trajectory
nearest in time; pairs farther apart than ``tol_s`` (the paper: ``T_c``) are discarded, and
each sample of the other trajectory is used at most once (its nearest partner wins), so
``k_ref`` and ``k_other`` index ``K`` matched samples.
"""

from __future__ import annotations

import numpy as np

from oracle_radar.calibration.kernels import nearest_in_time


def align_times(
    t_ref: np.ndarray, t_other: np.ndarray, tol_s: float, shift_s: float = 0.0
) -> tuple[np.ndarray, np.ndarray, float]:
    """Indices ``(k_ref, k_other)`` of time-aligned samples and the mean time shift
    ``tau = mean |t_ref[k_ref] - (t_other[k_other] - shift_s)|`` (s).

    ``shift_s`` is a clock offset of the other radar relative to the reference
    (``t_other = t_ref_clock + shift_s``); 0 trusts the timestamps.
    """
    to = np.asarray(t_other) - shift_s
    tr = np.asarray(t_ref)
    empty = np.zeros(0, dtype=np.int64)
    if len(tr) == 0 or len(to) == 0 or tr[-1] < to[0] - tol_s or to[-1] < tr[0] - tol_s:
        return empty, empty, float("nan")
    i, j, d = nearest_in_time(
        np.ascontiguousarray(tr, dtype=float), np.ascontiguousarray(to, dtype=float), tol_s
    )
    if len(i) == 0:
        return empty, empty, float("nan")
    return i, j, float(d.mean())
