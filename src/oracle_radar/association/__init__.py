"""Gating and assignment."""

from oracle_radar.association.assignment import assign
from oracle_radar.association.gating import mahalanobis_matrix

__all__ = ["assign", "mahalanobis_matrix"]
