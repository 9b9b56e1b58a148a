"""The interchange formats of the project (``shared/spec/formats.md``)."""

from oracle_radar.io.errors import FormatError
from oracle_radar.io.poses import PoseSet, read_poses, write_poses
from oracle_radar.io.recording import (
    RadarMessage,
    iter_recording,
    message_to_dict,
    parse_message,
    read_recording,
    write_recording,
)
from oracle_radar.io.tables import TrackTable, read_fused, read_truth, write_fused, write_truth

__all__ = [
    "FormatError",
    "PoseSet",
    "RadarMessage",
    "TrackTable",
    "iter_recording",
    "message_to_dict",
    "parse_message",
    "read_fused",
    "read_poses",
    "read_recording",
    "read_truth",
    "write_fused",
    "write_poses",
    "write_recording",
    "write_truth",
]
