"""Motion, measurement and pose models."""

from oracle_radar.models.motion import cv_process_noise, cv_transition
from oracle_radar.models.pose import Pose2D
from oracle_radar.models.radar import polar_measurement_cov

__all__ = ["Pose2D", "cv_process_noise", "cv_transition", "polar_measurement_cov"]
