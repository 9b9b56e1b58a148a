"""``oracle evaluate``: fused tracks (in a reference radar's frame) against ground truth."""

from __future__ import annotations

from oracle_radar.io.poses import PoseSet
from oracle_radar.io.tables import TrackTable
from oracle_radar.metrics.clear import ClearMot, evaluate_tables
from oracle_radar.models.pose import Pose2D


def evaluate_in_world(
    truth: TrackTable, ref_pose: Pose2D, tracks: TrackTable, max_distance_m: float = 0.5, **kw
) -> ClearMot:
    """CLEAR-MOT of ``tracks`` given in a radar's frame, mapped into the world with that
    radar's true pose ``ref_pose`` (``kw`` as :func:`frames_from_tables`)."""
    world = TrackTable(
        tracks.t, tracks.ids, ref_pose.apply_points(tracks.xy) if len(tracks) else tracks.xy, None
    )
    return evaluate_tables(truth, world, max_distance_m, **kw)


def evaluate_fused(
    truth: TrackTable,
    truth_poses: PoseSet,
    fused: TrackTable,
    *,
    reference: str | None = None,
    max_distance_m: float = 0.5,
) -> ClearMot:
    """Map ``fused`` from the frame of radar ``reference`` (default: the first radar of
    ``truth_poses``) into the world with that radar's true pose, then score it with CLEAR-MOT
    on the fused table's own slot grid over the truth's time span."""
    ref = reference or truth_poses.names[0]
    if ref not in truth_poses.poses:
        raise KeyError(
            f"reference radar {ref!r} is not in the truth poses ({', '.join(truth_poses.names)})"
        )
    return evaluate_in_world(truth, truth_poses.poses[ref], fused, max_distance_m)
