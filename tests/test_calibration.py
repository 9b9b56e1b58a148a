"""Self-calibration: exact recovery, invariance, masking, network, failure on thin data."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from conftest import run_oracle
from oracle_radar.calibration import CalibrationConfig, CalibrationError, Calibrator, fit_rigid
from oracle_radar.calibration.align import align_times
from oracle_radar.calibration.candidates import candidates
from oracle_radar.calibration.pairwise import _select_paper
from oracle_radar.calibration.rigid import (
    bias_residuals,
    fit_rigid_with_range_bias,
    kabsch_sse,
    residuals,
)
from oracle_radar.calibration.scene import MIN_SEPARATION_M, SceneMatch
from oracle_radar.calibration.trajectories import Trajectory, extract_trajectories
from oracle_radar.io.poses import PoseSet
from oracle_radar.io.recording import RadarMessage
from oracle_radar.metrics.calibration import pose_errors
from oracle_radar.models.pose import Pose2D, rotation

RATE = 15.0


def _walk(rng, t, center=(3.5, 2.0), kind="lissajous", phase=0.0):
    """A smooth 2-D walk in the world frame."""
    cx, cy = center
    a = 2 * np.pi * t / 20 + phase
    return np.column_stack([cx + 2.0 * np.sin(a), cy + 1.2 * np.sin(2 * a + 0.3)])


#: The synthetic walks here have no near-surface range bias: the calibrator's prior on it
#: (0.08 m by default, for real and simulated trackers) is set to their truth.
NO_BIAS = {"range_bias_prior_m": 0.0}


def _trajs(
    poses: dict[str, Pose2D],
    walks: list[np.ndarray],
    t: np.ndarray,
    noise_m=0.0,
    rng=None,
    visible=None,
) -> dict[str, list[Trajectory]]:
    out = {}
    for name, pose in poses.items():
        inv = pose.inverse()
        lst = []
        for k, w in enumerate(walks):
            sel = np.ones(len(t), bool) if visible is None else visible(name, k, t)
            if sel.sum() < 20:
                continue
            xy = inv.apply_points(w[sel])
            v = np.gradient(w, t, axis=0)[sel] @ inv.R.T  # smooth, as a tracker's velocity
            if noise_m:
                xy = xy + rng.normal(0, noise_m, xy.shape)
            lst.append(Trajectory(name, k + 1, 0, t[sel], xy, v_mps=v))
        out[name] = lst
    return out


@settings(max_examples=25, deadline=None)
@given(st.floats(-5, 5), st.floats(-5, 5), st.floats(-3.1, 3.1), st.floats(-3.1, 3.1))
def test_exact_recovery_on_noiseless_trajectories(x, y, th, th1) -> None:
    """Property: noiseless trajectories of two people give the exact relative pose, for any
    rigid placement of two radars that do not stand on each other (oracle: the
    construction; tolerance 1e-6). Two radars closer than MIN_SEPARATION_M are refused
    (test_two_radars_at_one_place_are_refused)."""
    assume(np.hypot(x - 1.0, y + 2.0) >= MIN_SEPARATION_M)
    t = np.arange(0, 30, 1 / RATE)
    walks = [_walk(None, t), _walk(None, t, phase=2.0)]
    poses = {"a": Pose2D(1.0, -2.0, th1), "b": Pose2D(x, y, th)}
    cal = Calibrator(reference="a", config=CalibrationConfig(slot_s=1 / RATE)).fit(
        _trajs(poses, walks, t)
    )
    truth = poses["a"].inverse().compose(poses["b"])
    est = cal.poses_.poses["b"]
    assert est.x_m == pytest.approx(truth.x_m, abs=1e-6)
    assert est.y_m == pytest.approx(truth.y_m, abs=1e-6)
    assert np.cos(est.theta_rad - truth.theta_rad) == pytest.approx(1.0, abs=1e-12)


def test_two_radars_at_one_place_are_refused() -> None:
    """Two boards cannot stand on each other: noiseless trajectories that two radars at one
    place see alike place the second nowhere, and say why (not at the first's place)."""
    t = np.arange(0, 30, 1 / RATE)
    walks = [_walk(None, t), _walk(None, t, phase=2.0)]
    poses = {"a": Pose2D(1.0, -2.0, 0.3), "b": Pose2D(1.1, -2.0, 0.3)}
    cal = Calibrator(reference="a", config=CalibrationConfig(slot_s=1 / RATE)).fit(
        _trajs(poses, walks, t)
    )
    assert "b" not in cal.poses_.poses
    assert f"within {MIN_SEPARATION_M:g} m of the other radar" in cal.unreachable_["b"]


def test_invariant_to_a_global_rigid_motion() -> None:
    """Property: moving the whole scene (radars and people) rigidly leaves the relative poses
    unchanged (same noise realisation)."""
    rng = np.random.default_rng(7)
    t = np.arange(0, 40, 1 / RATE)
    walks = [_walk(rng, t), _walk(rng, t, phase=1.5), _walk(rng, t, phase=3.5)]
    poses = {
        "a": Pose2D(0.1, 2.0, -np.pi / 2),
        "b": Pose2D(3.5, 0.1, 0.0),
        "c": Pose2D(6.9, 2.0, np.pi / 2),
    }
    noise = rng.normal(0, 0.05, (3, 3, len(t), 2))

    def run(g: Pose2D):
        ps = {k: g.compose(p) for k, p in poses.items()}
        ws = [g.apply_points(w) for w in walks]
        tr = _trajs(ps, ws, t)
        for i, name in enumerate(tr):
            tr[name] = [
                Trajectory(x.radar, x.track_id, 0, x.t_s, x.xy_m + noise[i, k])
                for k, x in enumerate(tr[name])
            ]
        return Calibrator(reference="a", config=CalibrationConfig(slot_s=1 / RATE)).fit(tr)

    r1, r2 = run(Pose2D()), run(Pose2D(12.0, -7.0, 2.2))
    for name in ("b", "c"):
        p, q = r1.poses_.poses[name], r2.poses_.poses[name]
        assert (p.x_m, p.y_m) == pytest.approx((q.x_m, q.y_m), abs=1e-6)
        assert p.theta_rad == pytest.approx(q.theta_rad, abs=1e-8)
    err = pose_errors(r1.poses_, PoseSet(poses))
    assert err["b"]["position_m"] < 0.05 and err["c"]["orientation_deg"] < 1.0


def test_kabsch_against_scipy_orthogonal_procrustes(rng) -> None:
    """Oracle: SciPy's orthogonal Procrustes on centred points gives the same rotation, and
    a reflected point set still yields a proper rotation (det = +1)."""
    from scipy.linalg import orthogonal_procrustes

    p = rng.normal(size=(50, 2))
    R0 = rotation(0.9)
    q = p @ R0.T + [1.0, -2.0] + rng.normal(0, 0.01, (50, 2))
    R, _t = fit_rigid(p, q)
    Rs, _ = orthogonal_procrustes(p - p.mean(0), q - q.mean(0))
    np.testing.assert_allclose(R, Rs.T, atol=1e-9)
    R_ref, _ = fit_rigid(p, p * [-1, 1])  # a mirror image: best proper rotation only
    assert np.linalg.det(R_ref) == pytest.approx(1.0)


def test_range_bias_is_recovered(rng) -> None:
    """Two radars facing each other see a person's near surface: both centroids are short by
    b along their lines of sight; the joint fit recovers b and the pose."""
    t = np.arange(0, 40, 1 / RATE)
    w = _walk(rng, t)
    A, B = Pose2D(0.0, 2.0, -np.pi / 2), Pose2D(7.0, 2.0, np.pi / 2)
    b_true = 0.07
    pa = A.inverse().apply_points(w)
    pb = B.inverse().apply_points(w)
    pa = pa - b_true * pa / np.linalg.norm(pa, axis=1, keepdims=True)
    pb = pb - b_true * pb / np.linalg.norm(pb, axis=1, keepdims=True)
    _R, tt, b = fit_rigid_with_range_bias(pb, pa)
    rel = A.inverse().compose(B)
    assert b == pytest.approx(b_true, abs=1e-6)
    np.testing.assert_allclose(tt, rel.t, atol=1e-6)
    _R0, t0 = fit_rigid(pb, pa)  # without the bias term the translation is off by ~2b
    assert np.linalg.norm(t0 - rel.t) > 0.1


def test_range_bias_fit_never_leaves_a_better_kabsch_fit(rng) -> None:
    """A 4 s straight walk seen by two facing radars, noisy, no true bias: the joint fit must
    not end worse than the Kabsch fit it starts from. (An undamped Gauss-Newton step with b
    clipped at 0 after the joint solve turned the 0.15 m RMS Kabsch fit of this case into a
    0.79 m one, 1.5 m and 13 deg off, and flipped radars of the simulator's vs-in-line walks
    by a half turn.)"""
    t = np.arange(0, 4, 1 / RATE)
    w = np.c_[1.0 + 0.9 * t, np.full(len(t), 1.9)]
    A, B = Pose2D(0.0, 0.0, np.pi / 2), Pose2D(0.0, 3.9, -np.pi / 2)
    pa = A.inverse().apply_points(w) + rng.normal(0, 0.08, (len(t), 2))
    pb = B.inverse().apply_points(w) + rng.normal(0, 0.08, (len(t), 2))
    weights = rng.uniform(3, 75, len(t))
    R0, t0 = fit_rigid(pb, pa, weights)
    R, tt, b = fit_rigid_with_range_bias(pb, pa, weights)
    res0 = weights @ residuals(pb, pa, R0, t0) ** 2
    res = weights @ bias_residuals(pb, pa, R, tt, b) ** 2
    assert res <= res0 * (1 + 1e-9)
    rel = A.inverse().compose(B)
    assert np.linalg.norm(tt - rel.t) < 0.3
    dth = np.arctan2(R[1, 0], R[0, 0]) - rel.theta_rad
    assert abs(np.degrees(np.arctan2(np.sin(dth), np.cos(dth)))) < 5.0


@pytest.mark.parametrize("prior", [None, 0.08])
def test_range_bias_fit_is_the_minimum_scipy_finds(rng, prior) -> None:
    """The closed-form profile fit against a generic optimiser on the joint problem: SciPy's
    bounded L-BFGS-B over (theta, t, b) from many starts (and the prior's term added by
    hand) never finds a lower cost than the profile fit's answer, and agrees with it."""
    from scipy.optimize import minimize

    n = 150
    p = rng.uniform(0.5, 6.0, (n, 2))
    b_true, th0 = 0.06, 2.3
    R0 = rotation(th0)
    q = (p + b_true * p / np.linalg.norm(p, axis=1, keepdims=True)) @ R0.T + [1.0, 2.0]
    q = q - b_true * q / np.linalg.norm(q, axis=1, keepdims=True) + rng.normal(0, 0.05, (n, 2))
    w = rng.uniform(1.0, 10.0, n)
    kw = {} if prior is None else {"prior_m": prior, "prior_std_m": 0.02}
    R, t, b = fit_rigid_with_range_bias(p, q, w, **kw)
    data = float(w @ bias_residuals(p, q, R, t, b) ** 2)
    lam = 0.0
    if prior is not None:  # the documented weight: data-only residual variance / std^2
        R1, t1, b1 = fit_rigid_with_range_bias(p, q, w)
        lam = float(w @ bias_residuals(p, q, R1, t1, b1) ** 2) / (2 * n - 4) / 0.02**2

    def cost(x):
        r = bias_residuals(p, q, rotation(x[0]), x[1:3], x[3])
        return float(w @ r**2) + lam * (x[3] - (prior or 0.0)) ** 2

    ours = data + lam * (b - (prior or 0.0)) ** 2
    best = min(
        (
            minimize(
                cost,
                [th0 + dth, 1.0, 2.0, b0],
                method="L-BFGS-B",
                bounds=[(None, None), (None, None), (None, None), (0.0, 0.3)],
            )
            for dth in (-0.2, 0.0, 0.2)
            for b0 in (0.0, 0.15, 0.3)
        ),
        key=lambda r: r.fun,
    )
    assert ours <= best.fun * (1 + 1e-7)
    assert b == pytest.approx(best.x[3], abs=1e-4)
    np.testing.assert_allclose(t, best.x[1:3], atol=1e-4)


def test_kabsch_sse_is_the_fit_residual(rng) -> None:
    """The closed-form residual of the best rigid fit, batched, against the SVD fit."""
    q = rng.uniform(0, 5, (40, 2))
    w = rng.uniform(0.5, 2.0, 40)
    ps = np.stack(
        [q @ rotation(a).T + rng.normal(0, s, (40, 2)) for a, s in ((0.3, 0.1), (-2.0, 0.5))]
    )
    got = kabsch_sse(ps, q, w)
    for k, p in enumerate(ps):
        R, t = fit_rigid(p, q, w)
        assert got[k] == pytest.approx(float(w @ residuals(p, q, R, t) ** 2), rel=1e-9)


def test_time_alignment_pairs_nearest_within_tolerance() -> None:
    t_ref = np.arange(0, 2, 0.1)
    t_oth = np.arange(0.03, 1.5, 0.1)
    kr, ko, tau = align_times(t_ref, t_oth, 0.05)
    assert len(kr) == len(t_oth)
    assert np.all(np.abs(t_ref[kr] - t_oth[ko]) <= 0.05)
    assert tau == pytest.approx(0.03)
    kr, ko, tau = align_times(t_ref, t_oth, 0.05, shift_s=0.03)
    assert tau == pytest.approx(0.0, abs=1e-12)


def _trajectories_by_track(messages, max_gap_s=0.5, min_points=15, min_duration_s=2.0):
    """Trajectory pieces the plain way: one list per (radar, track), sorted, cut at gaps."""
    acc = {}
    for m in messages:
        if m.has_tracks:
            var = 0.5 * (m.covs[:, 0, 0] + m.covs[:, 1, 1])
            for k, tid in enumerate(m.track_ids.tolist()):
                acc.setdefault((m.radar, tid), []).append((m.t, m.states[k], var[k]))
    out = {}
    for (radar, tid), rows in acc.items():
        rows.sort(key=lambda row: row[0])
        t = np.array([row[0] for row in rows])
        keep = np.r_[True, np.diff(t) > 0]
        sts = np.array([row[1] for row in rows])[keep]
        var, t = np.array([row[2] for row in rows])[keep], t[keep]
        cuts = np.flatnonzero(np.diff(t) > max_gap_s) + 1
        for piece, (a, b) in enumerate(zip(np.r_[0, cuts], np.r_[cuts, len(t)], strict=True)):
            if b - a >= min_points and t[b - 1] - t[a] >= min_duration_s:
                if np.ptp(sts[a:b, :2], axis=0).max() >= 0.3:
                    out.setdefault(radar, []).append((tid, piece, t[a:b], sts[a:b], var[a:b]))
    for v in out.values():
        v.sort(key=lambda x: (x[2][0], x[0]))
    return out


def test_trajectories_are_each_tracks_samples_sorted_and_cut_at_gaps(rng) -> None:
    # two radars interleaved; ids reused across radars; a track with a gap, duplicate
    # frames and messages out of order; one track too short to keep
    msgs = []
    for radar, ids in (("b", (7, 3)), ("a", (3, 5, 9))):
        for k in range(120):
            t = 0.1 * k + (0.03 if radar == "b" else 0.0)
            live = [i for i in ids if not (i == 5 and 40 <= k < 50) and not (i == 9 and k > 10)]
            sts = rng.normal(size=(len(live), 4)) + np.array([[k * 0.05, 1.0, 0, 0]])
            cov = np.tile(np.eye(4), (len(live), 1, 1)) * rng.uniform(0.01, 0.1, (len(live), 1, 1))
            msgs.append(RadarMessage.with_tracks(radar, t, live, sts, cov))
    msgs += msgs[200:203]  # duplicates of earlier frames
    msgs[100], msgs[101] = msgs[101], msgs[100]
    got = extract_trajectories(msgs)
    want = _trajectories_by_track(msgs)
    assert list(got) == ["b", "a"] and sorted(got) == sorted(want)
    for radar, pieces in want.items():
        assert [(tr.track_id, tr.piece) for tr in got[radar]] == [(p[0], p[1]) for p in pieces]
        for tr, (_, _, t, sts, var) in zip(got[radar], pieces, strict=True):
            np.testing.assert_array_equal(tr.t_s, t)
            np.testing.assert_array_equal(tr.xy_m, sts[:, :2])
            np.testing.assert_array_equal(tr.velocity(), sts[:, 2:4])
            np.testing.assert_array_equal(tr.variance(), var)
    assert [tr.piece for tr in got["a"] if tr.track_id == 5] == [0, 1]  # cut at its gap


def _planted_case(rng):
    """Radars a and b share two walkers; each also sees a third walker the other does not,
    of a similar shape (the paper's Fig. 9 situation: similar trajectories), so the Hungarian
    step pairs those two: a wrong association that fits well on its own (RMS ~0.1 m) but
    not with the same transform as the right pairs."""
    t = np.arange(0, 30, 1 / RATE)
    w1, w2 = _walk(rng, t), _walk(rng, t, phase=2.0)
    w3 = _walk(rng, t, phase=4.0)
    c = np.array([3.5, 2.0])
    w4 = c + (w3 - c) * 0.9 @ rotation(0.15).T + [0.4, 0.3]  # like w3, not w3
    poses = {"a": Pose2D(0.0, 0.0, -np.pi / 2), "b": Pose2D(7.0, 4.0, np.pi / 2)}

    def visible(name, k, tt):
        shown = {"a": {0, 1, 2}, "b": {0, 1, 3}}[name]
        return np.full(len(tt), k in shown)

    return _trajs(poses, [w1, w2, w3, w4], t, 0.03, rng, visible), poses


def test_masking_repairs_a_planted_wrong_association(rng) -> None:
    trajs, poses = _planted_case(rng)
    truth = poses["a"].inverse().compose(poses["b"])
    cfg_old = CalibrationConfig(method="paper", masking=False, slot_s=1 / RATE)
    cfg_new = CalibrationConfig(method="paper", masking=True, slot_s=1 / RATE)
    cands = candidates(trajs["a"], trajs["b"], 1 / RATE, 3.0)
    old = _select_paper(cands, trajs["a"], trajs["b"], cfg_old, 1 / RATE)
    new = _select_paper(cands, trajs["a"], trajs["b"], cfg_new, 1 / RATE)
    wrong = [
        (trajs["a"][c.i].track_id, trajs["b"][c.j].track_id)
        for c in old
        if trajs["a"][c.i].track_id != trajs["b"][c.j].track_id
    ]
    assert wrong == [(3, 4)]  # the planted pair is accepted by the old method
    assert all(trajs["a"][c.i].track_id == trajs["b"][c.j].track_id for c in new)

    def err(cfg):
        cal = Calibrator(reference="a", config=cfg).fit(trajs)
        p = cal.poses_.poses["b"]
        return np.hypot(p.x_m - truth.x_m, p.y_m - truth.y_m)

    assert err(cfg_old) > 0.1
    assert err(cfg_new) < 0.02
    assert err(CalibrationConfig(slot_s=1 / RATE, **NO_BIAS)) < 0.05  # consensus as well


def test_network_places_a_radar_that_never_sees_the_reference_people(rng) -> None:
    """A chain r1 - r2 - r3: r1 and r3 share nobody; r3 is placed through r2, and the
    joint solve is consistent."""
    t = np.arange(0, 40, 1 / RATE)
    left = _walk(rng, t, center=(3.0, 2.0))
    right = _walk(rng, t, center=(9.0, 2.0), phase=1.0)
    poses = {
        "r1": Pose2D(0.0, 2.0, -np.pi / 2),
        "r2": Pose2D(6.0, 0.0, 0.0),
        "r3": Pose2D(12.0, 2.0, np.pi / 2),
    }

    def visible(name, k, tt):
        sees = {"r1": {0}, "r2": {0, 1}, "r3": {1}}[name]
        return np.full(len(tt), k in sees)

    trajs = _trajs(poses, [left, right], t, 0.03, rng, visible)
    cfg = CalibrationConfig(slot_s=1 / RATE, **NO_BIAS)
    cal = Calibrator(reference="r1", config=cfg).fit(trajs)
    assert not cal.unreachable_
    assert "via" in cal.poses_.info["r3"]
    err = pose_errors(cal.poses_, PoseSet(poses))
    assert err["r3"]["position_m"] < 0.1 and err["r3"]["orientation_deg"] < 1.0
    # without the network (pairs with the reference only) r3 cannot be placed
    cal2 = Calibrator(
        reference="r1", config=CalibrationConfig(slot_s=1 / RATE), all_pairs=False
    ).fit(trajs)
    assert "r3" in cal2.unreachable_


def test_a_half_turn_symmetric_walk_is_resolved_by_where_radars_can_stand(rng) -> None:
    """Two people walk point-symmetrically about the room's centre in front of two radars
    facing each other: the true pose and the half turn about the centre explain both radars'
    trajectories equally well, and the half turn puts radar b at a's place. Two radars
    cannot stand at one place, so the true pose is the answer (within 0.05 m); without
    that rule it would be a coin toss between the two."""
    t = np.arange(0, 40, 1 / RATE)
    c = np.array([3.5, 2.0])
    f = np.column_stack([1.8 * np.sin(2 * np.pi * t / 17), 0.9 * np.sin(2 * np.pi * t / 11 + 0.4)])
    walks = [c + f, c - f]
    poses = {"a": Pose2D(0.0, 2.0, -np.pi / 2), "b": Pose2D(7.0, 2.0, np.pi / 2)}
    cfg = CalibrationConfig(slot_s=1 / RATE, **NO_BIAS)
    cal = Calibrator(reference="a", config=cfg).fit(_trajs(poses, walks, t, 0.03, rng))
    err = pose_errors(cal.poses_, PoseSet(poses))
    assert err["b"]["position_m"] < 0.05


def test_radars_facing_each_other_across_a_symmetric_walk_are_refused_not_stacked(
    monkeypatch,
) -> None:
    """Two people walk back and forth on one line in opposite directions at one pace
    between two radars facing each other along it: each radar sees mostly the person
    nearer to it, so the only pose the tracks support puts the far radar on top of the
    reference, facing the same way (the half turn of the true pose: the scene is
    symmetric). Two radars cannot stand at one place: the radar is refused, saying why,
    instead of being placed 6.9 m off with a std of centimetres."""
    import oracle_radar.sim.simulate as simmod
    from oracle_radar.sim.people import PeopleMotion, _walk_polyline
    from oracle_radar.sim.scenario import _site

    def symmetric(kind, n, duration_s, room=None, rng=None, dt_s=0.01):
        t = np.arange(0.0, duration_s + 1.0 + dt_s / 2, dt_s)
        line = np.array([[1.0, 2.0], [6.0, 2.0]])
        xy = np.stack([_walk_polyline(line, 1.0, t), _walk_polyline(line[::-1], 1.0, t)])
        xy[0, :, 1] -= 0.2  # 0.4 m apart as they pass
        xy[1, :, 1] += 0.2
        return PeopleMotion(t, xy, np.gradient(xy, dt_s, axis=1))

    monkeypatch.setattr(simmod, "make_motion", symmetric)
    sites = (_site("r1", 0.05, 2.0, 1, 0), _site("r2", 6.95, 2.0, -1, 0))
    sim = simmod.simulate(simmod.Scenario(n_people=2, sites=sites, seed=3, duration_s=30))
    cal = Calibrator(reference="r1").fit(sim.messages)
    assert "r2" not in cal.poses_.poses
    assert "at one place" in cal.unreachable_["r2"]


@pytest.mark.parametrize("case", ["short", "disjoint", "straight"])
def test_insufficient_data_is_reported_not_guessed(rng, case) -> None:
    poses = {"a": Pose2D(0.0, 0.0, -np.pi / 2), "b": Pose2D(7.0, 4.0, np.pi / 2)}
    if case == "short":
        t = np.arange(0, 3.5, 1 / RATE)
        walks = [_walk(rng, t)]
        trajs = _trajs(poses, walks, t, 0.03, rng)
    elif case == "disjoint":
        t = np.arange(0, 40, 1 / RATE)
        trajs = _trajs(
            poses,
            [_walk(rng, t)],
            t,
            0.03,
            rng,
            visible=lambda n, k, tt: (tt < 18) if n == "a" else (tt > 22),
        )
    else:  # one straight walk, one direction, constant speed
        t = np.arange(0, 6, 1 / RATE)
        walks = [np.column_stack([1.0 + 0.9 * t, np.full_like(t, 2.0)])]
        trajs = _trajs(poses, walks, t, 0.03, rng)
    cal = Calibrator(reference="a", config=CalibrationConfig(slot_s=1 / RATE)).fit(trajs)
    assert "b" not in cal.poses_.poses
    reason = cal.unreachable_["b"]
    expected = {"short": "overlap", "disjoint": "overlaps in time", "straight": "do not constrain"}[
        case
    ]
    assert expected in reason


def test_calibrator_errors_on_unknown_reference() -> None:
    with pytest.raises(CalibrationError, match="reference radar 'zz'"):
        Calibrator(reference="zz").fit({"a": [], "b": []})


def test_simulated_lab_calibrates_and_reports_quality() -> None:
    """End to end on the simulator (free walk, 3 people): every radar placed within 0.25 m
    and 2 deg, with standard deviations and pair counts reported."""
    from oracle_radar.sim.simulate import Scenario, simulate

    sim = simulate(Scenario(setup=1, trajectory="free", n_people=3, seed=2))
    cal = Calibrator().fit(sim.messages)
    err = pose_errors(cal.poses_, sim.poses)
    for name in ("r2", "r3", "r4"):
        assert err[name]["position_m"] < 0.25 and err[name]["orientation_deg"] < 2.0
        info = cal.poses_.info[name]
        assert info["trajectory_pairs"] >= 1 and info["std_x_m"] > 0
        assert "clock_offset_s" in info


def test_a_mirrored_radar_is_reported_not_silently_misplaced() -> None:
    """A radar whose x axis points the other way (its tracks mirror images) is placed far
    off with a fit as tight as the others' (so nothing else shows it), and the mirror
    check names it; with no radar mirrored it names none. (Oracle: the simulator's poses.)"""
    from oracle_radar.bench.mirror import x_flipped
    from oracle_radar.sim.simulate import Scenario, simulate

    sim = simulate(Scenario(setup=1, trajectory="free", n_people=3, duration_s=30.0, seed=2))
    assert Calibrator(check_mirror=True).fit(sim.messages).mirrored_ == {}
    cal = Calibrator(check_mirror=True).fit(x_flipped(sim.messages, "r3"))
    assert set(cal.mirrored_) == {"r3"}
    as_is, flipped = cal.mirrored_["r3"]
    assert flipped >= 2 * as_is and flipped >= 100
    if "r3" in cal.poses_.poses:  # placed anyway: wrong, and only the check says so
        err = pose_errors(cal.poses_, sim.poses)["r3"]
        assert err["position_m"] > 0.5 or err["orientation_deg"] > 5.0


def _parallel_walk_without_finer_clustering(n_people: int, seed: int):
    """A setup-1 *parallel* walk whose radars' tracker runs without the finer clustering
    (``refine_eps_m=None``), as when the tests below were written: their patterns are in
    those tracks."""
    from oracle_radar.sensor.tracker import TrackerConfig
    from oracle_radar.sim.simulate import Scenario, simulate

    return simulate(
        Scenario(
            setup=1,
            trajectory="parallel",
            n_people=n_people,
            seed=seed,
            tracker=TrackerConfig(refine_eps_m=None),
        )
    )


#: The walks of the two tests below are people abreast, where the look-alike check makes
#: edges ambiguous (a shift by one lane pairs about half their samples); they test what
#: the consensus and the network make of the runner-ups, so the check is off.
NO_LOOKALIKE = CalibrationConfig(max_lookalike=None)


def test_a_runner_up_that_refits_to_the_best_pose_is_no_ambiguity() -> None:
    """Two people abreast on parallel lines, setup 1 (the benchmark's 2-person parallel
    sequence of seed 1121). For r1-r4 the consensus finds a runner-up transform scoring 0.97
    of the best, but refitted on its own inliers it lands within 0.3 m and 5 deg of the best:
    the same answer from other samples, not a second explanation of the walk. Counted as an
    ambiguity it left r4, and r3 behind it, not placed (only r1 and r2 fused). The
    radars' tracker runs without the finer clustering, as when this was found: the
    pattern is in those tracks (with it, r1-r4 has no runner-up at all)."""
    from oracle_radar.calibration.pairwise import _indistinct

    sim = _parallel_walk_without_finer_clustering(2, 1121)
    cal = Calibrator(reference="r1", config=NO_LOOKALIKE).fit(sim.messages)
    assert not cal.unreachable_
    r14 = next(p for p in cal.pairs_ if {p.reference, p.other} == {"r1", "r4"})
    assert r14.alternatives and all(_indistinct(a, r14) for a in r14.alternatives)
    assert r14.info["ambiguity"] < CalibrationConfig().max_ambiguity
    err = pose_errors(cal.poses_, sim.poses)
    for name in ("r2", "r3", "r4"):
        assert err[name]["position_m"] < 0.5 and err[name]["orientation_deg"] < 8.0


def test_runner_ups_the_cycle_check_cannot_tell_from_the_best_are_no_ambiguity() -> None:
    """Three people abreast, setup 1, seed 3131: every pair of the walk is 2-3 deg off, so
    r1-r2 and r1-r3 are dropped as inconsistent with the other radars' cycle, and r1-r4 is
    r1's only link. Its runner-ups lie 0.15 m / 5.3 deg and 0.4 m / 9 deg from its best,
    closer than the network's cycle check can tell poses apart (its gate with 0.15 m and
    3 deg for systematic errors), so no cycle could confirm one over the other: refusing
    them as an ambiguity left every radar but the reference not placed. The radars'
    tracker runs without the finer clustering, as when this was found."""
    from oracle_radar.calibration.pairwise import _indistinct

    sim = _parallel_walk_without_finer_clustering(3, 3131)
    cal = Calibrator(reference="r1", config=NO_LOOKALIKE).fit(sim.messages)
    assert not cal.unreachable_
    r14 = next(p for p in cal.pairs_ if {p.reference, p.other} == {"r1", "r4"})
    assert len(r14.alternatives) == 2 and all(_indistinct(a, r14) for a in r14.alternatives)
    err = pose_errors(cal.poses_, sim.poses)
    for name in ("r2", "r3", "r4"):
        assert err[name]["position_m"] < 0.4 and err[name]["orientation_deg"] < 9.0


def test_indistinct_poses_are_those_the_cycle_check_cannot_tell_apart() -> None:
    """Oracle: the chi-square of the pose difference on both covariances plus the floor,
    against the 3-dof gate, recomputed by hand; a shift by one person (1.1 m) is distinct,
    a half turn too, a few centimetres and a degree are not."""
    from oracle_radar.calibration.network import EDGE_GATE, GROUP_FLOOR
    from oracle_radar.calibration.pairwise import PairResult, _indistinct

    cov = np.diag([0.02**2, 0.02**2, np.radians(0.6) ** 2])
    best = PairResult("a", "b", "ok", pose=Pose2D(1.0, 2.0, 0.3), cov=cov)

    def other(dx, dy, dth):
        return PairResult("a", "b", "ok", pose=Pose2D(1.0 + dx, 2.0 + dy, 0.3 + dth), cov=cov)

    assert _indistinct(other(0.05, 0.0, np.radians(1.0)), best)
    assert not _indistinct(other(1.1, 0.0, 0.0), best)
    assert not _indistinct(other(0.0, 0.0, np.pi), best)
    # by hand, near the gate on both sides (the position covariances are isotropic, so the
    # frame the difference is taken in does not matter)
    for dx, dy, deg in ((0.45, -0.25, 5.0), (0.5, -0.3, 6.0)):
        r = np.array([dx, dy, np.radians(deg)])
        chi2 = r @ np.linalg.solve(2 * cov + GROUP_FLOOR, r)
        assert abs(chi2 - EDGE_GATE) < 3.0
        assert _indistinct(other(dx, dy, np.radians(deg)), best) == (chi2 <= EDGE_GATE)


def test_cli_calibrates_real_bristol_data(shared_data, tmp_path) -> None:
    """Real radars (no ground truth): 'side' lands within 0.3 m and 8 deg of the authors'
    hand-configured pose, which is itself only approximate."""
    out = tmp_path / "poses.json"
    p = run_oracle(
        "calibrate",
        str(shared_data / "bristol" / "two-people-Jun-05-16-07-02.jsonl.gz"),
        "-o",
        str(out),
        "--reference",
        "ori",
    )
    assert p.returncode == 0, p.stderr
    got = json.loads(out.read_text())
    conf = json.loads((shared_data / "bristol" / "poses-configured.json").read_text())
    s, c = got["radars"]["side"], conf["radars"]["side"]
    assert np.hypot(s["x"] - c["x"], s["y"] - c["y"]) < 0.3
    assert abs(s["theta_deg"] - c["theta_deg"]) < 8
    assert got["reference"] == "ori" and got["radars"]["ori"]["x"] == 0.0
    # two people walking freely: the look-alike check changes nothing here
    off = tmp_path / "off.json"
    args = (str(shared_data / "bristol" / "two-people-Jun-05-16-07-02.jsonl.gz"), "-o", str(off))
    p = run_oracle("calibrate", *args, "--reference", "ori", "--no-lookalike-check")
    assert p.returncode == 0, p.stderr
    assert json.loads(off.read_text())["radars"] == got["radars"]


BRISTOL_FILES = (
    "two-people-Apr-13-18-40-14",
    "two-people-Jun-05-16-07-02",
    "one-person-fall-Jun-10-15-48-31",
    "one-person-fall-Jun-09-14-04-03",
)


def test_cli_calibrates_every_bristol_file_once_static_clutter_is_dropped(
    shared_data, tmp_path
) -> None:
    """'side' and 'top' report walls and furniture every frame (their radars were run
    without static-clutter removal). With the zero-doppler bin dropped before tracking (the
    default for such radars, and the note says so), both are placed from each of the four
    recordings (with their zero-doppler points kept, from two of the four),
    and the four placements agree: 'side' within 0.15 m and 4 deg, 'top' within 0.25 m and
    10 deg (a ceiling radar's floor projection is the weaker view). The clouds are 10
    stacked frames, so the tracker does not cluster them finer (with it, a walk drawn out
    over the stack is cut in two, and 'top' was refused in one-person-fall-Jun-09)."""
    got = {}
    for name in BRISTOL_FILES:
        out = tmp_path / f"{name}.json"
        p = run_oracle(
            "calibrate",
            str(shared_data / "bristol" / f"{name}.jsonl.gz"),
            "-o",
            str(out),
            "--reference",
            "ori",
        )
        assert p.returncode == 0, p.stderr
        assert "not calibrated" not in p.stderr
        dropped = [n for n in p.stderr.splitlines() if "zero-doppler bin is dropped" in n]
        assert len(dropped) == 3, p.stderr  # ori too has a fifth or more at zero doppler
        assert "stacked into each" in p.stderr  # the tracker's note: not clustered finer
        got[name] = json.loads(out.read_text())["radars"]
    for radar, max_m, max_deg in (("side", 0.15, 4.0), ("top", 0.25, 10.0)):
        xy = np.array([[g[radar]["x"], g[radar]["y"]] for g in got.values()])
        th = np.array([g[radar]["theta_deg"] for g in got.values()])
        assert np.ptp(xy, axis=0).max() <= max_m, (radar, xy)
        assert np.ptp(th) <= max_deg, (radar, th)


def _edge(a, b, Z, overlap_s=20.0, rms_m=0.08, std=(0.03, 0.03, 0.005), alternatives=()):
    from oracle_radar.calibration.pairwise import PairResult

    return PairResult(
        a,
        b,
        "ok",
        pose=Z,
        cov=np.diag(np.square(std)),
        overlap_s=overlap_s,
        rms_m=rms_m,
        n_points=int(overlap_s * 15),
        alternatives=tuple(alternatives),
    )


def test_network_trusts_the_stronger_cycle_over_two_agreeing_wrong_edges() -> None:
    """r2's edges with r1 and r4 are both shifted by one person along a file of walkers (so
    they agree with each other); its edge with r3 is right and stronger, and closes
    consistent cycles with r1 and r4. The network must place r2 by the right edge, and
    take r2-r4's runner-up pose (the right one) instead of dropping it."""
    from oracle_radar.calibration.network import solve_network

    X = {
        "r1": Pose2D(),
        "r2": Pose2D(3.4, 5.9, 2.1),
        "r3": Pose2D(0.1, 7.8, np.pi),
        "r4": Pose2D(-3.3, 1.9, -1.04),
    }

    def rel(a, b, shift=(0.0, 0.0)):
        Xb = X[b] if b != "r2" else Pose2D(X[b].x_m + shift[0], X[b].y_m + shift[1], X[b].theta_rad)
        Xa = X[a] if a != "r2" else Pose2D(X[a].x_m + shift[0], X[a].y_m + shift[1], X[a].theta_rad)
        return Xa.inverse().compose(Xb)

    wrong = (0.7, 1.05)
    right_24 = _edge("r2", "r4", rel("r2", "r4"), overlap_s=8.0)
    edges = [
        _edge("r1", "r3", rel("r1", "r3"), overlap_s=50.0),
        _edge("r1", "r4", rel("r1", "r4"), overlap_s=45.0),
        _edge("r3", "r4", rel("r3", "r4"), overlap_s=45.0),
        _edge("r3", "r2", rel("r3", "r2"), overlap_s=60.0),
        _edge("r1", "r2", rel("r1", "r2", wrong), overlap_s=35.0),
        _edge("r2", "r4", rel("r2", "r4", wrong), overlap_s=33.0, alternatives=[right_24]),
    ]
    poses, _covs, unreachable, dropped, used = solve_network(["r1", "r2", "r3", "r4"], "r1", edges)
    assert not unreachable
    for r, p in X.items():
        assert np.hypot(poses[r].x_m - p.x_m, poses[r].y_m - p.y_m) < 0.02, r
    assert [(d.reference, d.other) for d in dropped] == [("r1", "r2")]
    assert any(u is right_24 for u in used)


def test_a_strong_wrong_edge_that_joins_two_groups_is_outvoted_by_the_cycles() -> None:
    """Sequence 7231 of ``oracle bench calibration --first-seed 7`` (setup 2, three people
    walking in parallel): r1-r2 paired the wrong people (0.46 m, 7 deg off, and its
    runner-ups are wrong too) and is the third strongest edge. Taken first, it joins
    {r1, r4} to {r2, r3} and the three right edges after it (r2-r4, r3-r4, r1-r3) all
    disagree with it and are rejected: r2 and r3 would be placed 0.46-0.56 m off. Drawn
    again with r1-r2 held back to the cycle checks, five edges agree, far more support than
    the three of the first draw: every radar is placed right and r1-r2 is the one dropped."""
    from oracle_radar.calibration.network import solve_network

    X = {
        "r1": Pose2D(),
        "r2": Pose2D(3.37, 5.90, 2.10),
        "r3": Pose2D(0.07, 7.79, -np.pi),
        "r4": Pose2D(-3.30, 1.89, -1.04),
    }

    def rel(a, b):
        return X[a].inverse().compose(X[b])

    def wrong(dx, dy, dth):  # r2 where the wrong pairing puts it, in r1's frame
        return _edge("r1", "r2", Pose2D(3.37 + dx, 5.90 + dy, 2.10 + dth), overlap_s=341 * 0.08)

    r12 = _edge(
        "r1",
        "r2",
        Pose2D(3.04, 6.23, 2.23),
        overlap_s=452 * 0.08,
        alternatives=[wrong(0.28, -0.42, -0.10), wrong(-0.50, 0.50, 0.18)],
    )
    edges = [
        _edge("r3", "r2", rel("r3", "r2"), overlap_s=511 * 0.08),
        _edge("r1", "r4", rel("r1", "r4"), overlap_s=492 * 0.08),
        r12,
        _edge("r2", "r4", rel("r2", "r4"), overlap_s=382 * 0.08),
        _edge("r3", "r4", rel("r3", "r4"), overlap_s=357 * 0.08),
        _edge("r1", "r3", rel("r1", "r3"), overlap_s=336 * 0.08),
    ]
    poses, _covs, unreachable, dropped, used = solve_network(list(X), "r1", edges)
    assert not unreachable
    for r, p in X.items():
        assert np.hypot(poses[r].x_m - p.x_m, poses[r].y_m - p.y_m) < 0.02, r
    assert dropped == [r12] and not any(u is r12 for u in used)
    assert len(used) == 5


def test_ambiguous_edges_are_taken_in_order_of_support_like_the_others() -> None:
    """Two people in file (sequence 3120 of ``oracle bench calibration``, setup 1, in-line):
    r2, r3 and r4 agree with each other; of r1's three edges the two strongest are right but
    ambiguous (runner-up, a shift by one person, 0.92 and 0.82 of the best), the weakest
    paired the wrong people, a shift with no runner-up. Taken by support, the right edges
    place r1 and the wrong one is rejected; taken after it (ambiguous edges last), the wrong
    edge would place r1 and the right edges' runner-ups would agree with it, and every
    other radar would be placed 1.1 m off."""
    from oracle_radar.calibration.network import solve_network

    X = {
        "r1": Pose2D(),
        "r2": Pose2D(1.95, 3.45, np.pi / 2),
        "r3": Pose2D(0.0, 6.9, np.pi),
        "r4": Pose2D(-1.95, 3.45, -np.pi / 2),
    }
    shifted_r1 = Pose2D(0.0, 1.1, 0.0)  # where r1 sits if its people are taken one apart

    def rel(a, b, shifted=False):
        return (shifted_r1 if shifted else X[a]).inverse().compose(X[b])

    def edge(a, b, support, ambiguity=0.0, runner_up=None, shifted=False):
        alts = [_edge(a, b, rel(a, b, True), overlap_s=runner_up * 0.08)] if runner_up else []
        e = _edge(a, b, rel(a, b, shifted), overlap_s=support * 0.08, alternatives=alts)
        e.info["ambiguity"] = ambiguity
        return e

    r13 = edge("r1", "r3", 358, shifted=True)
    edges = [
        edge("r1", "r2", 443, 0.92, runner_up=383),
        edge("r1", "r4", 513, 0.82, runner_up=401),
        r13,
        _edge("r2", "r4", rel("r2", "r4"), overlap_s=1001 * 0.08),
        _edge("r2", "r3", rel("r2", "r3"), overlap_s=512 * 0.08),
        _edge("r4", "r3", rel("r4", "r3"), overlap_s=532 * 0.08),
    ]
    poses, _covs, unreachable, dropped, used = solve_network(
        list(X), "r1", edges, max_ambiguity=0.8
    )
    assert not unreachable
    for r, p in X.items():
        assert np.hypot(poses[r].x_m - p.x_m, poses[r].y_m - p.y_m) < 0.02, r
    assert not any(u is r13 for u in used) and any(d is r13 for d in dropped)


def test_a_runner_up_taken_to_close_a_cycle_confirms_no_ambiguous_edge() -> None:
    """Three people in file (sequence 100130 of the tune split, setup 1, in-line walk): all
    three edges are ambiguous (people in file along a radar's line of sight). r1-r2 is right
    and the strongest, r2-r3 right, r1-r3 shifted 2.2 m along the file, and r1-r2's
    runner-up is the same shift. Drawn by support, r1-r3 is rejected and r1-r2, r2-r3 are
    each the only link of their radars: ambiguous and unconfirmed, both are refused. Drawn
    again with r1-r2 held back, r1-r3 joins and r1-r2's runner-up agrees with it: nothing is
    rejected and the three would confirm one another, placing r2 and r3 2.2 m off. A
    runner-up pose is taken because it agrees with the others, so it confirms none of them:
    r2 and r3 are not placed, and each says why."""
    from oracle_radar.calibration.network import solve_network

    X = {"r1": Pose2D(), "r2": Pose2D(3.5, 3.5, np.pi / 2), "r3": Pose2D(0.0, 7.0, np.pi)}
    shifted_r1 = Pose2D(0.0, -2.2, 0.0)  # where r1 sits if the file is taken two apart

    def rel(a, b, shifted=False):
        return (shifted_r1 if shifted else X[a]).inverse().compose(X[b])

    def edge(a, b, support, shifted=False, runner_up=None):
        alts = [_edge(a, b, rel(a, b, True), overlap_s=runner_up * 0.08)] if runner_up else []
        e = _edge(a, b, rel(a, b, shifted), overlap_s=support * 0.08, alternatives=alts)
        e.info["ambiguity"] = 1.0
        e.info["ambiguous"] = "people walk in file"
        return e

    edges = [
        edge("r1", "r2", 570, runner_up=290),
        edge("r1", "r3", 341, shifted=True),
        edge("r2", "r3", 501),
    ]
    poses, _covs, unreachable, _dropped, _used = solve_network(
        list(X), "r1", edges, max_ambiguity=0.8
    )
    assert set(poses) == {"r1"}
    assert set(unreachable) == {"r2", "r3"}
    assert all("people walk in file" in why for why in unreachable.values())
    # without knowing the edges ambiguous, nothing tells the shift: both placed 2.2 m off
    poses, _covs, unreachable, _dropped, _used = solve_network(list(X), "r1", edges)
    assert not unreachable
    for r in ("r2", "r3"):
        assert np.hypot(poses[r].x_m - X[r].x_m, poses[r].y_m - X[r].y_m) == pytest.approx(2.2)


def test_a_cycle_of_edges_ambiguous_along_one_file_confirms_none_of_them() -> None:
    """Setup 3's in-line walk (sequence 101330 of the tune split): r1 and r3 hang side by
    side on one wall, r2 faces them across the room, and three people walk in file between
    the walls. r1 and r3 see the file's near end, r2 its far end, so r1-r2 and r3-r2 are
    both shifted 1.1 m along the file, each ambiguous with that shift as its look-alike,
    and with the firm r1-r3 they close a cycle that holds under either pose. A cycle whose
    other edges are ambiguous by the same shift confirms nothing: r2 is not placed, and says
    why. Where r3-r2's look-alike lies across the file (people abreast, another ambiguity),
    the cycle does confirm r1-r2."""
    from oracle_radar.calibration.network import solve_network

    X = {"r1": Pose2D(), "r3": Pose2D(-1.4, 0.0, 0.0), "r2": Pose2D(0.0, 6.9, np.pi)}
    near = Pose2D(0.0, 5.8, np.pi)  # r2 where the file's two ends are taken for one person

    def edge(a, b, where, shift, support):
        e = _edge(a, b, X[a].inverse().compose(where), overlap_s=support * 0.08)
        if shift is not None:
            e.info["ambiguity"] = 1.0
            e.info["ambiguous"] = "people walk in file"
            e.info["lookalike_shift"] = shift
        return e

    firm = edge("r1", "r3", X["r3"], None, 600)
    edges = [edge("r1", "r2", near, (0.0, 1.1), 500), edge("r3", "r2", near, (0.0, -1.1), 450)]
    poses, _covs, unreachable, _dropped, _used = solve_network(
        list(X), "r1", [firm, *edges], max_ambiguity=0.8
    )
    assert set(poses) == {"r1", "r3"}
    assert "people walk in file" in unreachable["r2"]
    # r3-r2's look-alike across the file: two ambiguities, and the cycle tells the pose
    edges = [edge("r1", "r2", X["r2"], (0.0, 1.1), 500), edge("r3", "r2", X["r2"], (0.7, 0.0), 450)]
    poses, _covs, unreachable, _dropped, _used = solve_network(
        list(X), "r1", [firm, *edges], max_ambiguity=0.8
    )
    assert not unreachable
    assert np.hypot(poses["r2"].x_m - 0.0, poses["r2"].y_m - 6.9) < 0.02


def test_an_edge_that_disagreed_only_with_a_refused_ambiguous_edge_gets_another_chance() -> None:
    """b-c is the strongest edge but ambiguous (runner-up 0.97 of its best) and wrong; a-c
    is right and unambiguous, but weaker, so the consensus, taking b-c first, rejects it as
    inconsistent. b-c then hangs c on itself alone and is refused, and without a second
    solve c would be left not placed although a-c places it (the Bristol ceiling radar of
    two-people-Jun-05 against the side radar)."""
    from oracle_radar.calibration.network import solve_network

    X = {"a": Pose2D(), "b": Pose2D(1.7, 1.65, np.pi / 2), "c": Pose2D(0.0, 1.9, 0.0)}
    ab = _edge("a", "b", X["a"].inverse().compose(X["b"]), overlap_s=30.0)
    bc = _edge("b", "c", Pose2D(1.3, 2.0, -2.2), overlap_s=31.0, rms_m=0.04)
    bc.info["ambiguity"] = 0.97
    ac = _edge("a", "c", X["a"].inverse().compose(X["c"]), overlap_s=16.0)
    poses, _covs, unreachable, _dropped, used = solve_network(
        ["a", "b", "c"], "a", [ab, bc, ac], max_ambiguity=0.8
    )
    assert not unreachable
    assert np.hypot(poses["c"].x_m - 0.0, poses["c"].y_m - 1.9) < 0.02
    assert any(u is ac for u in used) and not any(u is bc for u in used)


def test_an_unplaced_radar_says_why_of_each_of_its_pairs() -> None:
    from oracle_radar.calibration.network import solve_network
    from oracle_radar.calibration.pairwise import PairResult

    ab = _edge("a", "b", Pose2D(1.0, 0.0, 0.0))
    ac = PairResult("a", "c", "insufficient", reason="only 4.0 s of consistent overlap")
    bc = PairResult("b", "c", "no-overlap", reason="no trajectory pair overlaps in time")
    _poses, _covs, unreachable, _dropped, _used = solve_network(["a", "b", "c"], "a", [ab, ac, bc])
    assert unreachable == {
        "c": "against a: only 4.0 s of consistent overlap; "
        "against b: no trajectory pair overlaps in time"
    }


def _file_shift_case(rng):
    """Radar a tracks three walkers; radar b tracks walker 1 whole and walker 2 only in 2 s
    pieces (too short to pair). Walker 3 walks walker 1's path 1.1 m to the side, as the
    next person in a file does, and only a sees them; a's track of walker 1 is the noisier
    one. Pairing b's walker 1 with a's walker 3 then fits tighter than the true pair: a
    pose shifted by 1.1 m wins on the paired samples, though it leaves b's pieces of walker
    2, and a's walker 1, with nobody to match. (The look-alike check would make this pair
    ambiguous, and with two radars leave b unplaced; the tests of this case turn it off to
    test the match margin.)"""
    t = np.arange(0, 40, 1 / RATE)
    w1 = _walk(rng, t)
    w2 = _walk(rng, t, center=(4.0, 2.5), phase=2.5)
    poses = {"a": Pose2D(0.0, 2.0, -np.pi / 2), "b": Pose2D(7.0, 4.0, np.pi / 2)}

    def visible(name, k, tt):
        return np.full(len(tt), name == "a" or k == 0) | ((name == "b") & (k == 1) & (tt % 3 < 2))

    trajs = _trajs(poses, [w1, w2, w1 + np.array([1.1, 0.0])], t, 0.0, rng, visible)
    for tr in trajs["a"]:
        tr.xy_m[:] += rng.normal(0, 0.08 if tr.track_id == 1 else 0.02, tr.xy_m.shape)
    pieces = []
    for tr in trajs["b"]:
        tr.xy_m[:] += rng.normal(0, 0.02, tr.xy_m.shape)
        cut = np.flatnonzero(np.diff(tr.t_s) > 1.5 / RATE) + 1
        for n, k in enumerate(np.split(np.arange(len(tr.t_s)), cut)):
            pieces.append(Trajectory("b", tr.track_id, n, tr.t_s[k], tr.xy_m[k], v_mps=tr.v_mps[k]))
    trajs["b"] = pieces
    return trajs, poses


def test_a_shift_along_a_file_loses_to_the_pose_that_matches_all_samples(rng) -> None:
    trajs, poses = _file_shift_case(rng)
    assert max(len(tr.t_s) for tr in trajs["b"] if tr.track_id == 2) * (1 / RATE) < 3.0

    def err(margin):
        cfg = CalibrationConfig(slot_s=1 / RATE, match_margin=margin, max_lookalike=None, **NO_BIAS)
        cal = Calibrator(reference="a", config=cfg).fit(trajs)
        return pose_errors(cal.poses_, PoseSet(poses))["b"]["position_m"], cal.pairs_[0]

    e, pair = err(0.1)
    assert e < 0.05
    assert pair.info["matched_samples"] > 1.1 * pair.alternatives[0].info["matched_samples"]
    e_none, _ = err(None)  # the consensus scores alone pick the shifted pose
    assert abs(e_none - 1.1) < 0.1


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_scene_match_counts_every_sample_under_the_true_pose_only(seed) -> None:
    """Noiseless tracks under any rigid placement: the true transform matches every sample
    both ways; moved by a metre, or turned by 10 degrees, it matches fewer; samples 2 s
    apart in time are not matched."""
    rng = np.random.default_rng(seed)
    t = np.arange(0, 30, 1 / RATE)
    walks = [_walk(rng, t, phase=p) for p in rng.uniform(0, 6, 2)]
    x, y, th = rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-np.pi, np.pi)
    poses = {"a": Pose2D(x, y, th), "b": Pose2D(x + 6.0, y + 1.0, th + 2.5)}
    trajs = _trajs(poses, walks, t)
    n = sum(len(tr.t_s) for v in trajs.values() for tr in v)
    sm = SceneMatch(trajs, 1 / RATE)
    Z = poses["a"].inverse().compose(poses["b"])
    assert sm.matched("a", "b", Z.R, Z.t) == n
    moved = Z.compose(Pose2D(1.0, 0.0, 0.0))
    turned = Z.compose(Pose2D(0.0, 0.0, np.radians(10)))
    assert sm.matched("a", "b", moved.R, moved.t) < 0.8 * n
    assert sm.matched("a", "b", turned.R, turned.t) < n
    late = {"a": trajs["a"], "b": [replace(tr, t_s=tr.t_s + 2.0) for tr in trajs["b"]]}
    assert SceneMatch(late, 1 / RATE).matched("a", "b", Z.R, Z.t) < 0.5 * n


def test_frames_at_another_phase_are_moved_to_the_reference_times() -> None:
    """Two radars at the same frame rate half a frame apart in phase (33 ms): each
    nearest-in-time sample pair is 33 ms apart, always the same way, which would act as a
    clock offset of 33 ms and turn the pose. The other radar's samples are moved to the
    reference times with their velocity, so noiseless walks still give the pose (oracle: the
    construction; the only error left is the second-order term of that move)."""
    t = np.arange(0, 30, 1 / RATE)
    tb = t + 0.5 / RATE
    poses = {"a": Pose2D(0.0, 0.0, 0.0), "b": Pose2D(6.0, 4.0, 2.5)}
    walks = {"a": [_walk(None, t), _walk(None, t, phase=2.0)]}
    walks["b"] = [_walk(None, tb), _walk(None, tb, phase=2.0)]
    trajs = {}
    for name, tt in (("a", t), ("b", tb)):
        trajs[name] = _trajs({name: poses[name]}, walks[name], tt)[name]
    cal = Calibrator(reference="a", config=CalibrationConfig(slot_s=1 / RATE)).fit(trajs)
    err = pose_errors(cal.poses_, PoseSet(poses))["b"]
    assert err["position_m"] < 1e-3 and err["orientation_deg"] < 0.01


def test_people_in_file_make_a_pose_ambiguous_and_a_pose_behind_a_radar_yields() -> None:
    """The two priors of the consensus, on cases built for them: (1) a radar whose
    trajectories repeat each other's path a second later (people walking in file) has
    them as followers, and one that walks a free path has none; (2) a pose that puts the
    other radar's tracks behind a forward-looking radar is flagged, unless those tracks are
    mirror images of tracks in front of it (its wall's reflection), and a radar that sees
    all round (on the ceiling) is not held to it."""
    from oracle_radar.calibration.scene import MIN_SEPARATION_M

    t = np.arange(0, 20, 1 / RATE)
    path = np.column_stack([0.2 * np.sin(t), 1.0 + 0.2 * t])  # along the boresight
    lead = Trajectory("a", 1, 0, t, path)
    follow = Trajectory("a", 2, 0, t + 1.1, path)  # the same path, 1.1 s later
    other = Trajectory("a", 3, 0, t, np.column_stack([2 * np.cos(t / 3), 3 + np.sin(t / 2)]))
    m = SceneMatch({"a": [lead, follow, other]}, 1 / RATE)
    assert m.followers("a") == {lead.label, follow.label}
    assert SceneMatch({"a": [lead, other]}, 1 / RATE).followers("a") == set()

    front = Trajectory("b", 1, 0, t, np.column_stack([np.sin(t / 4), 2 + np.cos(t / 5)]))
    mirrored = replace(front, track_id=2, xy_m=front.xy_m * [1, -1])  # its image behind
    m = SceneMatch({"a": [front], "b": [front]}, 1 / RATE)
    R, tr = np.eye(2), np.array([0.0, -3.0])  # b's tracks 3 m behind a
    assert "behind a" in m.behind_reason("a", "b", R, tr)
    assert m.behind_reason("a", "b", R, np.zeros(2)) == ""
    images = SceneMatch({"a": [front], "b": [mirrored]}, 1 / RATE)
    assert images.behind_reason("a", "b", R, np.zeros(2)) == ""
    ceiling = replace(front, radar="a", xy_m=front.xy_m - [0, 2.5])  # a sees all round
    assert SceneMatch({"a": [ceiling], "b": [front]}, 1 / RATE).behind_reason("a", "b", R, tr) == ""
    assert m.too_close(R, np.array([0.1, 0.1])) and not m.too_close(R, np.array([0.0, 0.4]))
    assert MIN_SEPARATION_M == 0.3


def _followers_by_the_definition(trajs, slot_s):
    """:func:`~oracle_radar.calibration.scene._followers` as its docstring says, lag by
    lag, with no pre-filter (the oracle of the test below)."""
    from oracle_radar.calibration import scene as S

    out = set()
    for a in trajs:
        for b in trajs:
            if a is b:
                continue
            for d in np.arange(S.FOLLOW_LAG_S[0], S.FOLLOW_LAG_S[1] + 1e-9, 0.1):
                ok = (b.t_s - d >= a.t_s[0]) & (b.t_s - d <= a.t_s[-1])
                if ok.sum() * slot_s < S.FOLLOW_OVERLAP_S:
                    continue
                xy = b.xy_m[ok]
                if np.ptp(xy, axis=0).max() < S.FOLLOW_SPAN_M:
                    continue
                t = b.t_s[ok] - d
                xa = np.column_stack([np.interp(t, a.t_s, a.xy_m[:, k]) for k in (0, 1)])
                if np.sqrt(np.mean(np.sum((xa - xy) ** 2, axis=1))) > S.FOLLOW_RMS_M:
                    continue
                step = xy[-1] - xy[0]
                if abs(step[1]) >= np.cos(np.radians(S.FOLLOW_SIGHT_DEG)) * np.hypot(*step):
                    out |= {a.label, b.label}
                    break
    return out


@pytest.mark.parametrize("seed", range(6))
def test_followers_agree_with_the_definition_lag_by_lag(seed: int) -> None:
    """Random walks of one radar, some repeated along the line of sight 0.4-3 s later
    with noise near the RMS limit, some sideways, some short: the vectorised search finds
    exactly the followers that testing every lag one by one finds."""
    from oracle_radar.calibration.scene import _followers

    rng = np.random.default_rng(seed)
    trajs = []
    for k in range(6):
        n = int(rng.integers(30, 400))
        t = (
            np.sort(rng.uniform(0, 30, n))
            if k % 3 == 2
            else rng.uniform(0, 10) + np.arange(n) / RATE
        )
        heading = rng.choice([0.0, np.pi / 2, rng.uniform(0, np.pi)])
        v = rng.uniform(0.2, 1.2)
        xy = np.column_stack([np.cos(heading) * v * t, 1 + np.sin(heading) * v * t])
        trajs.append(Trajectory("a", k, 0, t, xy + rng.normal(0, 0.05, xy.shape)))
        if k % 2 == 0:  # a follower: the same path some lag later, noisy
            lag = rng.uniform(0.3, 3.2)
            noise = rng.normal(0, rng.choice([0.05, 0.2, 0.35]), xy.shape)
            trajs.append(Trajectory("a", 100 + k, 0, t + lag, xy + noise))
    want = _followers_by_the_definition(trajs, 1 / RATE)
    assert _followers(trajs, 1 / RATE) == want


def _loop_walkers(n: int, t: np.ndarray) -> list[np.ndarray]:
    """``n`` people 1.1 m apart on one lap: out along y = 2 m, back along y = 2.5 m, as a
    queue walks a room's length and back (the simulator's in-line walk)."""
    from oracle_radar.sim.people import _walk_polyline

    lap = np.array([[1.0, 2.0], [6.0, 2.0], [6.0, 2.5], [1.0, 2.5], [1.0, 2.0]])
    return [_walk_polyline(lap, 1.0, t, offset_m=1.1 * k, loop=True) for k in range(n)]


@pytest.mark.parametrize("people", [2, 3])
def test_a_file_seen_whole_has_the_lookalike_it_explains_and_one_seen_in_part_more(
    rng, people
) -> None:
    """People 1.1 m apart in file on a lap. (1) Both radars see all of them: at the true
    pose a shift by one person's spacing pairs each person with a neighbour, about
    ``(n - 1) / n`` of the pose's pairs, which is what :meth:`SceneMatch.lookalike`
    reports as explained; the check without its excess term refuses the pair, naming the
    shift (or, not refusing, makes it ambiguous), and with it (0.3) the pair keeps its
    pose. (2) Radar b, looking along the file, sees
    only the person nearest to it: the shift pairs as many samples as the pose, far more
    than a file seen whole explains, and the pair is refused. (3) One person on the same
    lap has no look-alike and is placed."""
    t = np.arange(0, 40, 1 / RATE)
    poses = {"a": Pose2D(3.5, 0.0, 0.0), "b": Pose2D(7.0, 2.25, np.pi / 2)}
    Z = poses["a"].inverse().compose(poses["b"])
    plain = CalibrationConfig(slot_s=1 / RATE, max_lookalike=0.3, lookalike_refuses=True, **NO_BIAS)
    excess = replace(plain, lookalike_excess=0.3)
    walks = _loop_walkers(people, t)

    whole = _trajs(poses, walks, t, 0.03, rng)
    look = SceneMatch(whole, 1 / RATE).lookalike("a", "b", Z.R, Z.t)
    assert abs(look.explained - (people - 1) / people) < 0.05
    assert plain.max_lookalike <= look.ratio < look.explained + 0.1
    assert abs(np.hypot(*look.shift) - 1.1) < 0.3  # one person's spacing along the file
    (pair,) = Calibrator(reference="a", config=plain).fit(whole).pairs_
    assert not pair.ok and "in file or abreast" in pair.reason
    alone = replace(plain, lookalike_refuses=False, contradiction_confirms=None)
    (pair,) = Calibrator(reference="a", config=alone).fit(whole).pairs_
    assert pair.ok and pair.info["ambiguity"] == 1.0  # placed only if a cycle confirms it
    assert "in file or abreast" in pair.info["ambiguous"]
    (pair,) = Calibrator(reference="a", config=excess).fit(whole).pairs_
    assert pair.ok  # (b, looking along the file, sees followers: the edge is ambiguous)
    assert np.hypot(*(pair.pose.t - Z.t)) < 0.1

    dist = np.stack([np.linalg.norm(w - poses["b"].t, axis=1) for w in walks])

    def nearest(name, k, tt):  # b sees the person of the file nearest to it only
        return np.full(len(tt), name == "a") | (np.argmin(dist, axis=0) == k)

    part = _trajs(poses, walks, t, 0.03, rng, nearest)
    look = SceneMatch(part, 1 / RATE).lookalike("a", "b", Z.R, Z.t)
    assert look.ratio > look.explained + 0.5
    (pair,) = Calibrator(reference="a", config=excess).fit(part).pairs_
    assert not pair.ok and "in file or abreast" in pair.reason

    one = _trajs(poses, _loop_walkers(1, t), t, 0.03, rng)
    cal = Calibrator(reference="a", config=excess).fit(one)
    assert pose_errors(cal.poses_, PoseSet(poses))["b"]["position_m"] < 0.1
    assert cal.pairs_[0].info["lookalike"] < 0.1


@pytest.mark.parametrize("people", [2, 3])
def test_negative_information_tells_a_file_from_its_shift_by_one_person(rng, people) -> None:
    """People 1.1 m apart in file on a lap, radar b looking along the file. (1) Both
    radars see the whole file: at the true pose each radar sees every sample of the other
    that falls in its view (nothing contradicted); shifted by the look-alike either way,
    the head of the file and the turns of the lap fall where the other radar sees
    nobody. The calibrator confirms the pose: placed, not ambiguous (without the rule,
    ambiguous). (2) Radar b sees only the person nearest to it: the others stand in that
    person's shadow, and at the true pose next to none of a's samples is contradicted;
    without the shadow a third or more would be, and the pose is still confirmed; with
    ``max_unseen`` below what the pose leaves unseen, the pair is refused."""
    from oracle_radar.calibration import scene as S

    t = np.arange(0, 40, 1 / RATE)
    poses = {"a": Pose2D(3.5, 0.0, 0.0), "b": Pose2D(7.0, 2.25, np.pi / 2)}
    Z = poses["a"].inverse().compose(poses["b"])
    walks = _loop_walkers(people, t)
    cfg = CalibrationConfig(slot_s=1 / RATE, max_lookalike=0.3, **NO_BIAS)

    whole = _trajs(poses, walks, t, 0.03, rng)
    m = SceneMatch(whole, 1 / RATE)
    look = m.lookalike("a", "b", Z.R, Z.t)
    at = m.contradicted("a", "b", Z.R, Z.t)
    assert at.share < 0.02 and at.expected > 1000
    for k in (1.0, -1.0):
        assert m.contradicted("a", "b", Z.R, Z.t + k * look.shift).share > 0.1
    (pair,) = Calibrator(reference="a", config=cfg).fit(whole).pairs_
    assert pair.ok and pair.info["ambiguity"] < cfg.max_ambiguity
    assert "in file or abreast" in pair.info["confirmed"] and "ambiguous" not in pair.info
    assert np.hypot(*(pair.pose.t - Z.t)) < 0.1
    (pair,) = (
        Calibrator(reference="a", config=replace(cfg, contradiction_confirms=None))
        .fit(whole)
        .pairs_
    )
    assert pair.ok and pair.info["ambiguity"] == 1.0

    dist = np.stack([np.linalg.norm(w - poses["b"].t, axis=1) for w in walks])

    def nearest(name, k, tt):
        return np.full(len(tt), name == "a") | (np.argmin(dist, axis=0) == k)

    part = _trajs(poses, walks, t, 0.03, rng, nearest)
    unseen = SceneMatch(part, 1 / RATE).contradicted("a", "b", Z.R, Z.t).share
    assert 0 < unseen < 0.02  # a few samples at the edges of b's view
    (pair,) = Calibrator(reference="a", config=cfg).fit(part).pairs_
    assert pair.ok and "confirmed" in pair.info and np.hypot(*(pair.pose.t - Z.t)) < 0.1
    assert abs(pair.info["contradicted"] - unseen) < 0.01  # the fitted pose, not Z itself
    # max_unseen: a pose that leaves more unseen than the cap is refused, naming the share
    (pair,) = Calibrator(reference="a", config=replace(cfg, max_unseen=unseen / 3)).fit(part).pairs_
    assert not pair.ok and "unseen (at most" in pair.reason
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(S, "SHADOW_HALF_WIDTH_M", 0.0)
        assert SceneMatch(part, 1 / RATE).contradicted("a", "b", Z.R, Z.t).share > 0.3


def test_negative_information_refutes_a_pose_shifted_by_one_person(rng) -> None:
    """The same file seen whole, the pose given shifted by one person along it (what a
    calibration fooled by the file returns): its look-alike, the true pose, leaves far
    fewer samples unseen, below ``contradiction_refutes`` times the pose's share (the
    test :func:`~oracle_radar.calibration.pairwise.calibrate_pair` refuses such a pose
    on); a radar with no samples contradicts nothing."""
    from oracle_radar.calibration.pairwise import _contradictions

    t = np.arange(0, 40, 1 / RATE)
    poses = {"a": Pose2D(3.5, 0.0, 0.0), "b": Pose2D(7.0, 2.25, np.pi / 2)}
    Z = poses["a"].inverse().compose(poses["b"])
    m = SceneMatch(_trajs(poses, _loop_walkers(3, t), t, 0.03, rng), 1 / RATE)
    wrong = Pose2D.from_matrix(Z.R, Z.t + m.lookalike("a", "b", Z.R, Z.t).shift)
    look = m.lookalike("a", "b", wrong.R, wrong.t)
    own, best = _contradictions(m, "a", "b", wrong, look.shift)
    assert best is not None and best < 0.7 * own  # CalibrationConfig.contradiction_refutes
    assert own > 0.1 and best < 0.02
    empty = SceneMatch({"a": [], "b": m.trajs["b"]}, 1 / RATE)
    assert empty.contradicted("a", "b", Z.R, Z.t) == (0.0, 0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_free_walkers_have_no_lookalike_at_the_true_pose(seed) -> None:
    """Two people on different free paths, noiseless: a shift of 0.6 m or more pairs at
    most the moments they pass each other, far below the pose's own pairs, and the shift
    it reports is at least that long on one axis."""
    rng = np.random.default_rng(seed)
    t = np.arange(0, 30, 1 / RATE)
    walks = [_walk(rng, t, phase=0.0), _walk(rng, t, center=(4.0, 2.5), phase=2.5)]
    poses = {"a": Pose2D(0.0, 0.0, 0.3), "b": Pose2D(7.0, 4.0, 2.8)}
    trajs = _trajs(poses, walks, t)
    Z = poses["a"].inverse().compose(poses["b"])
    ratio, d, _ = SceneMatch(trajs, 1 / RATE).lookalike("a", "b", Z.R, Z.t)
    assert ratio < 0.2
    assert ratio == 0.0 or np.abs(d).max() >= 0.6
