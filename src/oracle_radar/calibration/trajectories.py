"""Trajectories of people as each radar tracked them: the input of self-calibration.

A trajectory is one radar track over time, cut into pieces wherever the track has a gap
(occlusion, dropped frames, a radar restart that reuses ids): the paper uses such pieces
as trajectories of their own.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from oracle_radar.io.recording import RadarMessage


@dataclass(frozen=True, eq=False)
class Trajectory:
    """One piece of one radar track.

    Attributes
    ----------
    radar : the radar's name.  track_id : its id.  piece : index of the piece of that track.
    t_s : (k,) timestamps (radar clock), increasing.  xy_m : (k, 2) positions, radar frame.
    var_m2 : (k,) the track's own position variance (half the trace of its position
        covariance): large while the track coasts without measurements.
    """

    radar: str
    track_id: int
    piece: int
    t_s: np.ndarray
    xy_m: np.ndarray
    var_m2: np.ndarray | None = None
    v_mps: np.ndarray | None = None

    def variance(self) -> np.ndarray:
        return self.var_m2 if self.var_m2 is not None else np.full(len(self.t_s), 0.01)

    def velocity(self) -> np.ndarray:
        """The track's own velocity estimates, or, when absent, a smoothed derivative of the
        positions (quadratic Savitzky-Golay over about 0.6 s)."""
        if self.v_mps is not None:
            return self.v_mps
        n = len(self.t_s)
        if n < 5:
            return np.gradient(self.xy_m, self.t_s, axis=0) if n > 1 else np.zeros((n, 2))
        dt = float(np.median(np.diff(self.t_s)))
        win = min(n - (1 - n % 2), max(5, round(0.6 / dt) | 1))
        from scipy.signal import savgol_filter  # here: SciPy's signal module is slow to load

        return savgol_filter(self.xy_m, win, 2, deriv=1, delta=dt, axis=0)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if len(self.t_s) else 0.0

    @property
    def label(self) -> str:
        return f"{self.radar}:{self.track_id}.{self.piece}"


def extract_trajectories(
    messages: Iterable[RadarMessage],
    *,
    min_duration_s: float = 2.0,
    min_points: int = 15,
    max_gap_s: float = 0.5,
    min_extent_m: float = 0.3,
) -> dict[str, list[Trajectory]]:
    """Per radar, the trajectory pieces of its tracks.

    Parameters
    ----------
    messages : radar messages with ``tracks`` (messages with points only are skipped: run
        the per-radar tracker first).
    min_duration_s, min_points : shorter pieces are dropped.
    max_gap_s : a track is cut where consecutive reports are farther apart than this.
    min_extent_m : pieces whose positions span less than this (a person standing still, a
        static reflector) carry no shape and are dropped.
    """
    radars: dict[str, int] = {}
    counts, codes, times, tids, states, covs = [], [], [], [], [], []
    for m in messages:
        if not m.has_tracks or len(m.track_ids) == 0:
            continue
        counts.append(len(m.track_ids))
        codes.append(radars.setdefault(m.radar, len(radars)))
        times.append(m.t)
        tids.append(m.track_ids)
        states.append(m.states)  # [x, y, vx, vy]: positions and velocities kept together
        covs.append(m.covs)
    out: dict[str, list[Trajectory]] = {}
    if not counts:
        return out
    names = list(radars)
    code = np.repeat(np.asarray(codes, dtype=np.int64), counts)
    t_all = np.repeat(np.asarray(times, dtype=float), counts)
    tid = np.concatenate(tids).astype(np.int64, copy=False)
    st_all = np.vstack(states)
    C = np.concatenate(covs)
    var_all = 0.5 * (C[:, 0, 0] + C[:, 1, 1])
    # one group per (radar, track id), in the order each first appears in the stream; the
    # rows of a group stay in stream order (lexsort is stable) before the sort by time
    by_group = np.lexsort((tid, code))
    ck, tk = code[by_group], tid[by_group]
    starts = np.flatnonzero(np.r_[True, (np.diff(ck) != 0) | (np.diff(tk) != 0)])
    ends = np.r_[starts[1:], len(by_group)]
    for g in np.argsort(by_group[starts], kind="stable"):
        rows = by_group[starts[g] : ends[g]]
        radar, track = names[code[rows[0]]], int(tid[rows[0]])
        t, xy, var = t_all[rows], st_all[rows], var_all[rows]
        order = np.argsort(t, kind="stable")
        t, xy, var = t[order], xy[order], var[order]
        keep = np.r_[True, np.diff(t) > 0]  # duplicates of one frame
        t, xy, var = t[keep], xy[keep], var[keep]
        cuts = np.flatnonzero(np.diff(t) > max_gap_s) + 1
        for k, (a, b) in enumerate(zip(np.r_[0, cuts], np.r_[cuts, len(t)], strict=True)):
            tp, sp, vp = t[a:b], xy[a:b], var[a:b]
            xp = sp[:, :2]
            if len(tp) < min_points or tp[-1] - tp[0] < min_duration_s:
                continue
            if np.ptp(xp, axis=0).max() < min_extent_m:
                continue
            out.setdefault(radar, []).append(Trajectory(radar, track, k, tp, xp, vp, sp[:, 2:4]))
    for v in out.values():
        v.sort(key=lambda tr: (tr.t_s[0], tr.track_id))
    return out
