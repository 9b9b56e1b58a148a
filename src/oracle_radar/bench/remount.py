"""What a radar would have reported had it been mounted otherwise: its tracks mapped by a
linear map ``A`` (a rotation, a reflection) and an offset ``b`` (the mirror check's and the
pose watch's benchmarks and tests)."""

from __future__ import annotations

import numpy as np

from oracle_radar.io.recording import RadarMessage


def remounted(
    messages: list[RadarMessage],
    radar: str,
    A: np.ndarray,
    b: np.ndarray | None = None,
    from_t: float = -np.inf,
) -> list[RadarMessage]:
    """The messages with ``radar``'s tracks from ``from_t`` on mapped ``p -> A p + b``
    (velocities by ``A``, covariances by ``blkdiag(A, A)``); the others as they are."""
    A = np.asarray(A, dtype=float)
    b = np.zeros(2) if b is None else np.asarray(b, dtype=float)
    K = np.kron(np.eye(2), A)
    out = []
    for m in messages:
        if m.radar == radar and m.t >= from_t and m.has_tracks:
            st = np.hstack([m.states[:, :2] @ A.T + b, m.states[:, 2:] @ A.T])
            m = RadarMessage.with_tracks(
                m.radar, m.t, m.track_ids, st, K @ m.covs @ K.T, frame=m.frame, rx=m.rx
            )
        out.append(m)
    return out
