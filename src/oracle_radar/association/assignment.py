"""Gated minimum-cost one-to-one assignment (Hungarian / shortest augmenting path)."""

from __future__ import annotations

import numpy as np

from oracle_radar.association import kernels


def assign(cost: np.ndarray, gate: float) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-cost assignment among the pairs whose cost is ``<= gate``.

    Pairs above the gate (or non-finite) are infeasible. Among assignments this maximises the
    number of feasible pairs first and then minimises their total cost: infeasible entries get a
    cost larger than any sum of feasible ones, and pairs landing on them are dropped. Solved by
    :func:`oracle_radar.association.kernels.gated_assign`, SciPy's ``linear_sum_assignment``
    algorithm compiled (the same pairs, ties included; tested against it).

    Parameters
    ----------
    cost : (M, N) cost matrix.
    gate : largest acceptable cost.

    Returns
    -------
    rows, cols : int arrays of equal length, the accepted pairs.
    """
    cost = np.ascontiguousarray(cost, dtype=float)
    if cost.size == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    return kernels.gated_assign(cost, float(gate))
