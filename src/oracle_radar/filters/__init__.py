"""Pure, batched Kalman kernels and covariance hygiene."""

from oracle_radar.filters.covariance import CovarianceRepairs, make_pd, regularize_condition
from oracle_radar.filters.kalman import kf_predict, kf_update

__all__ = ["CovarianceRepairs", "kf_predict", "kf_update", "make_pd", "regularize_condition"]
