"""Data association: gated assignment (Hungarian) and its compiled kernels."""

from oracle_radar.association.assignment import assign

__all__ = ["assign"]
