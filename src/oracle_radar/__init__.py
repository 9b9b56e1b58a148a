"""oracle-radar: people tracking with self-calibrating networks of mmWave radars.

The package follows the data flow ``io -> sensor -> calibration / fusion -> metrics``:

- :mod:`oracle_radar.io`: the interchange formats (recordings, poses, truth, fused tracks).
- :mod:`oracle_radar.models`: constant-velocity motion, radar measurement noise, 2-D poses.
- :mod:`oracle_radar.filters`: batched Kalman kernels and covariance hygiene.
- :mod:`oracle_radar.association`: gated Mahalanobis costs and Hungarian assignment.
- :mod:`oracle_radar.sensor`: the per-radar tracker (point cloud -> tracks).
- :mod:`oracle_radar.sim`: the simulator of the paper's lab and radars.
- :mod:`oracle_radar.metrics`: CLEAR-MOT, IDF1 and calibration errors.
"""

__version__ = "0.1.0"
