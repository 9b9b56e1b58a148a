"""``oracle evaluate``: fused tracks (in a reference radar's frame) against ground truth."""

from __future__ import annotations

from oracle_radar.io.poses import PoseSet
from oracle_radar.io.tables import TrackTable
from oracle_radar.metrics.clear import ClearMot, evaluate_tables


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
    pose = truth_poses.poses[ref]
    world = TrackTable(
        fused.t, fused.ids, pose.apply_points(fused.xy) if len(fused) else fused.xy, None
    )
    return evaluate_tables(truth, world, max_distance_m)
