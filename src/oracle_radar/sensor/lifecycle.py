"""m/n track management, shared by the per-radar tracker and the fusion center.

Each track keeps its hit history as bits of a ``uint64`` (bit 0 = the latest frame or slot,
62 frames at most). A tentative track is confirmed once it has at least ``confirm_m`` hits
in its last ``confirm_n`` frames, and lost once the misses in that window exceed
``confirm_n - confirm_m`` (it can no longer be confirmed in time). A confirmed track is
deleted once it has fewer than ``keep_m`` hits in its last ``keep_n`` frames.
"""

from __future__ import annotations

import numpy as np

from oracle_radar.filters import linalg

_MASK62 = np.uint64((1 << linalg.HISTORY_BITS) - 1)


def push_hits(hits: np.ndarray, hit: np.ndarray) -> np.ndarray:
    """Shift this frame's hits (bool, (n,)) into the histories (uint64, (n,))."""
    return ((hits << np.uint64(1)) | hit.astype(np.uint64)) & _MASK62


def count_hits(hits: np.ndarray, window: int) -> np.ndarray:
    """Hits among the last ``window`` frames of each history."""
    return np.bitwise_count(hits & np.uint64((1 << window) - 1)).astype(np.int64)


def mn_decide(
    hits: np.ndarray,
    age: np.ndarray,
    confirmed: np.ndarray,
    *,
    confirm_m: int,
    confirm_n: int,
    keep_m: int,
    keep_n: int,
) -> tuple[np.ndarray, np.ndarray]:
    """``(newly_confirmed, dead)`` masks of the m/n rules for tracks of the given ages
    (compiled: :func:`oracle_radar.filters.linalg.mn_decide`; ``tests/test_kernels.py``
    holds the rules in NumPy, on :func:`count_hits`, as its reference)."""
    return linalg.mn_decide(
        np.ascontiguousarray(hits, dtype=np.uint64),
        np.ascontiguousarray(age, dtype=np.int64),
        np.ascontiguousarray(confirmed, dtype=bool),
        int(confirm_m),
        int(confirm_n),
        int(keep_m),
        int(keep_n),
    )
