"""Self-calibration of a radar network from the trajectories of people who walk by."""

from oracle_radar._lazy import lazy_exports

#: Where each name lives: imported on first use, so that the fusion center, which shares
#: two compiled loops with calibration, does not import SciPy's optimisers with them.
_WHERE = {
    "CalibrationError": "oracle_radar.calibration.calibrator",
    "Calibrator": "oracle_radar.calibration.calibrator",
    "CalibrationConfig": "oracle_radar.calibration.pairwise",
    "PairResult": "oracle_radar.calibration.pairwise",
    "calibrate_pair": "oracle_radar.calibration.pairwise",
    "fit_rigid": "oracle_radar.calibration.rigid",
    "Trajectory": "oracle_radar.calibration.trajectories",
    "extract_trajectories": "oracle_radar.calibration.trajectories",
}

__getattr__, __dir__ = lazy_exports(__name__, _WHERE)

__all__ = [
    "CalibrationConfig",
    "CalibrationError",
    "Calibrator",
    "PairResult",
    "Trajectory",
    "calibrate_pair",
    "extract_trajectories",
    "fit_rigid",
]
