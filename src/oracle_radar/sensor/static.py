"""Static clutter and stacked clouds in a radar's points: the share of zero-doppler points
(a radar configured without static-clutter removal reports walls and furniture every
frame) and clouds that repeat the previous one (several frames saved as one), for the
tracker and the CLI's notes."""

from __future__ import annotations

from collections.abc import Iterable, Iterator

import numpy as np

from oracle_radar.io.recording import RadarMessage

#: A cloud of which more than this share of points repeat the radar's previous cloud exactly
#: is several frames stacked into one (a radar's own noise never repeats a point).
STACKED_SHARE = 0.5


def point_keys(points: np.ndarray) -> set[bytes]:
    """The cloud's points (x, y and z where given) as exact keys, for
    :func:`repeated_share`."""
    xyz = np.ascontiguousarray(np.asarray(points, dtype=float)[:, :3])
    return {row.tobytes() for row in xyz}


def repeated_share(previous: set[bytes], current: set[bytes]) -> float:
    """Share of ``current``'s points (:func:`point_keys`) found exactly in ``previous``:
    near 0.9 in the Bristol recordings, whose every saved cloud stacks the radar's last 10
    frames, and 0 for single frames."""
    return len(current & previous) / len(current) if current else 0.0


def count_static(
    messages: Iterable[RadarMessage], tally: dict[str, list]
) -> Iterator[RadarMessage]:
    """Pass ``messages`` through, adding per radar ``[points, zero-doppler points, clouds,
    stacked clouds]`` to ``tally`` on the way (for :func:`static_share` of a stream read
    once; a stacked cloud repeats most of the radar's previous one, :data:`STACKED_SHARE`)."""
    previous: dict[str, set[bytes]] = {}
    for msg in messages:
        pts = msg.points
        if pts is not None and len(pts) and pts.shape[1] >= 2:
            t = tally.setdefault(msg.radar, [0, 0, 0, 0])
            keys = point_keys(pts)
            t[2] += 1
            t[3] += repeated_share(previous.get(msg.radar, set()), keys) > STACKED_SHARE
            previous[msg.radar] = keys
            if pts.shape[1] >= 4:
                t[0] += len(pts)
                t[1] += int(np.count_nonzero(pts[:, 3] == 0))
        yield msg


def static_share(messages: Iterable[RadarMessage]) -> dict[str, float]:
    """Per radar, the share of its points with exactly zero doppler: near 1 for a radar
    configured without static-clutter removal (see ``static_doppler_mps``), near 0 for one
    with it. Radars without points are left out."""
    tally: dict[str, list] = {}
    for _ in count_static(messages, tally):
        pass
    return {r: t[1] / t[0] for r, t in tally.items() if t[0]}


#: With the default static-clutter rule, a radar of whose first STATIC_PROBE_CLOUDS clouds
#: the points more than STATIC_AUTO_SHARE have exactly zero doppler is one configured without
#: static-clutter removal (a radar that removes static clutter reports next to no point in
#: its zero-doppler bin: TI's removal subtracts each range bin's mean over the chirps, the
#: simulator's doppler is never exactly 0): its zero-doppler bin is dropped before tracking.
STATIC_PROBE_CLOUDS = 20
STATIC_AUTO_SHARE = 0.05
