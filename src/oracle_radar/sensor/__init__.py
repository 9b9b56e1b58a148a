"""The per-radar tracker: point cloud -> clusters -> constant-velocity Kalman tracks."""

from oracle_radar.sensor.clustering import dbscan
from oracle_radar.sensor.tracker import RadarTracker, TrackerConfig, track_messages

__all__ = ["RadarTracker", "TrackerConfig", "dbscan", "track_messages"]
