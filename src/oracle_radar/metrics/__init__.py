"""Tracking (CLEAR-MOT, IDF1) and calibration metrics."""

from oracle_radar.metrics.calibration import pose_errors
from oracle_radar.metrics.clear import ClearMot, Frame, clear_mot, evaluate_tables

__all__ = ["ClearMot", "Frame", "clear_mot", "evaluate_tables", "pose_errors"]
