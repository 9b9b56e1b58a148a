"""Assignment against brute force (the gated costs are tested in test_kernels.py)."""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from oracle_radar.association.assignment import assign


def _brute(cost: np.ndarray, gate: float) -> tuple[int, float]:
    """Best (most pairs, then least cost) one-to-one assignment by enumeration."""
    M, N = cost.shape
    best = (0, 0.0)
    for k in range(min(M, N), 0, -1):
        found = None
        for rows in itertools.combinations(range(M), k):
            for cols in itertools.permutations(range(N), k):
                c = cost[list(rows), list(cols)]
                if np.all(c <= gate):
                    s = float(c.sum())
                    if found is None or s < found:
                        found = s
        if found is not None:
            return k, found
    return best


@settings(max_examples=150, deadline=None)
@given(st.integers(1, 4), st.integers(1, 4), st.integers(0, 10_000))
def test_assign_matches_brute_force(M, N, seed) -> None:
    rng = np.random.default_rng(seed)
    cost = rng.uniform(0, 10, (M, N))
    gate = 5.0
    rows, cols = assign(cost, gate)
    k, s = _brute(cost, gate)
    assert len(rows) == k
    assert np.all(cost[rows, cols] <= gate)
    assert cost[rows, cols].sum() == np.float64(s) or abs(cost[rows, cols].sum() - s) < 1e-9
    assert len(set(rows)) == len(rows) and len(set(cols)) == len(cols)


def test_assign_handles_empty_and_infinite() -> None:
    r, c = assign(np.zeros((0, 3)), 1.0)
    assert len(r) == 0
    r, c = assign(np.array([[np.inf, 0.5], [np.nan, np.inf]]), 1.0)
    assert r.tolist() == [0] and c.tolist() == [1]
