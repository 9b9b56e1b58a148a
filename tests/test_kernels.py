"""The compiled small-matrix kernels against NumPy / SciPy recomputations."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import scipy.linalg

from oracle_radar.association import kernels as association_kernels
from oracle_radar.calibration import kernels as calibration_kernels
from oracle_radar.filters import linalg
from oracle_radar.filters.kalman import kf_predict
from oracle_radar.fusion import kernels as fusion_kernels
from oracle_radar.fusion import report_kernels
from oracle_radar.models.motion import cv_process_noise, cv_transition


def _spd(rng, n: int, d: int = 4, spread: float = 3.0) -> np.ndarray:
    """Random symmetric positive-definite matrices over many orders of magnitude."""
    A = rng.normal(size=(n, d, d))
    S = A @ A.transpose(0, 2, 1) + 1e-3 * np.eye(d)
    return S * np.exp(spread * rng.normal(size=(n, 1, 1)))


def _cv_cov(rng, n: int) -> np.ndarray:
    """Covariances shaped like a CV track's: position and velocity of different scales,
    position-velocity correlation."""
    out = np.empty((n, 4, 4))
    for k in range(n):
        sp, sv, rho = (
            np.exp(rng.normal(-2.5, 1.0)),
            np.exp(rng.normal(-1.0, 1.0)),
            rng.uniform(-0.9, 0.9),
        )
        ax = np.array([[sp * sp, rho * sp * sv], [rho * sp * sv, sv * sv]])
        out[k] = 0.0
        out[k][np.ix_([0, 2], [0, 2])] = ax
        out[k][np.ix_([1, 3], [1, 3])] = ax * rng.uniform(0.5, 2.0)
    return out


def test_eig_range_matches_lapack(rng) -> None:
    M = np.concatenate([_spd(rng, 300), _spd(rng, 100) - 2.0 * np.eye(4), _cv_cov(rng, 100)])
    M[::11] = np.diag([1.0, 1.0, 1e-12, 3.0])  # nearly singular and already diagonal
    W = np.empty((4, 4))
    for A in M:
        lo, hi = linalg.eig_range(A, W)
        w = scipy.linalg.eigvalsh(A)
        scale = np.abs(w).max()
        assert abs(lo - w[0]) <= 1e-13 * scale
        assert abs(hi - w[-1]) <= 1e-13 * scale


def test_inverse_matches_numpy(rng) -> None:
    C = np.concatenate([_spd(rng, 200), _cv_cov(rng, 200)])
    P = linalg.inv_sym(C)
    ref = np.linalg.inv(C)
    ref = 0.5 * (ref + ref.mT)
    scale = np.abs(ref).max(axis=(1, 2), keepdims=True)
    # the relative error an inverse can have grows with the condition number
    cond = np.linalg.cond(C)[:, None, None]
    assert (np.abs(P - ref) <= 1e-14 * cond * scale).all()
    assert np.allclose(P @ C, np.eye(4), atol=1e-9 * cond.max())


def test_repair_flags_match_eigvalsh(rng) -> None:
    C = np.concatenate(
        [_spd(rng, 200, spread=1.0), _spd(rng, 100) - 0.5 * np.eye(4), _cv_cov(rng, 200)]
    )
    C[5, 0, 0] = np.nan
    for scale_free in (True, False):
        for c_max in (50.0, -1.0):
            Cs, bad_pd, bad_cond, n_bad = linalg.needs_repair(C, c_max, scale_free, 1e-9)
            assert n_bad == (bad_pd | bad_cond).sum()
            np.testing.assert_array_equal(Cs, 0.5 * (C + C.mT))
            finite = np.isfinite(C).all(axis=(1, 2))
            M = C[finite]
            if scale_free:
                sd = np.sqrt(np.maximum(np.diagonal(M, axis1=1, axis2=2), 1e-300))
                M = M / (sd[:, :, None] * sd[:, None, :])
            w = np.linalg.eigvalsh(M)
            ref_pd = w[:, 0] <= 1e-9 * np.maximum(np.abs(w).max(axis=1), 1.0)
            ref_cond = ~ref_pd & (w[:, -1] > c_max * w[:, 0]) if c_max > 0 else ~ref_pd & False
            assert (bad_pd[finite] == ref_pd).all()
            assert (bad_cond[finite] == ref_cond).all()
            assert not bad_pd[~finite].any() and not bad_cond[~finite].any()
            assert ref_pd.any() and (ref_cond.any() or c_max < 0)  # both kinds occur


def test_the_shortcuts_past_the_eigenvalues_never_decide_otherwise(rng) -> None:
    """Gershgorin's discs (needs_repair) and a successful Cholesky (psd_mask) skip the
    eigenvalues only where these would agree: on matrices around both thresholds, every
    shortcut taken matches eigvalsh, and both shortcuts are taken often."""
    base = np.concatenate([_cv_cov(rng, 300), _spd(rng, 300, spread=1.0)])
    sd = np.sqrt(np.diagonal(base, axis1=1, axis2=2))
    R = base / (sd[:, :, None] * sd[:, None, :])
    # correlation matrices squeezed towards and past singular (cond near and above 50)
    R = np.concatenate([R, *(t * R + (1 - t) * np.eye(4) for t in (1.2, 1.5, 3.0))])
    R = 0.5 * (R + R.mT)
    W = np.empty((4, 4))
    took_g = took_c = 0
    for c_max in (50.0, 5.0, -1.0):
        for M in R:
            w = np.linalg.eigvalsh(M)
            if linalg._surely_well_conditioned(M, c_max, 1e-9):
                took_g += 1
                assert w[0] > 1e-9 * max(np.abs(w).max(), 1.0)
                assert c_max <= 0 or w[-1] <= c_max * w[0]
            if c_max < 0 and linalg._cholesky_succeeds(M, W):
                took_c += 1
                assert w[0] >= -1e-9 * max(1.0, abs(w[-1]))
    assert took_g > 300 and took_c > 300
    w = np.linalg.eigvalsh(R)
    assert (w[:, 0] <= 0).sum() > 300 and (w[:, -1] > 50 * w[:, 0]).sum() > 300  # both sides
    assert not linalg._cholesky_succeeds(np.diag([1.0, 1.0, -1e-3, 1.0]), W)


def test_psd_mask_matches_its_definition(rng) -> None:
    # positive definite, then negative definite (every eigenvalue taken below 0)
    S = _spd(rng, 50)
    C = np.concatenate([_spd(rng, 50), S - 1.5 * np.linalg.eigvalsh(S)[:, -1:, None] * np.eye(4)])
    C[0, 1, 2] += 1e-3  # not symmetric
    C[1, 3, 3] = np.inf
    C[2] = 0.0  # positive semi-definite: accepted
    ok = linalg.psd_mask(C, 1e-9)
    w = np.linalg.eigvalsh(np.where(np.isfinite(C), C, 0.0))
    ref = w[:, 0] >= -1e-9 * np.maximum(1.0, np.abs(w[:, -1]))
    ref[:2] = False
    assert (ok == ref).all()
    assert ok[2] and ok[:50].sum() == 48 and not ok[50:].any()


def test_valid_tracks_is_finite_bounded_and_psd(rng) -> None:
    n = 60
    x, C = rng.normal(size=(n, 4)), _cv_cov(rng, n)
    x[0, 2] = np.nan
    x[1, 0] = 2e6
    C[2, 3, 3] = 2e12
    C[3] = -C[3]
    C[4, 0, 1] += 1e-4  # not symmetric
    C[5, 1, 1] = np.inf
    ok = linalg.valid_tracks(x, C, 1e6, 1e-9)
    ref = (
        np.isfinite(x).all(axis=1)
        & (np.abs(x) <= 1e6).all(axis=1)
        & (np.abs(C) <= 1e12).all(axis=(1, 2))
        & linalg.psd_mask(C, 1e-9)
    )
    assert (ok == ref).all()
    assert not ok[:6].any() and ok[6:].all()


def test_pair_mahalanobis_matches_solve(rng) -> None:
    n = 300
    xa, xb = rng.normal(size=(n, 4)), rng.normal(size=(n, 4))
    Ca, Cb = _cv_cov(rng, n), _spd(rng, n, spread=1.0)
    d = linalg.pair_mahalanobis(xa, Ca, xb, Cb)
    dx = xa - xb
    ref = np.einsum("ni,ni->n", dx, np.linalg.solve(Ca + Cb, dx[..., None])[..., 0])
    np.testing.assert_allclose(d, ref, rtol=1e-9)
    # not positive definite: no distance
    bad = -np.tile(np.eye(4), (1, 1, 1))
    assert linalg.pair_mahalanobis(xa[:1], bad, xb[:1], bad * 0.5)[0] == np.inf


@pytest.mark.parametrize("dt", [0.0, 1 / 15, -0.4, 2.5])
def test_cv_predict_matches_the_textbook_kalman_prediction(rng, dt: float) -> None:
    n = 40
    x, C = rng.normal(size=(n, 4)), _cv_cov(rng, n)
    steps = np.full(n, dt) * rng.uniform(0.5, 1.5, n)
    xo, Co = linalg.cv_predict(x, C, steps, 0.7)
    xr, Cr = kf_predict(x, C, cv_transition(steps), cv_process_noise(steps, 0.7))
    np.testing.assert_allclose(xo, xr, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(Co, Cr, rtol=1e-12, atol=1e-15)
    assert (Co == Co.mT).all()


def test_to_frame_and_predict_is_rotation_translation_then_prediction(rng) -> None:
    n, m = 30, 3
    x, C = rng.normal(size=(n, 4)), _cv_cov(rng, n)
    ang = rng.uniform(-np.pi, np.pi, m)
    R2 = np.array([[[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]] for a in ang])
    R = np.array([scipy.linalg.block_diag(r, r) for r in R2])
    t = np.column_stack([rng.normal(size=(m, 2)), np.zeros((m, 2))])
    which = rng.integers(0, m, n)
    dt = rng.uniform(0.0, 0.2, n)
    xo, Co = linalg.to_frame_and_predict(x, C, R, t, which, dt, 0.3)
    xr = np.einsum("nij,nj->ni", R[which], x) + t[which]
    Cr = R[which] @ C @ R[which].mT
    xr, Cr = kf_predict(xr, Cr, cv_transition(dt), cv_process_noise(dt, 0.3))
    np.testing.assert_allclose(xo, xr, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(Co, Cr, rtol=1e-12, atol=1e-15)


def test_scatter_add_and_matvec_match_numpy(rng) -> None:
    P, y = rng.normal(size=(5, 4, 4)), rng.normal(size=(5, 4))
    rows = np.array([0, 3, 3, 1, 0, 3])
    dP, dy = rng.normal(size=(6, 4, 4)), rng.normal(size=(6, 4))
    Pr, yr = P.copy(), y.copy()
    np.add.at(Pr, rows, dP)
    np.add.at(yr, rows, dy)
    linalg.scatter_add(P, y, rows, dP, dy)
    np.testing.assert_allclose(P, Pr, rtol=1e-14)
    np.testing.assert_allclose(y, yr, rtol=1e-14)
    np.testing.assert_allclose(linalg.matvec(P, y), (P @ y[..., None])[..., 0], rtol=1e-13)


def _best_per_key_by_sort(keys, r, mask):
    """The sort-based rule: per key, the masked sample of least r (stable: first on a tie)."""
    idx = np.flatnonzero(mask)
    out = np.zeros_like(mask)
    if len(idx):
        order = idx[np.lexsort((r[idx], keys[idx]))]
        out[order[np.r_[True, np.diff(keys[order]) != 0]]] = True
    return out


def test_best_per_key_matches_the_sort_with_ties(rng) -> None:
    for _ in range(50):
        n = int(rng.integers(1, 200))
        keys = rng.integers(0, 30, n)
        r = rng.integers(0, 5, n).astype(float)  # many equal residuals: ties decide
        mask = rng.random(n) < 0.7
        got = calibration_kernels.best_per_key(keys, r, mask, 30)
        np.testing.assert_array_equal(got, _best_per_key_by_sort(keys, r, mask))
        assert got.dtype == bool


def _nearest_in_time_by_sort(tr, to, tol):
    """Nearest-in-time pairing as NumPy does it with searchsorted and a stable sort."""
    j = np.searchsorted(to, tr)
    j0, j1 = np.clip(j - 1, 0, len(to) - 1), np.clip(j, 0, len(to) - 1)
    d0, d1 = np.abs(tr - to[j0]), np.abs(tr - to[j1])
    jj, d = np.where(d1 < d0, j1, j0), np.minimum(d0, d1)
    i = np.flatnonzero(d <= tol)
    jj, d = jj[i], d[i]
    order = np.lexsort((d, jj))
    sel = np.sort(order[np.r_[True, np.diff(jj[order]) != 0]]) if len(i) else i
    return i[sel], jj[sel], d[sel]


def test_nearest_in_time_matches_the_sort_with_ties(rng) -> None:
    for _ in range(50):
        # times on a 0.01 s grid with repeats, so distances tie exactly
        tr = np.sort(rng.integers(0, 300, int(rng.integers(1, 80)))) * 0.01
        to = np.sort(rng.integers(0, 300, int(rng.integers(1, 80)))) * 0.01
        tol = float(rng.choice([0.0, 0.01, 0.05, 1.0]))
        got = calibration_kernels.nearest_in_time(tr, to, tol)
        want = _nearest_in_time_by_sort(tr, to, tol)
        for g, w in zip(got, want, strict=True):
            np.testing.assert_array_equal(g, w)
        assert len(np.unique(got[1])) == len(got[1])  # each other sample once


def _cost(rng, t: int, nr: int, nc: int) -> np.ndarray:
    """Random costs: continuous, small integers (many ties) or with infeasible entries."""
    if t % 3 == 0:
        return rng.random((nr, nc))
    if t % 3 == 1:
        return rng.integers(0, 3, (nr, nc)).astype(float)
    c = 100 * rng.random((nr, nc))
    c[rng.random((nr, nc)) < 0.4] = np.inf
    return c


def test_lsap_gives_scipys_pairs_ties_included(rng) -> None:
    from scipy.optimize import linear_sum_assignment

    for t in range(3000):
        c = _cost(rng, t - t % 3, *rng.integers(1, 7, 2))  # finite kinds only
        a, b = linear_sum_assignment(c)
        a2, b2 = association_kernels.lsap(c)
        np.testing.assert_array_equal(a2, a)
        np.testing.assert_array_equal(b2, b)


def _assign_by_scipy(cost, gate):
    """The gated assignment on SciPy's linear_sum_assignment: infeasible pairs cost twice
    the summed feasible costs plus one, and are dropped after."""
    from scipy.optimize import linear_sum_assignment

    feasible = np.isfinite(cost) & (cost <= gate)
    if not feasible.any():
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    big = 2.0 * np.abs(cost[feasible]).sum() + 1.0
    rows, cols = linear_sum_assignment(np.where(feasible, cost, big))
    keep = feasible[rows, cols]
    return rows[keep], cols[keep]


def test_gated_assign_gives_the_pairs_of_scipys_assignment(rng) -> None:
    from oracle_radar.association.assignment import assign

    for t in range(3000):
        c = _cost(rng, t, *rng.integers(1, 7, 2))
        c[c > 90] = np.nan if t % 2 else c[c > 90]
        a, b = _assign_by_scipy(c, 50.0)
        a2, b2 = assign(c, 50.0)
        np.testing.assert_array_equal(a2, a)
        np.testing.assert_array_equal(b2, b)


@pytest.mark.parametrize("n", [0, 1, 7, 8, 9, 127, 128, 129, 300, 1001, 4097])
def test_pairwise_sum_is_numpys_sum_to_the_bit(rng, n: int) -> None:
    x = np.exp(10 * rng.normal(size=n))
    assert linalg._pairwise_sum(x, n) == x.sum()


def test_gated_costs_are_the_solved_distances_inside_the_bound(rng) -> None:
    xa, xb = rng.normal(size=(7, 4)), rng.normal(size=(9, 4))
    Ca, Cb = 0.05 * _spd(rng, 7, spread=0.5), 0.05 * _spd(rng, 9, spread=0.5)
    gate = 9.0
    D = association_kernels.gated_costs(xa, Ca, xb, Cb, gate)
    for i in range(7):
        for j in range(9):
            dx = xa[i] - xb[j]
            d = dx @ np.linalg.solve(Ca[i] + Cb[j], dx)
            bound = (dx[:2] ** 2).sum() / (np.trace(Ca[i][:2, :2]) + np.trace(Cb[j][:2, :2]))
            if bound <= gate:
                assert D[i, j] == pytest.approx(d, rel=1e-10)
            else:
                assert D[i, j] == np.inf and d > gate  # the bound only drops pairs outside
    assert np.isfinite(D).any() and np.isinf(D).any()


def test_assign_per_radar_is_an_optimal_assignment_of_each_radar(rng) -> None:
    """Each radar's pairs: as many, and as cheap in total, as one gated Hungarian over all of
    that radar's tracks and the central tracks it has not fed; no central track takes two
    tracks of one radar, no track goes twice."""

    for _t in range(400):
        M, N, R = rng.integers(1, 6), rng.integers(1, 9), rng.integers(1, 4)
        D = 100 * rng.random((M, N))
        D[rng.random((M, N)) < 0.5] = np.inf
        radar = rng.integers(0, R, N)
        taken = rng.random((M, R)) < 0.2
        c, s = association_kernels.assign_per_radar(D, taken, radar, 80.0)
        assert len(set(s.tolist())) == len(s)
        assert len(set(zip(c.tolist(), radar[s].tolist(), strict=True))) == len(c)
        assert not taken[c, radar[s]].any() and (D[c, s] <= 80.0).all()
        for r in range(R):
            cols = np.flatnonzero(radar == r)
            sub = np.where(taken[:, [r]], np.inf, D[:, cols])
            a, b = _assign_by_scipy(sub, 80.0)
            mine = radar[s] == r
            assert mine.sum() == len(a)
            assert D[c[mine], s[mine]].sum() == pytest.approx(sub[a, b].sum(), rel=1e-12)


def test_fuse_information_is_the_information_sum(rng) -> None:
    """Central tracks gain P_s - P_bar (decorrelated pairs) or P_s; the association filters
    gain P_s: against the textbook sum with inverses."""
    M, K = 4, 6
    cx, ax, xs, mx = (rng.normal(size=(n, 4)) for n in (M, M, K, K))
    cC, aC = 0.1 * _spd(rng, M, spread=0.3), 0.1 * _spd(rng, M, spread=0.3)
    Cs = 0.1 * _spd(rng, K, spread=0.3)
    mC = 4 * Cs  # a sensor's older estimate holds less information than its new one
    pc = np.array([0, 2, 2, 3, 0, 2])
    same = np.array([True, False, True, True, False, False])
    mi = np.flatnonzero(same)  # rows of the older estimates, in pair order
    fx, fC, gx, gC = cx.copy(), cC.copy(), ax.copy(), aC.copy()
    n = fusion_kernels.fuse_information(
        fx, fC, gx, gC, pc, xs, Cs, same, mx, mC, mi, -1.0, True, 1e-9
    )
    u = np.unique(pc)
    assert n == len(u)
    inv = np.linalg.inv
    for c in range(M):
        if c not in u:  # untouched
            assert np.array_equal(fx[c], cx[c]) and np.array_equal(gC[c], aC[c])
            continue
        k = np.flatnonzero(pc == c)
        P = inv(cC[c]) + sum(inv(Cs[j]) - (inv(mC[j]) if same[j] else 0) for j in k)
        y = inv(cC[c]) @ cx[c] + sum(
            inv(Cs[j]) @ xs[j] - (inv(mC[j]) @ mx[j] if same[j] else 0) for j in k
        )
        np.testing.assert_allclose(fC[c], inv(P), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(fx[c], inv(P) @ y, rtol=1e-9, atol=1e-12)
        Pa = inv(aC[c]) + sum(inv(Cs[j]) for j in k)
        ya = inv(aC[c]) @ ax[c] + sum(inv(Cs[j]) @ xs[j] for j in k)
        np.testing.assert_allclose(gC[c], inv(Pa), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(gx[c], inv(Pa) @ ya, rtol=1e-9, atol=1e-12)
    # an older estimate more certain than the new one leaves an indefinite precision: the
    # kernel changes nothing and says so (the caller repairs it)
    fx, fC, gx, gC = cx.copy(), cC.copy(), ax.copy(), aC.copy()
    n = fusion_kernels.fuse_information(
        fx, fC, gx, gC, pc, xs, Cs, same, mx, Cs / 50, mi, -1.0, True, 1e-9
    )
    assert n == -1
    for got, was in ((fx, cx), (fC, cC), (gx, ax), (gC, aC)):
        assert np.array_equal(got, was)


def test_sensor_tracks_is_validity_then_frame_and_prediction(rng) -> None:
    n = 12
    x, C = rng.normal(size=(n, 4)), _cv_cov(rng, n)
    x[3, 1] = np.nan
    C[5] = -C[5]
    tids = np.arange(n, dtype=np.int64)
    tids[7] = 2**32
    R = np.array([np.eye(4), np.kron(np.eye(2), [[0.0, -1.0], [1.0, 0.0]])])
    t = rng.normal(size=(2, 4))
    counts = np.array([3, 0, 4, 5])  # four track sets, one of them empty
    radar, lag = np.array([0, 1, 1, 0]), np.array([0.02, 0.5, 0.07, 0.0])
    which, dt = np.repeat(radar, counts), np.repeat(lag, counts)
    ok, rk, keys, xp, Cp, var, n_bad = fusion_kernels.sensor_tracks(
        x, C, tids, radar, lag, counts, R, t, 1.5, 1e4, 1e-9, 50.0, True, 1e-9
    )
    np.testing.assert_array_equal(np.flatnonzero(~ok), [3, 5, 7])
    np.testing.assert_array_equal(rk, which[ok])
    np.testing.assert_array_equal(keys, (which[ok] << 32) | tids[ok])
    xr, Cr = linalg.to_frame_and_predict(x[ok], C[ok], R, t, which[ok], dt[ok], 1.5)
    np.testing.assert_array_equal(xp, xr)
    np.testing.assert_array_equal(Cp, 0.5 * (Cr + Cr.mT))
    np.testing.assert_array_equal(var, C[ok, 0, 0] + C[ok, 1, 1])
    assert n_bad == linalg.needs_repair(Cr, 50.0, True, 1e-9)[3]


def test_close_pairs_match_numpy(rng) -> None:
    xy = rng.uniform(0, 2, size=(15, 2))
    fed = rng.integers(-1, 6, size=(15, 3))
    a, b, both = report_kernels.close_pairs(xy, fed, 3, 0.5)
    dd = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
    ii, jj = np.nonzero(dd < 0.5)
    up = ii < jj
    np.testing.assert_array_equal(a, ii[up])
    np.testing.assert_array_equal(b, jj[up])
    np.testing.assert_array_equal(both, ((fed[a] == fed[b]) & (fed[a] >= 3)).any(axis=1))


def test_outside_by_and_shared_cells_match_the_hull(rng) -> None:
    from scipy.spatial import ConvexHull

    hull = ConvexHull(rng.uniform(0, 4, size=(30, 2)))
    xy = rng.uniform(-1, 5, size=(200, 2))
    eq = hull.equations
    ref = (xy @ eq[:, :2].T + eq[:, 2]).max(axis=1)
    np.testing.assert_allclose(report_kernels.outside_by(eq, xy), ref, rtol=0, atol=1e-12)
    inside = ref <= 0
    assert inside.any() and (~inside).any()
    # shared: two or more radars fed the track since slot 5 (or warm: all); lone: exactly one
    n = 40
    xy = rng.uniform(-1, 5, size=(n, 2))
    c = rng.random(n) < 0.8
    fed = rng.integers(0, 10, size=(n, 3))
    recent = (fed >= 5).sum(axis=1)
    for warm in (False, True):
        shared, lone, pts = report_kernels.shared_cells(xy, c, fed, 5, warm, 0.25, eq)
        np.testing.assert_array_equal(shared, c & ((recent >= 2) | warm))
        np.testing.assert_array_equal(lone, c & (recent == 1))
        cell = np.floor(xy[shared] / 0.25)
        corners = np.array([[0, 0], [1, 0], [0, 1], [1, 1]], dtype=float)
        allc = (cell[:, None, :] + corners[None]).reshape(-1, 2) * 0.25
        out = allc[(allc @ eq[:, :2].T + eq[:, 2]).max(axis=1) > 1e-9]
        np.testing.assert_array_equal(pts, out)
        every = report_kernels.shared_cells(xy, c, fed, 5, warm, 0.25, np.zeros((0, 3)))[2]
        np.testing.assert_array_equal(every, allc)
        np.testing.assert_array_equal(report_kernels.cells_outside(xy[shared], 0.25, eq), out)


@pytest.mark.parametrize("grid", [False, True])
def test_convex_hull_matches_scipy(rng, grid) -> None:
    """The same vertices as Qhull's and the same facet equations, on random points and on
    grid corners (points on the edges, repeated points: what the shared area feeds it)."""
    from scipy.spatial import ConvexHull

    for _ in range(300):
        pts = rng.uniform(-5, 5, size=(int(rng.integers(3, 60)), 2))
        if grid:
            pts = np.floor(pts / 0.25) * 0.25
        ref = ConvexHull(pts)
        V, eq = report_kernels.convex_hull(pts)
        assert {tuple(p) for p in V} == {tuple(p) for p in pts[ref.vertices]}
        assert len(eq) == len(ref.equations)
        for row in eq:  # each facet is one of Qhull's
            assert np.abs(ref.equations - row).max(axis=1).min() < 1e-12
        # counter-clockwise: a positive area (shoelace), and every point inside
        x, y = V[:, 0], V[:, 1]
        assert 0.5 * (x @ np.roll(y, -1) - y @ np.roll(x, -1)) == pytest.approx(ref.volume)
        assert report_kernels.outside_by(eq, pts).max() < 1e-12


def test_convex_hull_of_points_on_a_line() -> None:
    V, eq = report_kernels.convex_hull(np.array([[0.0, 0.0], [2.0, 2.0], [1.0, 1.0]]))
    np.testing.assert_array_equal(V, [[0.0, 0.0], [2.0, 2.0]])
    far = report_kernels.outside_by(eq, np.array([[1.0, 1.0], [0.0, 2.0]]))
    assert far[0] == pytest.approx(0.0, abs=1e-12) and far[1] == pytest.approx(np.sqrt(2))


def _mn_decide_numpy(hits, age, confirmed, *, confirm_m, confirm_n, keep_m, keep_n):
    """The m/n rules in NumPy (the reference of the compiled mn_decide)."""
    from oracle_radar.sensor.lifecycle import count_hits

    n_c = count_hits(hits, confirm_n)
    newly = ~confirmed & (n_c >= confirm_m)
    conf = confirmed | newly
    misses = np.minimum(age, confirm_n) - n_c
    dead = ~conf & (misses > confirm_n - confirm_m)
    dead |= conf & (age >= keep_n) & (count_hits(hits, keep_n) < keep_m)
    return newly, dead


def test_mn_decide_compiled_matches_the_numpy_rules(rng) -> None:
    from oracle_radar.sensor.lifecycle import mn_decide, push_hits

    hits = np.zeros(200, dtype=np.uint64)
    age = np.zeros(200, dtype=np.int64)
    conf = np.zeros(200, dtype=bool)
    seen = set()
    for _step in range(80):
        hits = push_hits(hits, rng.random(200) < rng.uniform(0.2, 0.9, 200))
        age += 1
        for rules in ((1, 1, 1, 10), (2, 3, 2, 10), (3, 5, 1, 62), (1, 1, 1, 3)):
            kw = dict(zip(("confirm_m", "confirm_n", "keep_m", "keep_n"), rules, strict=True))
            a, b = mn_decide(hits, age, conf, **kw), _mn_decide_numpy(hits, age, conf, **kw)
            np.testing.assert_array_equal(a[0], b[0])
            np.testing.assert_array_equal(a[1], b[1])
            seen |= {("newly", bool(x)) for x in a[0]} | {("dead", bool(x)) for x in a[1]}
        conf |= mn_decide(hits, age, conf, confirm_m=2, confirm_n=3, keep_m=2, keep_n=10)[0]
        conf[rng.random(200) < 0.05] = False
    assert len(seen) == 4  # both outcomes of both rules occur


def test_manage_tracks_is_push_then_the_numpy_rules(rng) -> None:
    from oracle_radar.sensor.lifecycle import push_hits

    hits = rng.integers(0, 2**62, 300, dtype=np.int64).astype(np.uint64)
    hit = rng.random(300) < 0.5
    age, conf = rng.integers(0, 40, 300), rng.random(300) < 0.5
    h, a, newly, dead = fusion_kernels.manage_tracks(hits, hit, age, conf, 2, 3, 2, 10)
    np.testing.assert_array_equal(h, push_hits(hits, hit))
    np.testing.assert_array_equal(a, age + 1)
    ref = _mn_decide_numpy(h, a, conf, confirm_m=2, confirm_n=3, keep_m=2, keep_n=10)
    np.testing.assert_array_equal(newly, ref[0])
    np.testing.assert_array_equal(dead, ref[1])
    assert newly.any() and dead.any() and not dead.all()


def _report_mask_numpy(conf, fed, age, xy, m, T, unfed_s, since, dist, veto):
    """The reporting rules in NumPy and Python (the reference of report_kernels.report_mask)."""
    c = conf.copy()
    n_unfed = 0
    if unfed_s >= 0 and c.any():
        unfed = (m - fed.max(axis=1)) * T > unfed_s
        n_unfed = int((c & unfed).sum())
        c &= ~unfed
    shadow = np.zeros(len(conf), dtype=bool)
    idx = np.flatnonzero(conf)
    if dist > 0 and len(idx) > 1:
        p = xy[idx]
        ii, jj = np.nonzero(np.linalg.norm(p[:, None] - p[None], axis=-1) < dist)
        up = ii < jj
        a, b = idx[ii[up]], idx[jj[up]]
        both = ((fed[a] == fed[b]) & (fed[a] >= since)).any(axis=1) & veto
        older_a = age[a] >= age[b]
        young = np.where(older_a, b, a)[~both]
        old = np.where(older_a, a, b)[~both]
        for o, y in sorted(zip(old, young, strict=True), key=lambda t: -age[t[0]]):
            if not shadow[o]:
                shadow[y] = True
    return c & ~shadow, n_unfed, int(shadow.sum())


def test_report_mask_matches_the_numpy_rules(rng) -> None:
    held = [0, 0]
    for t in range(300):
        n = rng.integers(0, 12)
        conf = rng.random(n) < 0.8
        fed = rng.integers(-1, 30, size=(n, 3))
        age = rng.integers(0, 6, n)  # ties in age
        xy = rng.uniform(0, 1.5, size=(n, 2))
        args = (conf, fed, age, xy, 30, 1 / 15, [-1.0, 0.3][t % 2], 20, 0.35, bool(t % 3))
        got, ref = report_kernels.report_mask(*args), _report_mask_numpy(*args)
        np.testing.assert_array_equal(got[0], ref[0])
        assert got[1:] == ref[1:]
        held[0] += got[1]
        held[1] += got[2]
    assert held[0] > 0 and held[1] > 0  # both rules held tracks back


def test_previous_associations_match_the_lookup(rng) -> None:
    mkey = np.unique(rng.integers(0, 60, 30))
    mcentral = rng.integers(-1, 12, len(mkey))
    mfused_t = rng.uniform(0, 1, len(mkey))
    cid = np.unique(rng.integers(0, 12, 8))
    keys = rng.integers(0, 70, 25)
    idx, found, ci, recent = fusion_kernels.previous_associations(
        cid, mkey, mcentral, mfused_t, keys, 1.0, 0.5
    )
    for k in range(len(keys)):
        hit = np.flatnonzero(mkey == keys[k])
        assert found[k] == bool(len(hit))
        if not len(hit):
            assert ci[k] == -1 and not recent[k]
            continue
        assert idx[k] == hit[0] and recent[k] == (1.0 - mfused_t[hit[0]] <= 0.5)
        where = np.flatnonzero(cid == mcentral[hit[0]])
        assert ci[k] == (where[0] if len(where) else -1)
    assert found.any() and (~found).any() and (ci >= 0).any() and recent.any()


def test_predict_tracks_and_gnn_assign_are_their_parts(rng) -> None:
    cx, ax, mx, xs = (rng.normal(size=(n, 4)) for n in (5, 5, 7, 6))
    cC, aC, mC, Cs = (0.05 * _spd(rng, n, spread=0.3) for n in (5, 5, 7, 6))
    mt = rng.uniform(0, 1, 7)
    out = fusion_kernels.predict_tracks(cx, cC, ax, aC, mx, mC, mt, 0.1, 1.2, 1.5)
    ref = (
        *linalg.cv_predict(cx, cC, np.full(5, 0.1), 1.5),
        *linalg.cv_predict(ax, aC, np.full(5, 0.1), 1.5),
        *linalg.cv_predict(mx, mC, 1.2 - mt, 1.5),
    )
    for a, b in zip(out, ref, strict=True):
        np.testing.assert_array_equal(a, b)
    radar, _prev = rng.integers(0, 2, 6), rng.integers(-1, 5, 6)
    c, s = association_kernels.gnn_assign(ax, aC, xs, Cs, radar, 2, 80.0)
    D = association_kernels.gated_costs(ax, aC, xs, Cs, 80.0)
    c2, s2 = association_kernels.assign_per_radar(D, np.zeros((5, 2), dtype=bool), radar, 80.0)
    assert len(c) > 1
    np.testing.assert_array_equal(c, c2)
    np.testing.assert_array_equal(s, s2)


def _mirror_pairs_reference(x, P, age, idx, feeds, radar_xy, d_min, d_max, side_m, younger, chi2):
    """Person / image pairs by the definition, pair by pair in NumPy."""
    out = []
    for u in range(len(idx)):
        for w in range(u + 1, len(idx)):
            a, b = idx[u], idx[w]
            d = x[b, :2] - x[a, :2]
            dist = np.linalg.norm(d)
            if not d_min <= dist <= d_max:
                continue
            n = d / dist
            c = n @ (x[a, :2] + x[b, :2]) / 2
            who = feeds[a] | feeds[b]
            side = radar_xy[who] @ n - c  # > 0: b's side
            if not (feeds[a].any() and feeds[b].any()):
                continue
            if (side < -side_m).any() and not (side > side_m).any():
                p, g, m = a, b, n
            elif (side > side_m).any() and not (side < -side_m).any():
                p, g, m = b, a, -n
            else:
                continue
            if age[g] > age[p] - younger:
                continue
            M = np.eye(2) - 2 * np.outer(m, m)
            dv = x[g, 2:] - M @ x[p, 2:]
            S = M @ P[p, 2:, 2:] @ M + P[g, 2:, 2:]
            if dv @ np.linalg.solve(S, dv) > chi2:
                continue
            Q = P[p, :2, :2] + P[g, :2, :2]
            t = np.array([-m[1], m[0]])
            out.append((p, g, *m, m @ (x[p, :2] + x[g, :2]) / 2,
                        0.5 * np.sqrt(m @ Q @ m), np.sqrt(t @ Q @ t) / dist))  # fmt: skip
    return out


def test_mirror_pairs_match_the_definition(rng) -> None:
    n, R = 40, 3
    x = np.concatenate([rng.uniform(0, 7, (n, 2)), rng.normal(0, 1, (n, 2))], axis=1)
    # half of the tracks the mirror images of the other half in the wall x = 7
    x[n // 2 :, 0] = 14 - x[: n // 2, 0] + rng.normal(0, 0.05, n // 2)
    x[n // 2 :, 1] = x[: n // 2, 1]
    x[n // 2 :, 2] = -x[: n // 2, 2] + rng.normal(0, 0.1, n // 2)
    x[n // 2 :, 3] = x[: n // 2, 3]
    P = _cv_cov(rng, n) + 0.01 * np.eye(4)
    age = rng.integers(0, 60, n)
    age[: n // 2] += 40  # the people older than their images
    idx = np.sort(rng.choice(n, 34, replace=False))
    feeds = rng.random((n, R)) < 0.6
    radar_xy = np.array([[0.0, 0.0], [0.0, 4.0], [3.5, 0.0]])
    args = (x, P, age, idx, feeds, radar_xy, 0.6, 6.0, 0.4, 15, 9.21)
    got = report_kernels.mirror_pairs(*args)
    want = _mirror_pairs_reference(*args)
    assert len(want) >= 3  # the test exercises the images, not only the rejections
    assert len(got[0]) == len(want)
    for k, row in enumerate(want):
        assert (got[0][k], got[1][k]) == row[:2]
        np.testing.assert_allclose(
            [*got[2][k], got[3][k], got[4][k], got[5][k]], row[2:], rtol=1e-12, atol=1e-12
        )


def test_warm_up_compiles_every_kernel_for_the_types_a_fusion_run_uses() -> None:
    """After warm_up, a fusion run (wall images, shared area, repairs) compiles nothing
    more: a kernel called with another dtype or array layout than warm_up's would be
    compiled again in the middle of a live run, in a fresh environment, for seconds."""
    from dataclasses import replace

    from oracle_radar.bench.splits import variant
    from oracle_radar.calibration.calibrator import median_frame_period
    from oracle_radar.fusion import FusionConfig, fuse_messages
    from oracle_radar.sim.simulate import simulate

    fusion_kernels.warm_up()
    modules = (linalg, association_kernels, fusion_kernels, calibration_kernels)
    kernels = {
        f"{mod.__name__}.{name}": f
        for mod in modules
        for name, f in vars(mod).items()
        if hasattr(f, "signatures") and hasattr(f, "py_func") and f.__module__ == mod.__name__
    }
    assert len(kernels) > 30
    compiled = {name: len(f.signatures) for name, f in kernels.items()}
    sim = simulate(replace(variant("ghosts"), n_people=3, duration_s=15.0, seed=31))
    ref = sim.poses.relative_to("r1").poses
    msgs = [m for m in sim.messages if m.has_tracks]
    slots, center = fuse_messages(msgs, ref, FusionConfig(slot_s=median_frame_period(msgs)))
    assert len(slots) > 100 and center.stats.confirmed > 0
    after = {name: len(f.signatures) for name, f in kernels.items()}
    assert after == compiled, {
        k: (compiled[k], after[k]) for k in compiled if after[k] != compiled[k]
    }


def test_kernels_compiled_in_another_process_load_from_the_cache_here(tmp_path) -> None:
    """compile_in_background on an empty cache: its process leaves a group's kernels in
    Numba's disk cache, and a process of its own then loads every one of them from there
    (cache hits, no compiling), and finds none of them uncached."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    start = (
        "from oracle_radar.fusion import kernels\n"
        "assert kernels.uncached()\n"
        "assert kernels.compile_in_background(workers=1, groups=[0])\n"
        "assert not kernels.compile_in_background()  # begun already\n"
        "assert kernels._compiling[0].wait() == 0\n"
    )
    subprocess.run([sys.executable, "-c", start], env=env, check=True, timeout=300)
    check = (
        "from oracle_radar.fusion import kernels\n"
        "from numba.core.registry import CPUDispatcher\n"
        "kernels._warm_covariances()\n"
        "used = [f for f in kernels._kernels() if f.signatures]\n"
        "assert len(used) >= 8, len(used)\n"
        "missed = {f.py_func.__qualname__ for f in used if f.stats.cache_misses}\n"
        "assert not missed, missed\n"
        "assert all(f.stats.cache_hits for f in used)\n"
        "names = {f.py_func.__qualname__ for f in used}\n"
        "assert not names & set(kernels.uncached()), names & set(kernels.uncached())\n"
    )
    subprocess.run([sys.executable, "-c", check], env=env, check=True, timeout=300)


def test_warm_up_compiles_here_and_warns_where_a_compiling_process_failed() -> None:
    """A compiling process that fails leaves its kernels uncached: warm_up says so and
    compiles (here: loads) them itself, and every kernel works after it."""
    import subprocess
    import sys

    fusion_kernels._compiling.append(
        subprocess.Popen([sys.executable, "-c", "raise SystemExit(3)"])
    )
    with pytest.warns(RuntimeWarning, match="failed; compiling them here"):
        fusion_kernels._warm_up.__wrapped__()
    assert not fusion_kernels._compiling
    assert fusion_kernels.inv_sym(np.eye(4)[None])[0, 0, 0] == 1.0


def test_kernels_run_as_python_fuse_as_the_compiled_ones_and_are_kernels_again_after() -> None:
    """interpreted(): every module's name for a kernel is its Python function inside the
    block (nothing compiles, warm_up waits for nothing), the fused slots are the compiled
    run's, and after the block the names are the compiled kernels again."""
    from dataclasses import replace

    from numba.core.registry import CPUDispatcher

    from oracle_radar.bench.splits import variant
    from oracle_radar.calibration import align
    from oracle_radar.calibration.calibrator import median_frame_period
    from oracle_radar.fusion import FusionConfig, fuse_messages, slots_to_table
    from oracle_radar.sim.simulate import simulate

    sim = simulate(replace(variant("ghosts"), n_people=3, duration_s=6.0, seed=17))
    ref = sim.poses.relative_to("r1").poses
    msgs = [m for m in sim.messages if m.has_tracks]
    cfg = FusionConfig(slot_s=median_frame_period(msgs))
    compiled = slots_to_table(fuse_messages(msgs, ref, cfg)[0])
    with fusion_kernels.interpreted():
        assert not isinstance(linalg.inv_sym, CPUDispatcher)
        assert fusion_kernels.inv_sym is linalg.inv_sym  # the other modules' names too
        assert align.nearest_in_time is calibration_kernels.nearest_in_time
        fusion_kernels.warm_up()
        python = slots_to_table(fuse_messages(msgs, ref, cfg)[0])
    for f in (linalg.inv_sym, fusion_kernels.inv_sym, align.nearest_in_time):
        assert isinstance(f, CPUDispatcher)
    assert len(compiled) > 100
    np.testing.assert_array_equal(python.t, compiled.t)
    np.testing.assert_array_equal(python.ids, compiled.ids)
    np.testing.assert_array_equal(python.xy, compiled.xy)


def _bounce_images_reference(xy, age, feeds, radar_xy, pair_max, tol):
    """Pair-bounce images by the definition, track by track and pair by pair in NumPy."""
    out = np.zeros(len(xy), dtype=bool)
    for k in range(len(xy)):
        if feeds[k].sum() != 1:
            continue
        A = radar_xy[np.flatnonzero(feeds[k])[0]]
        r = np.flatnonzero(feeds[k])[0]
        y = xy[k] - A
        ry = np.linalg.norm(y)
        margin = np.arctan2(tol, ry)
        pair = [
            i
            for i in range(len(xy))
            if i != k
            and feeds[i, r]
            and age[i] > age[k]
            and np.linalg.norm(xy[i] - xy[k]) < pair_max + tol
            and np.linalg.norm(xy[i] - A) < ry + tol
        ]
        for i, j in itertools.combinations(pair, 2):
            d = np.linalg.norm(xy[i] - xy[j])
            ri, rj = np.linalg.norm(xy[i] - A), np.linalg.norm(xy[j] - A)
            if d >= pair_max or abs(ry - (ri + d + rj) / 2) > tol:
                continue
            # the directions of i and j as angles from y's (complex division)
            ai = np.angle(complex(*(xy[i] - A)) / complex(*y))
            aj = np.angle(complex(*(xy[j] - A)) / complex(*y))
            if min(ai, aj) - margin <= 0 <= max(ai, aj) + margin:
                out[k] = True
                break
    return out


def test_bounce_images_match_the_definition(rng) -> None:
    """Tracks placed where pairs of people bounce to their one radar, tracks jittered
    around such places, and random ones: the kernel finds what the definition does."""
    R = 3
    radar_xy = np.array([[0.0, 0.0], [7.0, 0.0], [3.5, 4.0]])
    xy, age, feeds = [], [], []
    for _ in range(30):
        r = rng.integers(R)
        A = radar_xy[r]
        a = rng.uniform(0.5, 6.5, 2) * [1, 0.6]
        b = a + rng.normal(0, 0.6, 2)
        d = np.linalg.norm(a - b)
        ra, rb = np.linalg.norm(a - A), np.linalg.norm(b - A)
        u = (a - A) / ra + (b - A) / rb
        g = A + (ra + d + rb) / 2 * u / np.linalg.norm(u) + rng.normal(0, 0.25, 2)
        f = np.zeros(R, dtype=bool)
        f[r] = True
        both = f | (rng.random(R) < 0.5)
        lone = f if rng.random() < 0.8 else f | (rng.random(R) < 0.7)
        xy += [a, b, g]
        age += [rng.integers(30, 60), rng.integers(30, 60), rng.integers(0, 40)]
        feeds += [both, both, lone]
    xy, age, feeds = np.array(xy), np.array(age, dtype=np.int64), np.array(feeds)
    args = (xy, age, feeds, radar_xy, 1.5, 0.4)
    got = report_kernels.bounce_images(*args)
    want = _bounce_images_reference(*args)
    assert 5 <= want.sum() < len(want) // 3  # images found, and most tracks rejected
    np.testing.assert_array_equal(got, want)
