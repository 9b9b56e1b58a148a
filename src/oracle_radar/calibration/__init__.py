"""Self-calibration of a radar network from the trajectories of people who walk by."""

from oracle_radar.calibration.calibrator import CalibrationError, Calibrator
from oracle_radar.calibration.pairwise import CalibrationConfig, PairResult, calibrate_pair
from oracle_radar.calibration.rigid import fit_rigid
from oracle_radar.calibration.trajectories import Trajectory, extract_trajectories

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
