"""Metrics: parity with py-motmetrics (the independent oracle), calibration-error property."""

from __future__ import annotations

import motmetrics as mm
import numpy as np
import pytest

from oracle_radar.io.poses import PoseSet
from oracle_radar.io.tables import TrackTable
from oracle_radar.metrics.calibration import pose_errors
from oracle_radar.metrics.clear import Frame, clear_mot, evaluate_tables, interpolate_truth
from oracle_radar.models.pose import Pose2D


def _random_scene(seed: int, n_frames: int = 60) -> list[Frame]:
    """People moving randomly, hypotheses that follow them with noise, drop out, swap ids
    and add clutter."""
    rng = np.random.default_rng(seed)
    n_obj = int(rng.integers(1, 6))
    pos = rng.uniform(0, 5, (n_obj, 2))
    hyp_of = np.arange(n_obj) + 100
    next_h = 200
    frames = []
    for k in range(n_frames):
        pos += rng.normal(0, 0.05, pos.shape)
        present = rng.random(n_obj) > 0.1
        oids = np.flatnonzero(present) + 1
        oxy = pos[present]
        if rng.random() < 0.05:  # an id switch or a new fragment
            i = rng.integers(n_obj)
            hyp_of[i] = next_h
            next_h += 1
        if rng.random() < 0.05 and n_obj > 1:
            i, j = rng.choice(n_obj, 2, replace=False)
            hyp_of[[i, j]] = hyp_of[[j, i]]
        seen = rng.random(n_obj) > 0.15
        hids = list(hyp_of[seen])
        hxy = list(pos[seen] + rng.normal(0, 0.2, (int(seen.sum()), 2)))
        for _ in range(rng.poisson(0.5)):
            hids.append(next_h)
            next_h += 1
            hxy.append(rng.uniform(0, 5, 2))
        frames.append(
            Frame(float(k), oids, oxy, np.array(hids, dtype=int), np.array(hxy).reshape(-1, 2))
        )
    return frames


@pytest.mark.parametrize("seed", range(25))
def test_parity_with_py_motmetrics(seed) -> None:
    """Oracle: py-motmetrics' MOTAccumulator on the same frames with Euclidean distances
    (nan beyond the 0.5 m gate). Tolerance 1e-9; counts exactly."""
    frames = _random_scene(seed)
    ours = clear_mot(frames, max_distance_m=0.5)
    acc = mm.MOTAccumulator(auto_id=True)
    for f in frames:
        D = (
            np.linalg.norm(f.truth_xy[:, None] - f.hyp_xy[None], axis=-1)
            if len(f.truth_ids) and len(f.hyp_ids)
            else np.zeros((len(f.truth_ids), len(f.hyp_ids)))
        )
        acc.update(f.truth_ids, f.hyp_ids, np.where(D <= 0.5, D, np.nan))
    ref = (
        mm.metrics.create()
        .compute(
            acc,
            metrics=[
                "mota",
                "motp",
                "num_switches",
                "num_misses",
                "num_false_positives",
                "num_objects",
                "num_matches",
                "idf1",
                "idtp",
                "mostly_tracked",
            ],
            name="x",
        )
        .iloc[0]
    )
    assert ours.mota == pytest.approx(ref["mota"], abs=1e-9)
    assert ours.motp_m == pytest.approx(ref["motp"], abs=1e-9)
    assert ours.idf1 == pytest.approx(ref["idf1"], abs=1e-9)
    assert ours.num_switches == ref["num_switches"]
    assert ours.num_misses == ref["num_misses"]
    assert ours.num_false_positives == ref["num_false_positives"]
    assert ours.num_objects == ref["num_objects"]
    # py-motmetrics counts switch events apart from matches; ours counts every correspondence
    assert ours.num_matches == ref["num_matches"] + ref["num_switches"]
    assert ours.idtp == ref["idtp"]
    assert ours.mostly_tracked == ref["mostly_tracked"]


def test_perfect_tracks_score_one() -> None:
    t = np.repeat(np.arange(100) * 0.02, 2)
    ids = np.tile([1, 2], 100)
    xy = np.column_stack([t, ids.astype(float)])
    truth = TrackTable(t, ids, xy)
    every5 = np.repeat(np.arange(100) % 5 == 0, 2)  # a slot every 0.1 s, both people
    tracks = TrackTable(t[every5], ids[every5] + 10, xy[every5], np.zeros((every5.sum(), 2)))
    r = evaluate_tables(truth, tracks)
    assert r.mota == 1.0 and r.motp_m == pytest.approx(0.0, abs=1e-12)


def test_empty_slots_count_as_misses() -> None:
    """A slot with no row in the fused table is still a frame: its people are misses."""
    t = np.arange(0, 1.0001, 0.02)
    truth = TrackTable(t, np.ones(len(t), dtype=int), np.zeros((len(t), 2)))
    slots = np.arange(0, 1.0001, 0.1)
    keep = slots < 0.5
    tracks = TrackTable(
        slots[keep],
        np.ones(keep.sum(), dtype=int),
        np.zeros((keep.sum(), 2)),
        np.zeros((keep.sum(), 2)),
    )
    r = evaluate_tables(truth, tracks)
    assert r.num_frames == 11 and r.num_misses == 6


def test_interpolate_truth_is_linear() -> None:
    truth = TrackTable(np.array([0.0, 0.02]), np.array([1, 1]), np.array([[0.0, 0.0], [1.0, 2.0]]))
    ((ids, xy),) = interpolate_truth(truth, np.array([0.005]))
    np.testing.assert_allclose(xy, [[0.25, 0.5]])
    ((ids, xy),) = interpolate_truth(truth, np.array([0.5]))
    assert len(ids) == 0  # outside the truth's span


def test_pose_errors_invariant_to_global_rigid_motion(rng) -> None:
    """Property: moving the whole true scene rigidly does not change calibration errors."""
    truth = PoseSet({f"r{i}": Pose2D(*rng.uniform(-3, 3, 2), rng.uniform(-3, 3)) for i in range(4)})
    est_rel = truth.relative_to("r0")
    noisy = PoseSet(
        {
            k: Pose2D(p.x_m + 0.1, p.y_m - 0.05, p.theta_rad + 0.01) if k != "r0" else p
            for k, p in est_rel.poses.items()
        },
        reference="r0",
    )
    e1 = pose_errors(noisy, truth)
    g = Pose2D(10.0, -4.0, 2.0)
    moved = PoseSet({k: g.compose(p) for k, p in truth.poses.items()})
    e2 = pose_errors(noisy, moved)
    for k in e1:
        assert e1[k]["position_m"] == pytest.approx(e2[k]["position_m"], abs=1e-9)
        assert e1[k]["orientation_deg"] == pytest.approx(e2[k]["orientation_deg"], abs=1e-9)
    assert e1["r1"]["position_m"] == pytest.approx(np.hypot(0.1, 0.05))
    assert e1["r1"]["orientation_deg"] == pytest.approx(np.degrees(0.01))
