"""The interchange formats of the project (``shared/spec/formats.md``)."""

from oracle_radar._lazy import lazy_exports
from oracle_radar.io.errors import FormatError

#: Where each name of the package lives: imported on first use, so that a command that
#: needs one part does not pay for the others (SciPy's image filters, Numba's kernels).
_WHERE = {
    "PoseSet": "oracle_radar.io.poses",
    "read_poses": "oracle_radar.io.poses",
    "write_poses": "oracle_radar.io.poses",
    "RadarMessage": "oracle_radar.io.recording",
    "iter_recording": "oracle_radar.io.recording",
    "message_to_dict": "oracle_radar.io.recording",
    "parse_message": "oracle_radar.io.recording",
    "read_recording": "oracle_radar.io.recording",
    "write_recording": "oracle_radar.io.recording",
    "TrackTable": "oracle_radar.io.tables",
    "read_fused": "oracle_radar.io.tables",
    "read_truth": "oracle_radar.io.tables",
    "write_fused": "oracle_radar.io.tables",
    "write_truth": "oracle_radar.io.tables",
}


__getattr__, __dir__ = lazy_exports(__name__, _WHERE)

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
