"""Real recordings without ground truth: fuse the radars and describe what came out.

For the Bristol recordings (three TI IWR1843 radars, points only): each radar's own tracks
(from our per-radar tracker) and the fused tracks with the given poses, summarised by track
counts, lifetimes, fragmentation and concurrency, and drawn in one picture.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from oracle_radar.fusion import fuse_messages, slots_to_table
from oracle_radar.io.poses import PoseSet
from oracle_radar.io.recording import iter_recording
from oracle_radar.io.tables import TrackTable
from oracle_radar.plot import plot_scene
from oracle_radar.sensor.tracker import TrackerConfig, track_messages


def describe_tracks(table: TrackTable, frame_s: float) -> dict[str, float]:
    """Counts of a track table: ids, median and longest lifetime (s), tracks shorter than
    2 s, and the median / maximum number of tracks at one time."""
    if len(table) == 0:
        return {
            "tracks": 0,
            "median_life_s": 0.0,
            "longest_s": 0.0,
            "short_tracks": 0,
            "median_concurrent": 0.0,
            "max_concurrent": 0,
        }
    ids = np.unique(table.ids)
    life = np.array([np.ptp(table.t[table.ids == i]) + frame_s for i in ids])
    _, per_t = np.unique(table.t, return_counts=True)
    return {
        "tracks": len(ids),
        "median_life_s": float(np.median(life)),
        "longest_s": float(life.max()),
        "short_tracks": int((life < 2.0).sum()),
        "median_concurrent": float(np.median(per_t)),
        "max_concurrent": int(per_t.max()),
    }


def fuse_real(
    recording: str | Path,
    poses: PoseSet,
    picture: str | Path | None = None,
    title: str = "",
    tracker: TrackerConfig | None = None,
    keep_static: bool = False,
) -> dict:
    """Each radar's own tracks (our tracker with ``tracker`` settings on its points) and
    the fused tracks of a recording with the given poses, summarised by
    :func:`describe_tracks`, with the fusion center's counters."""
    dropped: dict[str, float] = {}
    msgs = list(
        track_messages(
            iter_recording(recording), tracker, keep_static=keep_static, dropped_static=dropped
        )
    )
    radars = [r for r in dict.fromkeys(m.radar for m in msgs) if r in poses.poses]
    frame_s = float(np.median(np.diff(sorted({m.t for m in msgs}))))
    out: dict = {"radars": {}, "zero_doppler_dropped": dropped}
    world: dict[str, TrackTable] = {}
    for r in radars:
        rows = [m for m in msgs if m.radar == r and m.n_tracks]
        p = poses.poses[r]
        tab = (
            TrackTable(
                np.concatenate([np.full(m.n_tracks, m.t) for m in rows]),
                np.concatenate([m.track_ids for m in rows]),
                np.vstack([p.apply_points(m.states[:, :2]) for m in rows]),
            )
            if rows
            else TrackTable.empty()
        )
        world[r] = tab
        out["radars"][r] = describe_tracks(tab, frame_s)
    slots, center = fuse_messages(
        [m for m in msgs if m.radar in radars], {r: poses.poses[r] for r in radars}
    )
    fused = slots_to_table(slots)
    out["fused"] = describe_tracks(fused, center.T)
    out["fusion_stats"] = {
        k: v
        for k, v in center.stats.as_dict().items()
        if k
        in (
            "accepted",
            "late",
            "started",
            "merged",
            "ss_fused",
            "sc_kept",
            "sc_assigned",
            "suppressed",
            "ejected",
            "ejected_coasting",
            "rejoined",
            "outside_shared",
            "second_people",
            "unfed",
        )
    }
    if picture is not None:
        allxy = np.vstack([t.xy for t in world.values() if len(t)] + [fused.xy])
        lo, hi = allxy.min(0) - 0.5, allxy.max(0) + 0.5
        shifted = {k: TrackTable(v.t, v.ids, v.xy - lo) for k, v in world.items()}
        f2 = TrackTable(fused.t, fused.ids, fused.xy - lo, fused.v)
        from oracle_radar.models.pose import Pose2D

        pz = {
            k: Pose2D(p.x_m - lo[0], p.y_m - lo[1], p.theta_rad)
            for k, p in poses.poses.items()
            if k in radars
        }
        plot_scene(
            picture,
            room_wh=tuple(hi - lo),
            poses=pz,
            tracks=shifted,
            fused=f2,
            title=title or "each radar's own tracks (configured poses)",
            fused_title=f"fused: {out['fused']['tracks']} central tracks",
        )
    return out
