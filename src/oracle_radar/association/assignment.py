"""Gated minimum-cost one-to-one assignment (Hungarian / Jonker-Volgenant via SciPy)."""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment


def assign(cost: np.ndarray, gate: float) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-cost assignment among the pairs whose cost is ``<= gate``.

    Pairs above the gate (or non-finite) are infeasible. Among assignments this maximises the
    number of feasible pairs first and then minimises their total cost: infeasible entries get a
    cost larger than any sum of feasible ones, and pairs landing on them are dropped.

    Parameters
    ----------
    cost : (M, N) cost matrix.
    gate : largest acceptable cost.

    Returns
    -------
    rows, cols : int arrays of equal length, the accepted pairs.
    """
    cost = np.asarray(cost, dtype=float)
    empty = np.zeros(0, dtype=int)
    if cost.size == 0:
        return empty, empty
    feasible = np.isfinite(cost) & (cost <= gate)
    if not feasible.any():
        return empty, empty
    finite_sum = np.abs(cost[feasible]).sum()
    big = 2.0 * finite_sum + 1.0
    c = np.where(feasible, cost, big)
    rows, cols = linear_sum_assignment(c)
    keep = feasible[rows, cols]
    return rows[keep], cols[keep]
