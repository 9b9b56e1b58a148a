"""The fusion center: equations, no double counting, consistency, robustness, parity."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize_scalar
from scipy.stats import chi2

from conftest import run_oracle
from oracle_radar.filters.kalman import kf_predict, kf_update
from oracle_radar.fusion import FusionCenter, FusionConfig, fuse_messages, slots_to_table
from oracle_radar.fusion.config import CONSISTENCY_GATE as CHECK
from oracle_radar.fusion.rules import fuse_ci, fuse_independent
from oracle_radar.io.recording import RadarMessage
from oracle_radar.models.motion import H_POSITION, cv_process_noise, cv_transition
from oracle_radar.models.pose import Pose2D

T = 1 / 15


def _spd(rng, n, scale=0.1):
    A = rng.normal(size=(n, 4, 4))
    return scale * (A @ np.swapaxes(A, 1, 2) + 0.5 * np.eye(4))


def test_fusion_rules_match_textbook(rng) -> None:
    """Oracle: the paper's Eq. 12-15 with explicit inverses, pair by pair, against what the
    fusion center runs: Eq. 12-13 (tracks started from two radars) and the compiled
    information-form fusion with decorrelation (Eq. 14-15) and without (pairs not fused
    within T_th), both in one call as a slot does."""
    from oracle_radar.fusion import kernels

    n = 5
    xa, xb, xbar = rng.normal(size=(3, n, 4))
    Ca, Cb = _spd(rng, n), _spd(rng, n)
    Cbar = Cb + _spd(rng, n, 0.5)  # older sensor estimate: less certain than the new one
    x, C = fuse_independent(xa, Ca, xb, Cb)
    same = np.array([True, False, True, True, False])  # fused into this track within T_th
    xd, Cd = xa.copy(), Ca.copy()
    idx = np.arange(n, dtype=np.int64)
    got = kernels.fuse_information(
        xd, Cd, xd[:0], Cd[:0], idx, xb, Cb, same, xbar, Cbar, idx[same], -1.0, False, 1e-9
    )
    assert got == n  # (no repair was due)
    inv = np.linalg.inv
    for i in range(n):
        Ci = inv(inv(Ca[i]) + inv(Cb[i]))
        np.testing.assert_allclose(C[i], Ci, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(
            x[i], Ci @ (inv(Ca[i]) @ xa[i] + inv(Cb[i]) @ xb[i]), rtol=1e-9, atol=1e-12
        )
        Pbar, ybar = (inv(Cbar[i]), inv(Cbar[i]) @ xbar[i]) if same[i] else (0.0, 0.0)
        Cdi = inv(inv(Ca[i]) + inv(Cb[i]) - Pbar)
        np.testing.assert_allclose(Cd[i], Cdi, rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose(
            xd[i], Cdi @ (inv(Ca[i]) @ xa[i] + inv(Cb[i]) @ xb[i] - ybar), rtol=1e-8, atol=1e-12
        )


def test_covariance_intersection_minimises_the_trace(rng) -> None:
    """Oracle: SciPy's bounded scalar minimisation of trace((w Pa + (1-w) Pb)^-1)."""
    xa, xb = rng.normal(size=(2, 4, 4))
    Ca, Cb = _spd(rng, 4), _spd(rng, 4)
    _x, C = fuse_ci(xa, Ca, xb, Cb)
    for i in range(4):
        Pa, Pb = np.linalg.inv(Ca[i]), np.linalg.inv(Cb[i])
        res = minimize_scalar(
            lambda w: np.trace(np.linalg.inv(w * Pa + (1 - w) * Pb)),  # noqa: B023
            bounds=(0, 1),
            method="bounded",
            options={"xatol": 1e-10},
        )
        assert np.trace(C[i]) <= res.fun * (1 + 1e-4)
        # consistent for any correlation: never more certain than the better input alone
        assert np.trace(C[i]) <= min(np.trace(Ca[i]), np.trace(Cb[i])) + 1e-12


def _track(name, t, tid, x, C, frame=None):
    return RadarMessage.with_tracks(name, t, [tid], x[None], C[None], frame=frame)


def test_no_double_counting_with_zero_process_noise(rng) -> None:
    """With zero process noise, the decorrelated fusion of a sensor track into a central
    track built only from that sensor returns the sensor's own estimate (to 1e-9)."""
    cfg = FusionConfig(slot_s=T, q_accel=0.0, c_max=None, max_latency_s=0.0)
    center = FusionCenter({"a": Pose2D(0.3, -1.0, 0.4)}, cfg, t0=0.0)
    x = np.array([1.0, 3.0, 0.5, -0.2])
    P = np.diag([0.2, 0.2, 1.0, 1.0])
    F, Q = cv_transition(T), cv_process_noise(T, 0.0)
    pose = center.poses["a"]
    checked = 0
    for k in range(1, 60):
        x, P = kf_predict(x[None], P[None], F, Q)
        res = kf_update(x, P, x[:, :2] + rng.normal(0, 0.1, (1, 2)), np.eye(2) * 0.01, H_POSITION)
        x, P = res.x[0], res.P[0]
        t = k * T - 0.01  # the radar's frame lies inside slot k
        center.push(_track("a", t, 1, x, P))
        out = center.step(k * T)[-1]
        if len(out.ids) and k > 3:
            # the sensor estimate propagated (without noise) to the slot time
            Fd = cv_transition(0.01)
            xs = pose.apply_states(Fd @ x)
            Cs = pose.apply_covs(Fd @ P @ Fd.T)
            np.testing.assert_allclose(out.states[0], xs, atol=1e-9)
            np.testing.assert_allclose(out.covs[0], Cs, atol=1e-9)
            checked += 1
    assert checked > 50
    assert center.stats.decorrelated_fusions >= checked


def _kf_tracks(rng, x0, n_steps, radars, q, r_std):
    """Each radar runs its own CV Kalman filter on independent position measurements of
    one true CV target; returns the truth and every radar's (t, x, P) per step."""
    F, Q = cv_transition(T), cv_process_noise(T, q)
    L = np.linalg.cholesky(Q)
    truth = [x0]
    for _ in range(n_steps):
        truth.append(F @ truth[-1] + L @ rng.normal(size=4))
    truth = np.array(truth[1:])
    out = {}
    for name, pose in radars.items():
        inv = pose.inverse()
        x = np.r_[inv.apply_points(truth[0, :2][None])[0], 0, 0]
        P = np.diag([0.1, 0.1, 1.0, 1.0])
        rows = []
        for k in range(n_steps):
            z = inv.apply_points(truth[k, :2][None])[0] + rng.normal(0, r_std, 2)
            if k:
                x, P = (a[0] for a in kf_predict(x[None], P[None], F, Q))
            res = kf_update(x[None], P[None], z[None], np.eye(2) * r_std**2, H_POSITION)
            x, P = res.x[0], res.P[0]
            rows.append((x.copy(), P.copy()))
        out[name] = rows
    return truth, out


def test_nees_of_fused_tracks_inside_chi_square_interval() -> None:
    """Statistical bound: two radars each tracking one CV target (independent measurement
    noise, small common process noise); the fused position NEES averaged over 150 Monte
    Carlo runs lies inside the two-sided 99 % chi-square interval (2 dof per run) for the
    covariance-intersection rule (conservative by design: below the upper bound) and for
    the decorrelation rule after its transient."""
    radars = {"a": Pose2D(0.0, 0.0, 0.0), "b": Pose2D(6.0, 4.0, np.pi * 0.8)}
    runs, steps = 150, 40
    for rule in ("decorrelation", "ci"):
        nees = np.zeros((runs, steps))
        for run in range(runs):
            rng = np.random.default_rng(1000 + run)
            truth, tracks = _kf_tracks(
                rng, np.array([2.0, 3.0, 0.4, 0.2]), steps, radars, q=0.05, r_std=0.1
            )
            center = FusionCenter(
                radars, FusionConfig(slot_s=T, q_accel=0.05, rule=rule, max_latency_s=0.0), t0=-T
            )
            for k in range(steps):
                for name in radars:
                    x, P = tracks[name][k]
                    center.push(_track(name, k * T, 1, x, P))
                out = center.step(k * T + 1e-9)[-1]
                if len(out.ids) == 1:
                    e = out.states[0, :2] - truth[k, :2]
                    nees[run, k] = e @ np.linalg.solve(out.covs[0, :2, :2], e)
                else:
                    nees[run, k] = np.nan
        mean = np.nanmean(nees[:, 15:], axis=0)
        lo, hi = chi2.ppf([0.005, 0.995], runs * 2) / runs
        if rule == "ci":
            assert np.mean(mean <= hi) >= 0.95, (rule, mean.max(), hi)
        else:
            assert np.mean((mean >= lo) & (mean <= hi)) >= 0.8, (rule, mean.min(), mean.max())


def test_no_duplicate_central_tracks_for_one_person_seen_by_three_radars() -> None:
    from oracle_radar.sim.simulate import Scenario, simulate

    sim = simulate(Scenario(setup=1, trajectory="free", n_people=1, duration_s=20, seed=5))
    poses = sim.poses.relative_to("r1")
    msgs = [m for m in sim.messages if m.radar in ("r1", "r2", "r3")]
    slots, _center = fuse_messages(msgs, {k: poses.poses[k] for k in ("r1", "r2", "r3")})
    xy_truth, _ = sim.motion.at(np.array([s.t for s in slots]))
    near_counts = []
    for k, s in enumerate(slots):
        if len(s.ids):
            world = sim.poses.poses["r1"].apply_points(s.states[:, :2])
            near_counts.append(int((np.linalg.norm(world - xy_truth[0, k], axis=1) < 1.0).sum()))
    near = np.array(near_counts)
    assert (near >= 1).mean() > 0.9
    assert (near >= 2).sum() == 0
    assert len(set(np.concatenate([s.ids for s in slots]).tolist())) <= 3


def test_bad_input_is_dropped_and_counted_never_fused(rng) -> None:
    center = FusionCenter({"a": Pose2D(), "b": Pose2D(5, 0, 1.0)}, FusionConfig(slot_s=T), t0=0.0)
    good = np.diag([0.01, 0.01, 0.1, 0.1])
    x = np.array([1.0, 2.0, 0.0, 0.0])
    indefinite = np.diag([0.01, -0.01, 0.1, 0.1])
    assert center.push(
        {
            "radar": "a",
            "t": 0.01,
            "tracks": [
                {"id": 1, "state": x.tolist(), "cov": indefinite.tolist()},
                {"id": 2, "state": x.tolist(), "cov": good.tolist()},
            ],
        }
    )
    assert not center.push({"radar": "a", "t": "soon", "tracks": []})  # malformed
    assert not center.push({"radar": "zz", "t": 0.02, "tracks": []})  # unknown radar
    assert not center.push(["not", "an", "object"])
    nan_msg = RadarMessage.with_tracks("b", 0.02, [5], np.array([[np.nan, 0, 0, 0]]), good[None])
    assert center.push(nan_msg)  # accepted as a message; its track is dropped at the slot
    indef_msg = RadarMessage.with_tracks("b", 0.1, [6], x[None], indefinite[None])  # next slot
    assert center.push(indef_msg)
    out = center.step(1.0)
    assert center.stats.malformed == 2 and center.stats.unknown_radar == 1
    assert center.stats.bad_tracks == 3  # one dropped while parsing, two at the slot
    assert all(np.isfinite(o.states).all() and np.isfinite(o.covs).all() for o in out)
    assert center.stats.started == 1  # only the good track made a central track


def test_ill_conditioned_input_is_regularised_and_counted(rng) -> None:
    center = FusionCenter({"a": Pose2D(), "b": Pose2D(0.1, 0, 0.0)}, FusionConfig(slot_s=T), t0=0.0)
    x = np.array([1.0, 2.0, 0.3, 0.0])
    v = np.array([1.0, 1.0, 0, 0]) / np.sqrt(2)
    C = np.diag([1e-8, 1e-8, 0.1, 0.1]) + 0.05 * np.outer(v, v)  # cond ~ 1e7, nearly singular
    for k in range(1, 8):
        for name in ("a", "b"):
            center.push(RadarMessage.with_tracks(name, k * T - 0.01, [1], x[None], C[None]))
    outs = center.step(1.0)
    assert center.repairs.ridge_repairs > 0
    for o in outs:
        for Ci in o.covs:
            sd = np.sqrt(np.diag(Ci))
            w = np.linalg.eigvalsh(Ci / np.outer(sd, sd))
            assert w.min() > 0 and w.max() / w.min() <= 50 * (1 + 1e-6)


def _sim_messages(seed=3, n=2, duration=12.0):
    from oracle_radar.sim.simulate import Scenario, simulate

    sim = simulate(
        Scenario(setup=2, trajectory="parallel", n_people=n, duration_s=duration, seed=seed)
    )
    return sim, sim.poses.relative_to("r1")


def _table_equal(a, b) -> bool:
    return (
        len(a) == len(b)
        and np.array_equal(a.t, b.t)
        and np.array_equal(a.ids, b.ids)
        and np.allclose(a.xy, b.xy, atol=1e-12)
    )


def test_out_of_order_and_duplicate_messages_do_not_change_the_result(rng) -> None:
    sim, poses = _sim_messages()
    msgs = [m.replace(rx=None) for m in sim.messages]
    base, _ = fuse_messages(msgs, poses, FusionConfig(slot_s=T))
    # shuffle within small windows (never across the slot deadline) and duplicate some
    cfg = FusionConfig(slot_s=T, max_latency_s=0.2)
    ordered = sorted(msgs, key=lambda m: m.t)
    center = FusionCenter(poses, cfg, t0=ordered[0].t - T)  # a live center knows its start
    out = []
    k = 0
    while k < len(ordered):
        chunk = ordered[k : k + 4]
        k += 4
        for j in rng.permutation(len(chunk)):
            center.push(chunk[j])
            if rng.random() < 0.2:
                center.push(chunk[j])  # duplicate
        out += center.step(chunk[-1].t)
    out += center.flush()
    assert center.stats.duplicate > 10 and center.stats.late == 0
    ref, _ = fuse_messages(msgs, poses, cfg)
    assert _table_equal(slots_to_table(out), slots_to_table(ref))
    assert len(slots_to_table(base))


def test_offline_run_honours_arrival_times_like_a_live_center() -> None:
    """Replaying rx: a message that arrives after its slot's deadline is late, and the
    offline result equals a live center stepped by its own clock."""
    sim, poses = _sim_messages()
    cfg = FusionConfig(slot_s=T, max_latency_s=0.012)  # tighter than the network's latency
    slots, off = fuse_messages(sim.messages, poses, cfg)
    assert off.stats.late > 0
    live = FusionCenter(poses, cfg, t0=min(m.t for m in sim.messages) - T)
    out = []
    for m in sorted(sim.messages, key=lambda m: m.rx):
        out += live.step(m.rx)  # the clock reaches the arrival time first
        live.push(m)
    out += live.flush()
    assert live.stats.late == off.stats.late
    assert _table_equal(slots_to_table(out), slots_to_table(slots))


def _dict_track(radar, t, tid=1, x=1.0):
    cov = np.diag([0.01, 0.01, 0.1, 0.1]).tolist()
    return {"radar": radar, "t": t, "tracks": [{"id": tid, "state": [x, 2, 0, 0], "cov": cov}]}


def test_timestamps_far_off_are_dropped_and_counted_never_stall_the_center() -> None:
    """A timestamp beyond the slot arithmetic, or far ahead of the center's clock, is
    dropped and counted; one far ahead of every other message (offline, no clock) makes the
    center jump the silence instead of stepping through 20 million empty slots, and the
    track before the silence ends (its id is not given to the radar seen after it)."""
    poses = {"a": Pose2D(), "b": Pose2D(1, 0, 0)}
    c = FusionCenter(poses, FusionConfig(slot_s=0.05), t0=0.0)
    assert not c.push(_dict_track("a", 1e307))  # (t - t0) / T overflows
    assert not c.push(_dict_track("a", 10**400))  # beyond float: malformed
    assert not c.push(_dict_track("a", 1.0, tid=10**30))  # beyond int64: malformed
    assert c.stats.future == 1 and c.stats.malformed == 2 and c.stats.accepted == 0
    for k in range(20):
        c.push(_dict_track("a", k * 0.05 + 0.01))
        c.step(k * 0.05)
    assert not c.push(_dict_track("b", 1e6)) and c.stats.future == 2  # the clock is at 0.95

    c = FusionCenter(poses, FusionConfig(slot_s=0.05), t0=0.0)
    for k in range(20):
        c.push(_dict_track("a", k * 0.05 + 0.01))
    for k in range(5):
        assert c.push(_dict_track("b", 1e6 + k * 0.05))  # no clock yet: accepted
    out = c.flush()
    assert c.stats.slots < 200 and c.stats.gaps == 1
    before = {int(i) for o in out if o.t < 10 for i in o.ids}
    after = {int(i) for o in out if o.t > 1e5 for i in o.ids}
    assert before and not before & after
    assert c.stats.started == 2

    # a silence shorter than max_gap_s is stepped through, and the track lives on
    c = FusionCenter(poses, FusionConfig(slot_s=0.05), t0=0.0)
    for k in range(20):
        c.push(_dict_track("a", k * 0.05 + 0.01))
    c.push(_dict_track("a", 4.0))
    c.flush()
    assert c.stats.gaps == 0 and c.stats.started == 1


def test_a_silence_longer_than_max_gap_s_fuses_live_as_offline() -> None:
    """Two radars track a walker; both go silent for 12 s (over twice ``max_gap_s``), come
    back, and go silent for 8 s before the service stops. Live, the center is stepped by a
    timer every quarter slot through the silences; offline, only at each message's arrival
    and at the last clock. Both give the same slots: after a silence has ended every track,
    the slots that follow are skipped, not output empty, however often the clock ticks."""
    base = _walkers({"a": [(1, 0.0, 0, 99)], "b": [(1, 0.0, 0, 99)]}, n_slots=60)
    msgs = []
    for m in base:
        t = m.t if m.t < 2.0 else m.t + 12.0  # a silence of 12 s after 2 s
        msgs.append(m.replace(t=t, rx=t + 0.01))
    until = msgs[-1].rx + 8.0
    poses = {"a": Pose2D(), "b": Pose2D()}
    cfg = FusionConfig(slot_s=T)
    live = FusionCenter(poses, cfg, t0=0.0)
    got, clock = [], 0.0
    for m in [*msgs, None]:
        stop = until if m is None else m.rx
        while clock + T / 4 < stop:
            clock += T / 4
            got += live.step(clock)
        got += live.step(stop)
        if m is not None:
            live.push(m)
    want, center = fuse_messages(msgs, poses, cfg, t0=0.0, until=until)
    assert center.stats.gaps == live.stats.gaps == 2
    assert len(got) == len(want) <= 60 + 2 * (cfg.max_gap_s / T + 3)  # no empty slot run
    for a, b in zip(got, want, strict=True):
        assert a.t == b.t and np.array_equal(a.ids, b.ids)
        np.testing.assert_array_equal(a.states, b.states)


def test_track_ids_that_do_not_fit_the_memory_key_are_dropped_and_counted() -> None:
    """A sensor track's memory key is ``radar << 32 | id``: an id outside [0, 2^32) would
    alias another radar's track, so it is dropped and counted, never fused."""
    c = FusionCenter({"a": Pose2D(), "b": Pose2D(1, 0, 0)}, FusionConfig(slot_s=0.05), t0=0.0)
    C = np.diag([0.01, 0.01, 0.1, 0.1])
    x = np.array([[1.0, 2.0, 0, 0], [3.0, 2.0, 0, 0]])
    c.push(RadarMessage.with_tracks("a", 0.02, [2**32, 7], x, np.stack([C, C])))
    c.push(RadarMessage.with_tracks("b", 0.02, [-1], x[:1], C[None]))
    c.flush()
    assert c.stats.bad_tracks == 2 and c.stats.started == 1


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_any_stream_of_broken_messages_never_crashes_or_corrupts_the_center(data) -> None:
    """Fuzzing the push API with valid messages mixed with broken ones (wrong types, NaN,
    infinities, huge numbers, indefinite or asymmetric covariances, wrong shapes, unknown
    radars, ids out of range, timestamps out of order, duplicated or far off): push never
    raises, and every reported track and every central track stays finite with a
    symmetric positive semi-definite covariance."""
    rng = np.random.default_rng(data.draw(st.integers(0, 2**31)))
    poses = {"a": Pose2D(), "b": Pose2D(4.0, 0.0, 1.2)}
    c = FusionCenter(poses, FusionConfig(slot_s=0.05), t0=0.0)
    bad_value = st.sampled_from(
        [float("nan"), float("inf"), -float("inf"), 1e308, -1e308, 10**400, "x", None, [], {}]
    )
    out = []
    for k in range(data.draw(st.integers(5, 40))):
        t = 0.05 * k + data.draw(st.floats(-0.2, 0.2))
        x = [float(v) for v in rng.normal([1.0, 2.0, 0.0, 0.0], [1.0, 1.0, 0.5, 0.5])]
        A = rng.normal(size=(4, 4))
        cov = (A @ A.T * 0.05 + 0.01 * np.eye(4)).tolist()
        msg = {"radar": data.draw(st.sampled_from(["a", "b"])), "t": t, "frame": k}
        track = {"id": data.draw(st.integers(0, 5)), "state": x, "cov": cov}
        kind = data.draw(st.integers(0, 12))
        if kind == 1:
            track["state"][data.draw(st.integers(0, 3))] = data.draw(bad_value)
        elif kind == 2:
            track["cov"][0][1] = data.draw(bad_value)
        elif kind == 3:
            track["cov"] = (-np.eye(4)).tolist()  # indefinite
        elif kind == 4:
            track["cov"][0][1] += 1.0  # asymmetric
        elif kind == 5:
            track["cov"] = track["cov"][:3]
        elif kind == 6:
            msg["t"] = data.draw(bad_value)
        elif kind == 7:
            msg["t"] = data.draw(st.sampled_from([1e300, -1e300, 1e9, -1e9, 1e6]))
        elif kind == 8:
            msg["radar"] = data.draw(st.sampled_from(["zz", "", 3, None]))
        elif kind == 9:
            track["id"] = data.draw(st.sampled_from([-1, 2**32, 2**63, 10**30, 1.5, True]))
        elif kind == 10:
            msg["tracks"] = data.draw(st.sampled_from([None, "x", [1], {}]))
        elif kind == 11:
            msg["frame"] = data.draw(st.sampled_from([-5, 10**30, "1", 0.5]))
        msg.setdefault("tracks", [track])
        c.push(msg)
        if data.draw(st.booleans()):
            c.push(msg)  # duplicate
        if data.draw(st.booleans()):
            out += c.step(t + data.draw(st.floats(-0.1, 0.3)))
    out += c.flush()
    for covs, states in [(o.covs, o.states) for o in out] + [(c.tracks.C, c.tracks.x)]:
        assert np.isfinite(states).all() and np.isfinite(covs).all()
        if len(covs):
            assert np.allclose(covs, covs.mT, atol=1e-9)
            assert (np.linalg.eigvalsh(covs)[:, 0] > -1e-9).all()
    assert c.stats.messages >= c.stats.accepted


def test_radar_restart_with_reused_ids_forgets_its_memory(rng) -> None:
    center = FusionCenter({"a": Pose2D()}, FusionConfig(slot_s=T), t0=0.0)
    C = np.diag([0.01, 0.01, 0.1, 0.1])
    for k in range(1, 20):
        center.push(_track("a", k * T - 0.01, 1, np.array([1.0, 2.0, 0, 0]), C, frame=100 + k))
    # a message that is merely late (older frame and older time, its slot still open) is
    # not a restart
    center.push(_track("a", 17 * T - 0.02, 1, np.array([1.0, 2.0, 0, 0]), C, frame=116))
    assert center.stats.restarts == 0 and center.stats.late == 0
    center.step(20 * T)
    assert len(center.memory.key) == 1
    # the frame counter starts again while the clock goes on: a restart
    center.push(_track("a", 20 * T - 0.005 + T, 1, np.array([4.0, 0.5, 0, 0]), C, frame=1))
    assert center.stats.restarts == 1 and len(center.memory.key) == 0


def test_fusion_beats_the_best_single_radar_on_a_crowded_scene() -> None:
    from oracle_radar.io.tables import TrackTable
    from oracle_radar.metrics.clear import clear_mot, evaluate_tables, frames_from_messages
    from oracle_radar.sim.simulate import Scenario, simulate

    sim = simulate(Scenario(setup=1, trajectory="free", n_people=3, duration_s=30, seed=9))
    poses = sim.poses.relative_to("r1")
    three = ("r1", "r2", "r3")
    single = max(
        clear_mot(
            frames_from_messages(
                sim.truth, [m for m in sim.messages if m.radar == r], sim.poses.poses[r]
            )
        ).mota
        for r in three
    )
    slots, _ = fuse_messages(
        [m for m in sim.messages if m.radar in three], {k: poses.poses[k] for k in three}
    )
    tab = slots_to_table(slots)
    world = TrackTable(tab.t, tab.ids, sim.poses.poses["r1"].apply_points(tab.xy), tab.v)
    fused = evaluate_tables(sim.truth, world).mota
    assert fused > single + 0.05, (fused, single)


def test_cli_fuse_then_evaluate(tmp_path) -> None:
    run = run_oracle

    d = tmp_path
    assert (
        run("simulate", "--people", "2", "--duration", "10", "--seed", "2", "-o", str(d)).returncode
        == 0
    )
    p = run(
        "fuse",
        str(d / "recording.jsonl"),
        "--poses",
        str(d / "poses.json"),
        "--frame",
        "r1",
        "-o",
        str(d / "fused.csv"),
    )
    assert p.returncode == 0, p.stderr
    assert "covariance repairs" in p.stdout and "late" in p.stdout
    assert "unfed for over 0.3 s" in p.stdout
    p = run(
        "evaluate",
        "--truth",
        str(d / "truth.csv"),
        "--truth-poses",
        str(d / "poses.json"),
        "--tracks",
        str(d / "fused.csv"),
        "--json",
    )
    r = json.loads(p.stdout)
    assert r["mota"] > 0.7 and r["motp_m"] < 0.2
    args = ["fuse", str(d / "recording.jsonl"), "--poses", str(d / "poses.json"), "--frame", "r1"]
    p = run(*args, "-o", str(d / "far.csv"), "--boundary", "100,100 101,100 101,101")
    assert p.returncode == 0, p.stderr
    assert "outside the boundary" in p.stdout
    assert len((d / "far.csv").read_text().strip().splitlines()) == 1  # the header alone
    p = run(*args, "-o", str(d / "bad.csv"), "--boundary", "1,2 3")
    assert p.returncode != 0 and "--boundary" in p.stderr
    p = run(*args, "-o", str(d / "plain.csv"))  # the check is off by default
    assert p.returncode == 0, p.stderr
    assert "taken off by the consistency check 0 (0 coasting, 0 joined another)" in p.stdout
    # the report filters' counts are the library's on the same recording
    from oracle_radar.io.poses import read_poses
    from oracle_radar.io.recording import read_recording

    _, center = fuse_messages(
        read_recording(d / "recording.jsonl"),
        read_poses(d / "poses.json").relative_to("r1"),
        FusionConfig(),
    )
    st = center.stats
    assert f"wall images not reported {st.mirrored}" in p.stdout
    assert f"one radar's newcomers held back {st.newcomers}" in p.stdout
    assert f"new tracks reported under an ended track's id {st.stitched}" in p.stdout
    p = run(*args, "-o", str(d / "own-ids.csv"), "--stitch", "0")
    assert p.returncode == 0, p.stderr
    assert "ended track's id" not in p.stdout
    p = run(*args, "-o", str(d / "bad-stitch.csv"), "--stitch", "-1")
    assert p.returncode != 0 and "stitch_s" in p.stderr
    p = run(*args, "-o", str(d / "checked.csv"), "--consistency-check")
    assert p.returncode == 0, p.stderr
    assert "taken off by the consistency check" in p.stdout
    assert "outside the shared area" in p.stdout
    p = run(*args, "-o", str(d / "all.csv"), "--no-shared-area")
    assert p.returncode == 0, p.stderr
    assert "outside the shared area" not in p.stdout
    assert len((d / "all.csv").read_text().splitlines()) >= len(
        (d / "fused.csv").read_text().splitlines()
    )
    p = run(*args, "-o", str(d / "unfed.csv"), "--report-unfed", "--fixed-gates")
    assert p.returncode == 0, p.stderr
    assert "unfed for over" not in p.stdout
    assert len((d / "unfed.csv").read_text().splitlines()) >= len(
        (d / "fused.csv").read_text().splitlines()
    )
    p = run(
        "fuse",
        str(d / "recording.jsonl"),
        "--poses",
        str(d / "poses.json"),
        "--radars",
        "r1,r9",
        "-o",
        str(d / "x.csv"),
    )
    assert p.returncode != 0


def test_cli_fuse_max_latency_decides_what_is_late(tmp_path) -> None:
    """``oracle fuse --max-latency S``: track sets that arrived (``rx``) 0.25 s after their
    slot are late with the default 0.1 s and fused with 0.4 s, as ``FusionConfig``'s
    ``max_latency_s`` makes them in the API; a negative or NaN value is refused."""
    from oracle_radar.io.poses import read_poses
    from oracle_radar.io.recording import read_recording, write_recording
    from oracle_radar.io.tables import read_fused

    d = tmp_path
    p = run_oracle("simulate", "--people", "2", "--duration", "8", "--seed", "5", "-o", str(d))
    assert p.returncode == 0, p.stderr
    msgs = read_recording(d / "recording.jsonl")
    slow = [m.replace(rx=m.rx + 0.25) if m.radar == "r2" and m.frame % 10 == 3 else m for m in msgs]
    slow.sort(key=lambda m: m.rx)
    write_recording(d / "slow.jsonl", slow)
    poses = read_poses(d / "poses.json")
    args = ["fuse", str(d / "slow.jsonl"), "--poses", str(d / "poses.json")]
    for lat in (None, 0.4):
        extra = () if lat is None else ("--max-latency", str(lat))
        p = run_oracle(*args, *extra, "-o", str(d / "f.csv"))
        assert p.returncode == 0, p.stderr
        cfg = FusionConfig() if lat is None else FusionConfig(max_latency_s=lat)
        want, center = fuse_messages(slow, poses.poses, cfg)
        late = int(p.stdout.split("dropped: late ")[1].split(",")[0])
        assert late == center.stats.late
        assert (late > 5) == (lat is None) and (late == 0) == (lat is not None)
        # each radar's latest arrival after its slot's end, recomputed from rx and t
        waits: dict[str, float] = {}
        for m in slow:
            w = m.rx - center.tau(center.slot_of(m.t))
            waits[m.radar] = max(w, waits.get(m.radar, -np.inf))
        line = next(x for x in p.stdout.splitlines() if x.startswith("latest arrival"))
        shown = dict(re.findall(r"(r\d) (-?[\d.]+) s", line))
        assert shown == {r: f"{w:.3f}" for r, w in sorted(waits.items())}
        assert waits.pop("r2") > 0.2 and max(waits.values()) < 0.1  # r2's the late ones
        assert f"fused {lat or 0.1:g} s after its end" in line
        got, ref = read_fused(d / "f.csv"), slots_to_table(want)
        assert np.array_equal(got.ids, ref.ids) and np.allclose(got.xy, ref.xy, atol=1e-4)
    for bad in ("-0.1", "nan"):
        p = run_oracle(*args, "--max-latency", bad, "-o", str(d / "x.csv"))
        assert p.returncode != 0 and "--max-latency" in p.stderr.strip().splitlines()[-1]
    with pytest.raises(ValueError, match="max_latency_s"):
        FusionConfig(max_latency_s=float("inf"))


def test_cli_fuse_replays_pose_changes_in_the_frame_of_its_poses(tmp_path) -> None:
    """``oracle fuse --pose-changes``: the changes (in the frame of ``--poses``, here the
    world) are applied from their slots, also when ``--frame`` fuses in a radar's frame."""
    from oracle_radar.io.poses import PoseChange, read_poses
    from oracle_radar.io.recording import read_recording
    from oracle_radar.io.tables import read_fused

    d = tmp_path
    p = run_oracle("simulate", "--people", "2", "--duration", "8", "--seed", "5", "-o", str(d))
    assert p.returncode == 0, p.stderr
    world = read_poses(d / "poses.json")
    moved = world.poses["r2"].compose(Pose2D(0.2, -0.1, np.radians(4.0)))
    change = PoseChange.from_values(50, "r2", moved.x_m, moved.y_m, moved.theta_deg)
    (d / "c.jsonl").write_text(json.dumps(change.to_dict()) + "\n")
    args = ["fuse", str(d / "recording.jsonl"), "--poses", str(d / "poses.json")]
    p = run_oracle(
        *args, "--frame", "r1", "--pose-changes", str(d / "c.jsonl"), "-o", str(d / "f.csv")
    )
    assert p.returncode == 0, p.stderr
    assert "pose changes applied 1" in p.stdout
    rel = world.relative_to("r1")
    into_r1 = world.poses["r1"].inverse()
    want, _ = fuse_messages(
        read_recording(d / "recording.jsonl"), rel.poses,
        pose_changes=[PoseChange(50, "r2", into_r1.compose(change.pose))],
    )  # fmt: skip
    got, ref = read_fused(d / "f.csv"), slots_to_table(want)
    assert np.array_equal(got.ids, ref.ids) and np.allclose(
        got.xy, ref.xy, atol=5.1e-5
    )  # 4 decimals
    plain, _ = fuse_messages(read_recording(d / "recording.jsonl"), rel.poses)
    assert not (len(plain) == len(want) and _table_equal(slots_to_table(plain), ref))
    (d / "bad.jsonl").write_text(json.dumps({**change.to_dict(), "radar": "r9"}) + "\n")
    p = run_oracle(*args, "--pose-changes", str(d / "bad.jsonl"), "-o", str(d / "x.csv"))
    assert p.returncode != 0 and "r9" in p.stderr and "bad.jsonl" in p.stderr


def test_a_radar_that_stops_does_not_disturb_the_others() -> None:
    """One radar goes silent half-way: the person stays tracked by the other two with the
    same central id, and nothing is counted as bad input."""
    from oracle_radar.sim.simulate import Scenario, simulate

    sim = simulate(Scenario(setup=1, trajectory="free", n_people=1, duration_s=20, seed=5))
    poses = sim.poses.relative_to("r1")
    keep = ("r1", "r2", "r3")
    msgs = [m for m in sim.messages if m.radar in keep and not (m.radar == "r2" and m.t > 10)]
    slots, center = fuse_messages(msgs, {k: poses.poses[k] for k in keep})
    late = [s for s in slots if s.t > 12]
    assert sum(len(s.ids) == 1 for s in late) > 0.9 * len(late)
    ids_after = {int(i) for s in late for i in s.ids}
    assert len(ids_after) == 1
    assert center.stats.bad_tracks == 0 and center.stats.malformed == 0


def _walkers(offsets_by_radar, n_slots=45, v=(1.0, 0.0)):
    """Messages of radars (same pose) tracking people at y offsets (metres), or ``(x, y)``
    offsets, walking at ``v``: ``{radar: [(track id, offset, first slot, last slot), ...]}``."""
    C = np.diag([0.05**2, 0.05**2, 0.2**2, 0.2**2])
    msgs = []
    for k in range(n_slots):
        for r, (name, tracks) in enumerate(sorted(offsets_by_radar.items())):
            t = (k + 0.3 + 0.2 * r) * T
            live = [(i, p) for i, p, a, b in tracks if a <= k <= b]
            xy = [(0.0, p) if np.ndim(p) == 0 else p for _i, p in live]
            states = np.array([[x + v[0] * t, y, v[0], v[1]] for x, y in xy]).reshape(-1, 4)
            msgs.append(
                RadarMessage.with_tracks(
                    name, t, [i for i, _ in live], states, np.repeat(C[None], len(live), 0)
                )
            )
    return msgs


def _confirmed_counts(msgs, paper: bool = False, **cfg) -> list[int]:
    poses = {m.radar: Pose2D() for m in msgs}
    config = FusionConfig.paper(slot_s=T, **cfg) if paper else FusionConfig(slot_s=T, **cfg)
    slots, _ = fuse_messages(msgs, poses, config)
    return [len(s.ids) for s in slots]


@pytest.mark.parametrize("paper", [False, True], ids=["gnn-suppress", "paper-merge"])
def test_two_people_a_radar_resolves_are_not_merged(paper: bool) -> None:
    """Two people 0.3 m apart (closer than the merge / suppression distance): radar a tracks
    both, radar b sees one blob between them. Both people must stay reported; without the
    veto the merge rule (paper) or the suppression of the younger (gnn) would leave one."""
    msgs = _walkers({"a": [(1, 0.0, 0, 99), (2, 0.3, 0, 99)], "b": [(1, 0.15, 0, 99)]})
    counts = _confirmed_counts(msgs, paper)
    assert counts[5:] == [2] * len(counts[5:])
    assert _confirmed_counts(msgs, paper, merge_veto=False)[-1] == 1


def test_one_person_two_radars_see_apart_is_reported_once() -> None:
    """Radars a and b see one person 0.25 m apart (a bias each), each track far outside the
    other's gate: two central tracks start, but only the older is reported while they stay
    together (gnn), and the paper's merge leaves one track too."""
    msgs = _walkers({"a": [(1, 0.0, 0, 99)], "b": [(1, 0.25, 0, 99)]})
    assert max(_confirmed_counts(msgs, gate=5.0, absorb_gate=5.0)[5:]) == 1
    assert max(_confirmed_counts(msgs, True, gate=5.0, absorb_gate=5.0)[5:]) == 1
    assert (
        max(_confirmed_counts(msgs, gate=5.0, absorb_gate=5.0, suppress_distance_m=None)[5:]) == 2
    )


def test_a_radar_duplicate_track_starts_no_central_track() -> None:
    """Radar b briefly tracks one person twice (ids 2 and 7, 5 cm apart, for 6 slots):
    the leftover is inside the gate of the confirmed central track and starts nothing."""
    msgs = _walkers({"a": [(1, 0.0, 0, 99)], "b": [(2, 0.0, 0, 99), (7, 0.05, 15, 20)]})
    assert max(_confirmed_counts(msgs)[5:]) == 1
    assert max(_confirmed_counts(msgs, absorb_gate=None)[5:]) == 2


def test_a_second_person_two_radars_resolve_beside_a_track_starts_one() -> None:
    """Two people start side by side (0.25 m apart): for 10 slots radars a and b each see
    one blob, so one central track holds both. Then each radar resolves the second person
    (a new track of each, where the two agree). The new tracks lie inside the absorb gate of
    the central track, but each radar feeds that track with its other track, so they are a
    second person: a second central track starts. Absorbed, one track would stay."""
    msgs = _walkers(
        {"a": [(1, 0.0, 0, 99), (2, 0.25, 10, 99)], "b": [(1, 0.0, 0, 99), (2, 0.25, 10, 99)]}
    )
    counts = _confirmed_counts(msgs)[14:]
    assert counts == [2] * len(counts)
    assert max(_confirmed_counts(msgs, second_person_gate=None)) == 1


def test_a_newcomer_only_one_radar_sees_beside_a_person_is_held_back() -> None:
    """Radar a splits its person in two for 21 slots (1.4 s): a second track 0.6 m to the
    side, outside the absorb gate, so a second central track starts. Radars b and c see one
    person. With ``newcomer_s`` 2 s the young track that only radar a feeds, within 1 m of
    the older one that b and c (two witnesses) feed, is never reported; without the rule
    it is, from its first slot on. With one witness (radar b alone) the rule does not
    hold it back while radar a feeds it: two radars cannot tell a split from a second
    person one of them misses."""
    person = [(1, 0.0, 0, 99)]
    split = {"a": [(1, 0.0, 0, 99), (5, 0.6, 15, 35)], "b": person, "c": person}
    held = _confirmed_counts(_walkers(split), newcomer_s=2.0)
    assert held[1:] == [1] * len(held[1:])
    # (slot k of the messages is output k + 1)
    counts = _confirmed_counts(_walkers(split), newcomer_s=None)
    assert counts[16:37] == [2] * 21 and counts[-1] == 1
    del split["c"]
    one_witness = _confirmed_counts(_walkers(split), newcomer_s=2.0)
    without = _confirmed_counts(_walkers(split), newcomer_s=None)
    assert one_witness[:37] == without[:37]  # while radar a feeds it
    assert (
        _confirmed_counts(_walkers(split), newcomer_s=2.0, newcomer_witnesses=1)[16:37] == [1] * 21
    )


def test_a_newcomer_two_radars_see_or_that_stays_is_reported() -> None:
    """A second person 0.6 m beside the first from slot 15: seen by radars a and b, they
    are reported as soon as both feed them (radar b's track joins a slot later); seen by
    radar a only, with b and c seeing the first person, they are reported once they have
    lived ``newcomer_s`` (1 s: 15 slots), with the id they were tracked with."""
    two = [(1, 0.0, 0, 99), (5, 0.6, 15, 99)]
    both = _walkers({"a": two, "b": two, "c": [(1, 0.0, 0, 99)]})
    counts = _confirmed_counts(both, newcomer_s=1.0)
    assert counts[17:] == [2] * len(counts[17:])
    one = _walkers({"a": two, "b": [(1, 0.0, 0, 99)], "c": [(1, 0.0, 0, 99)]})
    poses = {"a": Pose2D(), "b": Pose2D(), "c": Pose2D()}
    slots, center = fuse_messages(one, poses, FusionConfig(slot_s=T, newcomer_s=1.0))
    counts = [len(s.ids) for s in slots]
    first = next(k for k, n in enumerate(counts) if n == 2)
    assert 15 + 14 <= first <= 15 + 17 and counts[first:] == [2] * len(counts[first:])
    assert center.stats.started == 2 and center.stats.newcomers >= 14


def test_a_track_no_radar_feeds_is_not_reported_after_unfed_report_s() -> None:
    """Radar a loses its person for 6 frames (0.4 s) and finds them again with the same
    track id. The central track is reported while its prediction is fresh (up to 0.3 s),
    then hidden, and reported again with its id when the radar feeds it; it never ends.
    With ``unfed_report_s`` None the bare prediction is reported throughout."""
    msgs = _walkers({"a": [(1, 0.0, 0, 20), (1, 0.0, 27, 99)]})
    poses = {"a": Pose2D()}
    slots, _ = fuse_messages(msgs, poses, FusionConfig(slot_s=T))
    ids = [tuple(s.ids) for s in slots]
    first = ids[1]
    assert len(first) == 1
    gap = [k for k, i in enumerate(ids) if not i and 1 < k < len(ids) - 1]
    # unfed for 5 and 6 slots (0.33 and 0.4 s): hidden; 1-4 slots (<= 0.27 s): reported
    assert gap == [26, 27]
    assert all(i == first for k, i in enumerate(ids) if k >= 1 and k not in gap)
    slots, _ = fuse_messages(msgs, poses, FusionConfig(slot_s=T, unfed_report_s=None))
    assert all(tuple(s.ids) == first for s in slots[1:])


@pytest.mark.parametrize(
    ("kw", "what"),
    [
        ({"gate_slot_s": 0.0}, "gate_slot_s"),
        ({"gate_floor": -1.0}, "gate_floor"),
        ({"unfed_report_s": -0.1}, "unfed_report_s"),
        ({"newcomer_s": -1.0}, "newcomer_s"),
        ({"newcomer_distance_m": 0.0}, "newcomer_distance_m"),
        ({"newcomer_witnesses": -1}, "newcomer_witnesses"),
        ({"confirm_m": 3, "confirm_n": 2}, "confirm_m"),
    ],
)
def test_bad_settings_are_refused_by_name(kw, what) -> None:
    with pytest.raises(ValueError, match=what):
        FusionConfig(slot_s=T, **kw)


def test_the_gates_shrink_in_long_slots_down_to_a_floor() -> None:
    """T_c <= 0.1 s keeps A_th 50 and the absorb gate 50; longer slots scale both by
    0.1 s / T_c, but never so far that A_th drops below 24 (from 5 T_s on both by 24 / 50);
    the paper's mode keeps its A_th 18 everywhere."""
    poses = {"a": Pose2D()}
    for slot_s, gate, absorb in [
        (1 / 15, 50, 50),
        (0.1, 50, 50),
        (0.2, 25, 25),
        (1 / 3, 24, 24),
        (2 / 3, 24, 24),
        (5 / 3, 24, 24),
    ]:
        c = FusionCenter(poses, FusionConfig(slot_s=slot_s))
        assert (c.gate, c.absorb_gate) == pytest.approx((gate, absorb))
        p = FusionCenter(poses, FusionConfig.paper(slot_s=slot_s))
        assert (p.gate, p.absorb_gate) == (18.0, 18.0)
    c = FusionCenter(poses, FusionConfig(slot_s=2 / 3, gate_slot_s=None))
    assert (c.gate, c.absorb_gate) == (50.0, 50.0)
    c = FusionCenter(poses, FusionConfig(slot_s=2 / 3, gate_floor=12.0))
    assert (c.gate, c.absorb_gate) == pytest.approx((12.0, 12.0))
    # a wider A_th is held at the floor by a smaller factor, which the absorb gate shares
    c = FusionCenter(poses, FusionConfig(slot_s=2 / 3, gate=80.0))
    assert (c.gate, c.absorb_gate) == pytest.approx((24.0, 15.0))


def test_slots_shorter_than_the_frames_do_not_starve_confirmation() -> None:
    """One radar at 15 Hz, T_c = T_s / 5: four slots in five get no track set. Those carry
    no evidence, so with 2-of-3 confirmation the person's central track is confirmed and
    kept; counting them as misses (m/n over slots) would never confirm it."""
    msgs = _walkers({"a": [(1, 0.0, 0, 99)]}, n_slots=45)
    poses = {"a": Pose2D()}

    def counts(**kw):
        cfg = FusionConfig(slot_s=T / 5, confirm_m=2, confirm_n=3, **kw)
        slots, _ = fuse_messages(msgs, poses, cfg)
        return np.array([len(s.ids) for s in slots])

    c = counts()
    assert (c[20:-10] == 1).all()
    assert counts(skip_empty_slots=False).max() == 0


def test_a_radar_swapping_its_ids_does_not_drag_the_central_tracks() -> None:
    """Two people walk abreast 0.25 m apart; radar a swaps its two track ids between them
    at slot 20 (a per-radar identity switch), radar b does not. Re-solving the association
    every slot ("gnn") follows the people; keeping
    previous pairs while they stay inside the gate (the paper's order) fuses a's tracks
    into the wrong central tracks and drags them off their lanes."""
    msgs = _walkers(
        {
            "a": [(1, 0.0, 0, 19), (2, 0.25, 0, 19), (1, 0.25, 20, 99), (2, 0.0, 20, 99)],
            "b": [(5, 0.0, 0, 99), (6, 0.25, 0, 99)],
        }
    )
    poses = {"a": Pose2D(), "b": Pose2D()}

    def lane_error(paper: bool = False, **kw) -> float:
        cfg = FusionConfig.paper(slot_s=T, **kw) if paper else FusionConfig(slot_s=T, **kw)
        slots, _ = fuse_messages(msgs, poses, cfg)
        err = 0.0
        for s in slots[22:40]:
            for y in s.states[:, 1]:
                err = max(err, min(abs(y - 0.0), abs(y - 0.25)))
        return err

    assert lane_error() < 0.03
    assert lane_error(paper=True) > 0.06


def test_boundary_drops_a_ghost_behind_the_wall_and_keeps_the_id_of_who_steps_out() -> None:
    """Radar a tracks a person (y = 0) and a wall ghost (y = 3, beyond the wall at y = 2);
    radar b the person only. With the room as the boundary only the person is reported;
    the room's notch (1 < x < 2 for y < 0.5) hides the person for a while, and the same
    central id comes back: the track was kept, only not reported."""
    msgs = _walkers({"a": [(1, 0.0, 0, 99), (5, 3.0, 0, 99)], "b": [(1, 0.0, 0, 99)]})
    room = ((-1, -1), (1, -1), (1, 0.5), (2, 0.5), (2, -1), (10, -1), (10, 2), (-1, 2))
    poses = {"a": Pose2D(), "b": Pose2D()}
    plain, _ = fuse_messages(msgs, poses, FusionConfig(slot_s=T))
    slots, center = fuse_messages(msgs, poses, FusionConfig(slot_s=T, boundary=room))
    assert max(len(s.ids) for s in plain) == 2
    rows = [(s.t, i, x) for s in slots for i, x in zip(s.ids, s.states, strict=True)]
    assert rows and all(x[1] < 1.0 for _t, _i, x in rows)  # no ghost
    assert len({i for _t, i, _x in rows}) == 1  # one id, before and after the notch
    xs = np.array([x[0] for _t, _i, x in rows])
    assert xs.min() < 1.0 and xs.max() > 2.0 and not np.any((xs > 1.1) & (xs < 1.9))
    assert center.stats.outside > 0


def test_inside_polygon_matches_matplotlib(rng) -> None:
    from matplotlib.path import Path

    from oracle_radar.fusion.region import as_polygon, inside

    for _ in range(20):
        k = int(rng.integers(3, 12))
        ang = np.sort(rng.uniform(0, 2 * np.pi, k))
        poly = rng.uniform(0.5, 3.0, (k, 1)) * np.column_stack([np.cos(ang), np.sin(ang)])
        pts = rng.uniform(-3.5, 3.5, (400, 2))
        np.testing.assert_array_equal(
            inside(pts, as_polygon(poly)), Path(poly).contains_points(pts)
        )
    for bad in ([(0, 0), (1, 1)], [(0, 0), (1, 1), (2, 2)], [(0, 0), (1, np.nan), (1, 1)]):
        with pytest.raises(ValueError, match="boundary"):
            FusionConfig(boundary=bad)


def test_distance_to_a_polygon_is_the_nearest_point_of_its_edges(rng) -> None:
    """Polygon.distance against the nearest of 2000 points spaced along each edge (a
    brute-force oracle, within the spacing), and 0 on a vertex."""
    from oracle_radar.fusion.region import Polygon

    for _ in range(10):
        k = int(rng.integers(3, 9))
        ang = np.sort(rng.uniform(0, 2 * np.pi, k))
        poly = rng.uniform(0.5, 3.0, (k, 1)) * np.column_stack([np.cos(ang), np.sin(ang)])
        s = np.linspace(0.0, 1.0, 2000)[:, None, None]
        dense = (poly + s * (np.roll(poly, -1, axis=0) - poly)).reshape(-1, 2)
        pts = rng.uniform(-3.5, 3.5, (200, 2))
        brute = np.linalg.norm(pts[:, None] - dense[None], axis=2).min(axis=1)
        got = Polygon(poly).distance(pts)
        assert np.all(got <= brute + 1e-12) and np.all(brute - got <= 6.0 / 2000)
        assert Polygon(poly).distance(poly[:1]) == pytest.approx([0.0], abs=1e-12)


def _lane_errors(slots, lanes) -> np.ndarray:
    """For each lane (y), the distance to the nearest reported track, per slot."""
    return np.array(
        [[np.min(np.abs(s.states[:, 1] - y), initial=np.inf) for y in lanes] for s in slots]
    )


def _three_abreast(n_slots: int) -> list[RadarMessage]:
    """Three people abreast at y = 0, 0.7, 1.4 seen by radars a, b, c, each resolving a
    different pair and blurring the other two into one track between them."""
    return _walkers(
        {
            "a": [(1, 0.0, 0, 99), (2, 0.7, 0, 99)],
            "b": [(1, 0.0, 0, 99), (2, 1.05, 0, 99)],
            "c": [(1, 1.4, 0, 99), (2, 0.35, 0, 99)],
        },
        n_slots=n_slots,
    )


def test_two_radars_that_disagree_on_a_central_track_see_two_people() -> None:
    """Three people walk abreast at y = 0, 0.7, 1.4. Radar a resolves the first two; b sees
    the first and a blob of the other two (1.05); c sees the third and a blob of the first
    two (0.35). Without the consistency check b's blob and a's second track share one
    central track, which sits between the second and the third person; with it the
    disagreement (0.35 m on 5 cm stds) takes b's blob off after ``consistency_slots`` slots
    and each person has a track on their lane."""
    msgs = _three_abreast(60)
    poses = {r: Pose2D() for r in "abc"}
    lanes = (0.0, 0.7, 1.4)
    slots, center = fuse_messages(msgs, poses, FusionConfig(slot_s=T, consistency_gate=CHECK))
    assert _lane_errors(slots[-15:], lanes).max() < 0.05
    assert center.stats.ejected > 0 and center.stats.ejected_coasting == 0
    plain, _ = fuse_messages(msgs, poses, FusionConfig(slot_s=T, consistency_gate=None))
    assert _lane_errors(plain[-15:], lanes).max() > 0.2


def test_a_radar_track_that_coasts_off_is_taken_off_and_starts_nothing() -> None:
    """One person (y = 0) seen by radars a and b. From slot 20 b's track loses its person
    and coasts away sideways (0.1 m per slot) with a growing covariance. It is taken off
    the central track once it disagrees for ``consistency_slots`` slots, and it starts no
    central track of its own; a track with a steady covariance (a second person stepping
    away slowly, 0.03 m per slot) does start one."""
    msgs = _walkers({"a": [(1, 0.0, 0, 99)], "b": [(1, 0.0, 0, 99)]}, n_slots=40)
    poses = {"a": Pose2D(), "b": Pose2D()}

    def drifting(step: float, grow: float) -> list[RadarMessage]:
        out = []
        for msg in msgs:
            k = int(msg.t / T)
            if msg.radar == "b" and k >= 20:
                x = msg.states.copy()
                x[:, 1] += step * (k - 19)
                msg = RadarMessage.with_tracks(
                    "b", msg.t, msg.track_ids, x, msg.covs * grow ** (k - 19)
                )
            out.append(msg)
        return out

    coast, center = fuse_messages(
        drifting(0.1, 1.25), poses, FusionConfig(slot_s=T, consistency_gate=CHECK)
    )
    assert center.stats.ejected_coasting > 0
    assert max(len(s.ids) for s in coast) == 1
    walk, center = fuse_messages(
        drifting(0.03, 1.0), poses, FusionConfig(slot_s=T, consistency_gate=CHECK)
    )
    assert center.stats.ejected > 0 and center.stats.ejected_coasting == 0
    assert max(len(s.ids) for s in walk) == 2


def test_a_radar_track_that_moves_to_the_next_person_joins_that_persons_track() -> None:
    """Two people, at y = 0 (radars a and e, 5 cm stds) and y = 1 (radars c and d, 12 cm).
    Radar b (12 cm) tracks the first; from slot 20 its track slides to the second at 2 cm
    per slot, reaching it at slot 69 (a radar's track moving from one person to the next).
    The consistency check takes it off the first central track while it is still nearer
    that one in cost; it then joins the second person's central track, whose members agree
    with it, and no third central track starts. Without the join it starts one, a
    duplicate of the second person reported beside the true one."""
    base = _walkers(
        {r: [(1, 0.0 if r in "abe" else 1.0, 0, 99)] for r in "abcde"},
        n_slots=100,
    )
    msgs = []
    for msg in base:
        k = round(msg.t / T - 0.3 - 0.2 * "abcde".index(msg.radar))
        x, C = msg.states.copy(), msg.covs.copy()
        if msg.radar in "bcd":
            C[:, :2, :2] *= (0.12 / 0.05) ** 2
        if msg.radar == "b" and k >= 20:
            x[:, 1] = min(1.0, 0.02 * (k - 19))
        msgs.append(RadarMessage.with_tracks(msg.radar, msg.t, msg.track_ids, x, C))
    poses = {r: Pose2D() for r in "abcde"}
    slots, center = fuse_messages(msgs, poses, FusionConfig(slot_s=T, consistency_gate=CHECK))
    assert center.stats.rejoined == 1
    assert center.stats.started == 2
    assert max(len(s.ids) for s in slots) == 2
    assert _lane_errors(slots[-15:], (0.0, 1.0)).max() < 0.05


def test_a_track_only_one_radar_sees_outside_the_shared_area_is_not_reported() -> None:
    """Radars a and b track a person walking along y = 0; b loses them at slot 30 (x = 2 m)
    and a alone follows them on, out of the area the two ever shared. From slot 10 a also
    tracks a ghost at y = -3 (a wall reflection), 3 m outside that area: it is tracked but
    never reported. The person stays reported all along (two radars have fed their track),
    and with ``shared_margin_m=None`` the ghost is reported too."""
    msgs = _walkers({"a": [(1, 0.0, 0, 99), (2, -3.0, 10, 99)], "b": [(1, 0.0, 0, 30)]}, 60)
    poses = {"a": Pose2D(), "b": Pose2D()}
    slots, center = fuse_messages(msgs, poses, FusionConfig(slot_s=T))
    errs = _lane_errors(slots[5:], (0.0, -3.0))
    assert errs[:, 0].max() < 0.05  # the person, also beyond x = 2 m
    assert (errs[:, 1] > 2).all()  # never the ghost
    assert center.stats.outside_shared > 40
    assert 1 in center.tracks.id and 2 in center.tracks.id  # the ghost is still tracked
    plain, _ = fuse_messages(msgs, poses, FusionConfig(slot_s=T, shared_margin_m=None))
    assert _lane_errors(plain[-10:], (-3.0,)).max() < 0.05


def test_long_slots_take_a_disagreeing_track_off_after_fewer_slots() -> None:
    """The three people abreast of the test above, fused in slots of 10 radar frames (0.67
    s): a disagreement must last ``consistency_min_slots`` (3) slots, 2 s, not
    ``consistency_slots`` (6), 4 s; with ``consistency_s`` long enough to ask for all 6,
    nothing is taken off in the 3.3 s of the walk. In radar-frame slots both ask for 6."""
    msgs = _three_abreast(50)
    poses = {r: Pose2D() for r in "abc"}
    _, center = fuse_messages(msgs, poses, FusionConfig(slot_s=10 * T, consistency_gate=CHECK))
    assert center.consistency.strike_n == 3 and center.stats.ejected > 0
    _, center = fuse_messages(
        msgs, poses, FusionConfig(slot_s=10 * T, consistency_gate=CHECK, consistency_s=10.0)
    )
    assert center.consistency.strike_n == 6 and center.stats.ejected == 0
    for slot_s in (T, T / 5):
        check = FusionCenter({"a": Pose2D()}, FusionConfig(slot_s=slot_s, consistency_gate=CHECK))
        assert check.consistency.strike_n == 6


def test_fusing_real_bristol_radars_with_static_clutter_dropped(shared_data, tmp_path) -> None:
    """Real radars, two people, no ground truth. With their zero-doppler points kept every
    static reflector 'side' and 'top' see becomes a track, and the fused output holds 5 or
    more tracks at a time; by default their zero-doppler bin is dropped (no radar that
    removes static clutter reports points there) and it holds 1-3 at most times. `oracle fuse` says
    which radars' bin it dropped, or with --keep-static which radars' points are mostly
    static; with --static-doppler given, neither."""
    from oracle_radar.bench.realdata import fuse_real
    from oracle_radar.io.poses import read_poses

    path = shared_data / "bristol" / "two-people-Jun-05-16-07-02.jsonl.gz"
    poses = read_poses(shared_data / "bristol" / "poses-configured.json")
    kept = fuse_real(path, poses, keep_static=True)["fused"]
    default = fuse_real(path, poses)
    removed = default["fused"]
    assert kept["median_concurrent"] >= 5
    assert 1 <= removed["median_concurrent"] <= 3
    assert removed["tracks"] < kept["tracks"]
    assert set(default["zero_doppler_dropped"]) == {"ori", "side", "top"}

    short = shared_data / "bristol" / "two-people-Apr-13-18-40-14.jsonl.gz"
    args = ("fuse", str(short), "--poses", str(shared_data / "bristol" / "poses-configured.json"))

    def notes(*extra):
        p = run_oracle(*args, "-o", str(tmp_path / "a.csv"), *extra)
        assert p.returncode == 0, p.stderr
        return [line for line in p.stderr.splitlines() if "zero doppler" in line]

    for got, word in ((notes(), "dropped"), (notes("--keep-static"), "kept")):
        assert len(got) == 3 and all(word in n for n in got)
        assert {n.split("radar ")[1].split("'")[0] for n in got} == {"ori", "side", "top"}
    assert notes("--static-doppler", "0") == []


def test_a_radar_that_never_fed_two_tracks_does_not_veto_their_suppression() -> None:
    """Two radars see one person 0.2 m apart from the first slot; a third radar sees no
    one. Only the older of the two central tracks is reported, from the first slots on: a
    radar that never fed either (its last-fed slot is -1) is no radar that fed both."""
    poses = {"a": Pose2D(), "b": Pose2D(3.0, 0.0, 0.5), "c": Pose2D(0.0, 4.0, 2.0)}
    c = FusionCenter(poses, FusionConfig(slot_s=T), t0=0.0)
    C = np.diag([1e-4, 1e-4, 0.01, 0.01])
    for k in range(1, 30):
        for name, dx in (("a", 0.0), ("b", 0.2)):
            x = poses[name].inverse().apply_points(np.array([[1.0 + dx, 2.0]]))[0]
            c.push(_track(name, k * T - 0.01, 1, np.array([*x, 0.0, 0.0]), C))
    out = c.flush()
    assert c.stats.started == 2 and c.stats.late == 0
    assert all(len(o.ids) <= 1 for o in out) and sum(len(o.ids) for o in out) > 20


def test_a_moved_radar_given_its_new_pose_is_fused_as_before_it_moved() -> None:
    """r3 turned 15 deg and shifted 0.4 m 6 s into a walk: fused with its old pose the
    tracks degrade; with ``set_pose`` from the move's slot on (its memories forgotten) they
    are as good as the unmoved walk's; an offline run given the same change at the same slot
    equals the live one."""
    from oracle_radar.bench.watch import moved_after
    from oracle_radar.io.poses import PoseChange
    from oracle_radar.metrics.evaluate import evaluate_in_world
    from oracle_radar.sim.simulate import Scenario, simulate

    sim = simulate(Scenario(setup=1, trajectory="free", n_people=2, duration_s=20, seed=4))
    poses = sim.poses.relative_to("r1")
    move = Pose2D(0.4, 0.0, np.radians(15.0))
    t_move = sim.messages[0].t + 6.0
    msgs = moved_after(sim.messages, "r3", move, t_move)
    cfg = FusionConfig(slot_s=T)

    def score(slots):
        return evaluate_in_world(sim.truth, sim.poses.poses["r1"], slots_to_table(slots))

    still, _ = fuse_messages(sim.messages, poses, cfg)
    stale, _ = fuse_messages(msgs, poses, cfg)
    # live: the center is told of the new pose when the clock reaches the move
    t0 = min(m.t for m in msgs) - T
    live = FusionCenter(poses, cfg, t0=t0)
    out, told = [], False
    for m in sorted(msgs, key=lambda m: m.rx):
        if not told and m.rx >= t_move:
            slot = live.set_pose("r3", poses.poses["r3"].compose(move))
            told = True
        out += live.step(m.rx)
        live.push(m)
    out += live.flush()
    assert live.stats.pose_changes == 1
    assert live.pose_log == [PoseChange(slot, "r3", poses.poses["r3"].compose(move))]
    a, b, c = score(still).mota, score(stale).mota, score(out).mota
    assert b < a - 0.05, (a, b)  # the stale pose costs
    assert c > a - 0.01, (a, c)  # the new pose gives it back
    replay, off = fuse_messages(msgs, poses, cfg, t0=t0, pose_changes=live.pose_log)
    assert off.stats.pose_changes == 1
    assert _table_equal(slots_to_table(out), slots_to_table(replay))


def test_a_pose_change_forgets_that_radars_memories_only() -> None:
    sim, poses = _sim_messages(duration=4.0)
    center = FusionCenter(poses, FusionConfig(slot_s=T))
    for m in sorted(sim.messages, key=lambda m: m.t)[:40]:
        center.push(m)
    center.step(max(m.t for m in sim.messages[:40]) - 2 * T)
    radars = set((center.memory.key >> 32).tolist())
    assert {0, 2} <= radars
    before = {
        k: t
        for k, t in zip(center.memory.key.tolist(), center.memory.fused_t.tolist(), strict=True)
    }
    m = center.set_pose("r3", Pose2D(1.0, 2.0, 0.5))
    assert m == center.m
    center.step(center.tau(m) + center.config.max_latency_s)
    # r3's memories are only those its tracks of slot m made; the others' were kept
    r3 = (center.memory.key >> 32) == 2
    assert (center.memory.fused_t[r3] == center.tau(m)).all()
    others = {k for k in before if k >> 32 != 2}
    assert others <= set(center.memory.key.tolist())
    assert any(k >> 32 == 2 and t < center.tau(m) for k, t in before.items())
    assert center.poses["r3"] == Pose2D(1.0, 2.0, 0.5)
    with pytest.raises(ValueError, match="unknown radar 'r9'"):
        center.set_pose("r9", Pose2D(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="not finite"):
        center.set_pose("r2", Pose2D(np.nan, 0.0, 0.0))


@pytest.mark.parametrize("association", ["gnn", "paper"])
def test_the_compiled_fusion_is_the_numpy_fusion_to_the_bit(monkeypatch, association) -> None:
    """The compiled sensor-to-center fusion (kernels.fuse_and_remember) against the NumPy
    path it stands in for (taken when a repair is due; here forced for every slot): the same
    central tracks, states and covariances, bit for bit, and the same counters."""
    from oracle_radar.fusion import kernels

    sim, poses = _sim_messages(seed=4, n=3, duration=10.0)
    cfg = FusionConfig(slot_s=1 / 15, association=association)
    fast, c_fast = fuse_messages(sim.messages, poses, cfg)
    real = kernels.fuse_and_remember
    calls = []

    def numpy_path(*args):
        calls.append(real(*(a.copy() if hasattr(a, "copy") else a for a in args))[0])
        return -1, 0, False

    monkeypatch.setattr(kernels, "fuse_and_remember", numpy_path)
    slow, c_slow = fuse_messages(sim.messages, poses, cfg)
    assert len(calls) > 100 and sum(n > 0 for n in calls) > 0.9 * len(calls)
    assert len(fast) == len(slow)
    for a, b in zip(fast, slow, strict=True):
        assert a.t == b.t and np.array_equal(a.ids, b.ids)
        assert np.array_equal(a.states, b.states) and np.array_equal(a.covs, b.covs)
    assert c_fast.repairs.as_dict() == c_slow.repairs.as_dict()
    assert c_fast.stats == c_slow.stats


def _seen_by(radars: dict[str, Pose2D], people, n_slots: int) -> list[RadarMessage]:
    """Track sets of radars (poses in the central frame) that see people given as
    ``(track id, radars that see them, first slot, last slot, position at t, velocity)``
    (positions and velocities as functions of time, central frame)."""
    C = np.diag([0.05**2, 0.05**2, 0.1**2, 0.1**2])
    msgs = []
    for k in range(n_slots):
        for r, (name, pose) in enumerate(sorted(radars.items())):
            t = (k + 0.3 + 0.2 * r) * T
            inv = pose.inverse()
            live = [(i, f(t), v(t)) for i, who, a, b, f, v in people if name in who and a <= k <= b]
            states = np.array([inv.apply_states(np.r_[p, w]) for _i, p, w in live]).reshape(-1, 4)
            covs = np.repeat(pose.inverse().apply_covs(C)[None], len(live), 0)
            msgs.append(RadarMessage.with_tracks(name, t, [i for i, *_ in live], states, covs))
    return msgs


def test_a_wall_reflection_both_radars_see_is_not_reported_nor_widens_the_shared_area() -> None:
    """A person walks along the left wall (x = 0) of a room; two radars in the room see
    them, and from 2 s on both also see their mirror image across the wall (x = -1), which
    moves with them. Two radars agree on the image, so only geometry tells it: after
    mirror_s (0.5 s) it is not reported, and its places never join the area the radars
    share. With the rule off it is reported throughout."""
    radars = {"a": Pose2D(3.0, 0.05, 0.0), "b": Pose2D.from_deg(6.0, 2.0, 90.0)}
    walk = lambda t: np.array([1.0, 1.0 + 0.6 * t])  # noqa: E731
    image = lambda t: np.array([-1.0, 1.0 + 0.6 * t])  # noqa: E731
    up = lambda t: np.array([0.0, 0.6])  # noqa: E731
    msgs = _seen_by(radars, [(1, "ab", 0, 89, walk, up), (2, "ab", 30, 89, image, up)], 90)
    slots, center = fuse_messages(msgs, radars, FusionConfig(slot_s=T))
    lanes = _lane_errors_x(slots, (1.0, -1.0))
    assert (lanes[1:, 0] < 0.05).all()  # the person, always (from the first slot with data)
    assert (lanes[45:, 1] > 1.0).all()  # not the image, from half a second after it began
    assert center.stats.mirrored > 30
    from oracle_radar.fusion.kernels import outside_by

    assert outside_by(center.shared_area.hull.equations, np.array([[-1.0, 3.0]]))[0] > 0.5
    plain, _ = fuse_messages(msgs, radars, FusionConfig(slot_s=T, mirror_s=None))
    assert (_lane_errors_x(plain, (-1.0,))[40:, 0] < 0.05).all()


def test_two_people_abreast_between_radars_on_both_sides_are_both_reported() -> None:
    """Two people walk abreast 2 m apart, the second's track 2 s younger: their bisector
    is a line each is the other's mirror image across, with a mirrored velocity; but
    radars stand on both sides of it, so it is no wall, and both are reported."""
    radars = {"a": Pose2D(3.0, 0.05, 0.0), "b": Pose2D.from_deg(3.0, 3.95, 180.0)}
    low = lambda t: np.array([0.5 + 0.8 * t, 1.0])  # noqa: E731
    high = lambda t: np.array([0.5 + 0.8 * t, 3.0])  # noqa: E731
    v = lambda t: np.array([0.8, 0.0])  # noqa: E731
    msgs = _seen_by(radars, [(1, "ab", 0, 89, low, v), (2, "ab", 30, 89, high, v)], 90)
    slots, center = fuse_messages(msgs, radars, FusionConfig(slot_s=T))
    assert [len(s.ids) for s in slots[35:]] == [2] * len(slots[35:])
    assert center.stats.mirrored == 0


def _lane_errors_x(slots, lanes) -> np.ndarray:
    """Per slot and lane x, the distance of the nearest reported track's x (inf if none)."""
    return np.array(
        [
            [np.min(np.abs(s.states[:, 0] - x)) if len(s.ids) else np.inf for x in lanes]
            for s in slots
        ]
    )


def _reported_ids(msgs, **cfg):
    poses = {m.radar: Pose2D() for m in msgs}
    slots, center = fuse_messages(msgs, poses, FusionConfig(slot_s=T, **cfg))
    return [s.ids.tolist() for s in slots], center


def test_a_person_whose_track_ended_is_reported_again_under_their_id() -> None:
    """Radar a loses its person for 24 frames (1.6 s, longer than the 0.7 s after which the
    center ends a track no radar feeds) and finds them again as a new track where they have
    walked to (1.3 m on). The center starts a second central track; it is reported under
    the first one's id (``stitch_s``), and under its own without the rule. A new track 5 m
    to the side, further than the person could have walked (1 m + 1.5 m/s), keeps its own."""
    back = _walkers({"a": [(1, 0.0, 0, 20), (2, 0.0, 45, 79)]}, n_slots=80)
    ids, center = _reported_ids(back)
    shown = {i for s in ids for i in s}
    assert center.stats.started == 2 and center.stats.stitched == 1
    assert len(shown) == 1 and ids[50] == ids[5]
    ids, center = _reported_ids(back, stitch_s=None)
    assert center.stats.started == 2 and center.stats.stitched == 0
    assert len({i for s in ids for i in s}) == 2
    far = _walkers({"a": [(1, 0.0, 0, 20), (2, 5.0, 45, 79)]}, n_slots=80)
    ids, center = _reported_ids(far)
    assert center.stats.stitched == 0 and len({i for s in ids for i in s}) == 2
    # longer gone than stitch_s: a new id
    ids, center = _reported_ids(back, stitch_s=1.0)
    assert center.stats.stitched == 0 and len({i for s in ids for i in s}) == 2


def test_two_people_lost_at_once_take_their_own_ids_back_nearest_first() -> None:
    """Two people 2 m apart, both lost by radar a for 1.6 s and found again as new tracks:
    each new track is reported under the id of the person nearest to it, not crossed."""
    msgs = _walkers(
        {"a": [(1, 0.0, 0, 20), (2, 2.0, 0, 20), (8, 2.0, 45, 79), (9, 0.0, 45, 79)]},
        n_slots=80,
    )
    slots, center = fuse_messages(msgs, {"a": Pose2D()}, FusionConfig(slot_s=T))
    assert center.stats.started == 4 and center.stats.stitched == 2

    def by_y(slot):
        return dict(zip(np.round(slot.states[:, 1]).tolist(), slot.ids.tolist(), strict=True))

    assert by_y(slots[5]) == by_y(slots[60]) and len(by_y(slots[60])) == 2


def test_a_track_held_back_keeps_its_id_unless_stitch_hidden_gives_it_away() -> None:
    """The ids rule alone (:class:`Stitch`) on four slots: track 1 is reported, then held
    back by a filter (still tracked), while track 2 is first reported 0.3 m away; then both
    are reported. By default a held-back track's id is not given away: 2 keeps its own and
    1 takes its own back. With ``deleted_only`` off, 2 takes up 1's id, and 1 comes back
    under a new one (an unused central id, counted as renamed): never two tracks under one
    id."""
    from types import SimpleNamespace

    from oracle_radar.fusion.report import Stitch
    from oracle_radar.fusion.slot import FusionStats

    def run(deleted_only):
        fc = SimpleNamespace(next_id=3, stats=FusionStats(), tracks=SimpleNamespace())
        fc.tracks.id = np.array([1, 2])
        stitch = Stitch(5.0, 1.0, 1.5, deleted_only)
        x = np.array([[0.0, 0, 0, 0], [0.3, 0, 0, 0]])
        out = [
            stitch(fc, 0.0, np.array([1]), x[:1]).tolist(),
            stitch(fc, 0.1, np.zeros(0, dtype=np.int64), x[:0]).tolist(),
            stitch(fc, 0.2, np.array([2]), x[1:]).tolist(),
            stitch(fc, 0.3, np.array([1, 2]), x).tolist(),
            stitch(fc, 0.4, np.array([1, 2]), x).tolist(),
        ]
        return out, fc

    out, fc = run(True)
    assert out == [[1], [], [2], [1, 2], [1, 2]]
    assert fc.stats.stitched == 0 and fc.stats.stitch_renamed == 0 and fc.next_id == 3
    out, fc = run(False)
    assert out == [[1], [], [1], [3, 1], [3, 1]]
    assert fc.stats.stitched == 1 and fc.stats.stitch_renamed == 1 and fc.next_id == 4


def test_a_bounce_between_two_people_that_one_radar_tracks_is_not_reported() -> None:
    """Two people 0.8 m apart, 3 m in front of radars a and b. From slot 10 radar a also
    tracks the bounce between them: half the path a -> P -> Q -> a away (3.43 m), between
    their directions. Held from ``bounce_s`` (0.1 s: 2 slots) on, it is never reported
    after its second slot; with ``bounce_s`` None it is reported throughout. A person a
    alone sees in front of the two (0.6 m nearer), or one both radars see where the bounce
    would be, is reported."""
    P, Q = (-0.4, 3.0), (0.4, 3.0)
    R = (2 * np.hypot(0.4, 3.0) + 0.8) / 2
    people = [(1, P, 0, 99), (2, Q, 0, 99)]

    def counts(third, both=False, **cfg):
        a = [*people, (9, third, 10, 99)]
        msgs = _walkers({"a": a, "b": a if both else people}, v=(0.0, 0.0))
        poses = {"a": Pose2D(), "b": Pose2D()}
        slots, center = fuse_messages(msgs, poses, FusionConfig(slot_s=T, **cfg))
        return [len(s.ids) for s in slots], center

    ghost, center = counts((0.0, R))
    # (slot k of the messages is output k + 1)
    assert ghost[12:] == [2] * len(ghost[12:]) and max(ghost) <= 3
    assert center.stats.bounces >= len(ghost) - 13
    assert counts((0.0, R), bounce_s=None)[0][12:] == [3] * len(ghost[12:])
    front, center = counts((0.0, 2.4))
    assert front[12:] == [3] * len(front[12:]) and center.stats.bounces == 0
    assert counts((0.0, R), both=True)[0][12:] == [3] * len(ghost[12:])
