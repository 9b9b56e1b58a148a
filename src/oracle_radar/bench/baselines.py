"""Peer baselines fed the same sensor tracks and poses as the fusion center.

- ``naive``: what people write first. Per slot, the latest track set of each radar is mapped
  to the common frame (no prediction, no covariances); the tracks are merged radar after
  radar by nearest neighbour within a gate (at most one track per radar in a group; the
  group's position is the mean); output ids are kept by nearest-neighbour matching with the
  previous slot's output.
- ``stonesoup``: Stone Soup's own pipeline. Every radar frame's track set becomes one scan of
  Gaussian detections through ``Tracks2GaussianDetectionFeeder`` (each detection carries the
  track's full state covariance as its measurement noise), fed, in timestamp order, to a
  ``MultiTargetTracker`` with a constant-velocity Kalman predictor and updater, a
  Mahalanobis ``DistanceHypothesiser``, ``GNNWith2DAssignment`` and a
  ``MultiMeasurementInitiator``. This is sequential track-as-measurement fusion: the
  correlation of a sensor track with its own past is ignored (the double counting ORACLE's
  decorrelation removes). Stone Soup is an optional extra (``pip install
  'oracle-radar[bench]'``).
- ``stonesoup-chernoff``: the same pipeline in Stone Soup's track-fusion configuration:
  its ``ChernoffUpdater`` fuses each sensor track into the prediction by covariance
  intersection (weight ``omega``), which never counts a correlated track twice.

Both are scored on the fusion center's slot grid (tau_m = tau_0 + m T_c, tau_0 one slot
before the first timestamp): each output track's state is reported at every slot time.
Both read the messages in timestamp order, so unlike the fusion center they never see a
late message (an advantage to them).
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Iterable, Mapping

import numpy as np

from oracle_radar.association.assignment import assign
from oracle_radar.io.recording import RadarMessage
from oracle_radar.io.tables import TrackTable
from oracle_radar.models.pose import Pose2D

BASELINES = ("naive", "stonesoup", "stonesoup-chernoff")

#: Stone Soup settings chosen by `oracle bench tune-baselines` on the tuning sequences (not
#: the benchmark's): a squared-Mahalanobis gate of 400 (the fusion center's 18 makes Stone
#: Soup start a duplicate track whenever a second radar's track of the person arrives: its
#: tracks are over-confident because sensor tracks are counted as independent measurements).
STONESOUP_DEFAULTS = {"q_accel": 1.5, "gate": 400.0, "min_points": 3, "delete_after_s": 0.7}
#: Stone Soup in its track-fusion configuration (``ChernoffUpdater``: covariance
#: intersection of the prediction and each sensor track, so no track counts twice), its
#: settings chosen on the protocol's tune split (`oracle bench tune-baselines --split tune`).
CHERNOFF_DEFAULTS = {"q_accel": 1.5, "gate": 50.0, "min_points": 3, "delete_after_s": 0.7,
                     "omega": 0.5}  # fmt: skip
NAIVE_DEFAULTS = {"merge_gate_m": 0.5, "id_gate_m": 1.0}


def _prepare(messages: Iterable[RadarMessage], poses: Mapping[str, Pose2D]) -> list[RadarMessage]:
    return sorted(
        (m for m in messages if m.has_tracks and m.radar in poses),
        key=lambda m: m.t,
    )


def _table(rows: list[tuple[float, int, np.ndarray]]) -> TrackTable:
    if not rows:
        return TrackTable.empty(with_velocity=True)
    t = np.array([r[0] for r in rows])
    ids = np.array([r[1] for r in rows], dtype=np.int64)
    x = np.array([r[2] for r in rows], dtype=float).reshape(-1, 4)
    return TrackTable(t, ids, x[:, :2], x[:, 2:4])


def fuse_naive(
    messages: Iterable[RadarMessage],
    poses: Mapping[str, Pose2D],
    slot_s: float,
    *,
    merge_gate_m: float = NAIVE_DEFAULTS["merge_gate_m"],
    id_gate_m: float = NAIVE_DEFAULTS["id_gate_m"],
) -> TrackTable:
    """Nearest-neighbour merging of the radars' tracks per slot (see the module text)."""
    msgs = _prepare(messages, poses)
    if not msgs:
        return TrackTable.empty(with_velocity=True)
    t0 = msgs[0].t - slot_s
    slot_of = np.ceil((np.array([m.t for m in msgs]) - t0) / slot_s - 1e-9).astype(int)
    rows: list[tuple[float, int, np.ndarray]] = []
    prev_xy = np.zeros((0, 2))
    prev_ids = np.zeros(0, dtype=np.int64)
    next_id = 1
    i = 0
    while i < len(msgs):
        k = slot_of[i]
        latest: dict[str, RadarMessage] = {}
        while i < len(msgs) and slot_of[i] == k:
            latest[msgs[i].radar] = msgs[i]
            i += 1
        groups: list[list[np.ndarray]] = []
        for radar in sorted(latest):
            m = latest[radar]
            if not m.n_tracks:
                continue
            x = poses[radar].apply_states(m.states)
            if groups:
                centres = np.array([np.mean(g, axis=0)[:2] for g in groups])
                d = np.linalg.norm(x[:, None, :2] - centres[None], axis=2)
                r, c = assign(d, merge_gate_m)
            else:
                r = c = np.zeros(0, dtype=int)
            for a, b in zip(r, c, strict=True):
                groups[b].append(x[a])
            for a in np.setdiff1d(np.arange(len(x)), r):
                groups.append([x[a]])
        xs = np.array([np.mean(g, axis=0) for g in groups]).reshape(-1, 4)
        ids = np.zeros(len(xs), dtype=np.int64)
        if len(xs) and len(prev_xy):
            d = np.linalg.norm(xs[:, None, :2] - prev_xy[None], axis=2)
            r, c = assign(d, id_gate_m)
            ids[r] = prev_ids[c]
        for j in np.flatnonzero(ids == 0):
            ids[j] = next_id
            next_id += 1
        tau = t0 + k * slot_s
        rows += [(tau, int(ids[j]), xs[j]) for j in range(len(xs))]
        prev_xy, prev_ids = xs[:, :2], ids
    return _table(rows)


# Stone Soup's CV state is [x, vx, y, vy]; ours is [x, y, vx, vy].
_TO_SS = np.array([0, 2, 1, 3])
_EPOCH = _dt.datetime(2000, 1, 1)


def _stamp(t: float) -> _dt.datetime:
    return _EPOCH + _dt.timedelta(seconds=float(t))


def _seconds(ts: _dt.datetime) -> float:
    return (ts - _EPOCH).total_seconds()


def stonesoup_tracker(
    scans: Iterable,
    *,
    q_accel: float = STONESOUP_DEFAULTS["q_accel"],
    gate: float = STONESOUP_DEFAULTS["gate"],
    min_points: int = STONESOUP_DEFAULTS["min_points"],
    delete_after_s: float = STONESOUP_DEFAULTS["delete_after_s"],
    omega: float | None = None,
):
    """A Stone Soup ``MultiTargetTracker`` over ``scans`` (``(datetime, set of Track)``),
    with the settings of the module text. ``gate`` is on the squared Mahalanobis distance,
    as the fusion center's A_th. ``omega``: Stone Soup's ``ChernoffUpdater`` with this
    weight instead of its Kalman updater (track-to-track fusion by covariance
    intersection)."""
    try:
        from stonesoup.dataassociator.neighbour import GNNWith2DAssignment
        from stonesoup.deleter.time import UpdateTimeDeleter
        from stonesoup.feeder.track import Tracks2GaussianDetectionFeeder
        from stonesoup.hypothesiser.distance import DistanceHypothesiser
        from stonesoup.initiator.simple import MultiMeasurementInitiator
        from stonesoup.measures import Mahalanobis
        from stonesoup.models.transition.linear import (
            CombinedLinearGaussianTransitionModel,
            ConstantVelocity,
        )
        from stonesoup.predictor.kalman import KalmanPredictor
        from stonesoup.tracker.simple import MultiTargetTracker
        from stonesoup.types.state import GaussianState
        from stonesoup.updater.chernoff import ChernoffUpdater
        from stonesoup.updater.kalman import KalmanUpdater
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError(
            "the Stone Soup baseline needs Stone Soup: pip install '.[bench]' in the "
            "oracle-radar folder"
        ) from e

    transition = CombinedLinearGaussianTransitionModel(
        [ConstantVelocity(q_accel), ConstantVelocity(q_accel)]
    )
    predictor = KalmanPredictor(transition)
    if omega is None:
        updater = KalmanUpdater(measurement_model=None)
    else:
        updater = ChernoffUpdater(measurement_model=None, omega=omega)
    hypothesiser = DistanceHypothesiser(
        predictor, updater, measure=Mahalanobis(), missed_distance=float(np.sqrt(gate))
    )
    associator = GNNWith2DAssignment(hypothesiser)
    deleter = UpdateTimeDeleter(_dt.timedelta(seconds=delete_after_s))
    initiator = MultiMeasurementInitiator(
        prior_state=GaussianState(np.zeros((4, 1)), np.diag([1.0, 4.0, 1.0, 4.0])),
        deleter=deleter,
        data_associator=associator,
        updater=updater,
        min_points=min_points,
    )
    return MultiTargetTracker(
        initiator=initiator,
        deleter=deleter,
        detector=Tracks2GaussianDetectionFeeder(scans),
        data_associator=associator,
        updater=updater,
    )


def stonesoup_scans(messages: Iterable[RadarMessage], poses: Mapping[str, Pose2D]):
    """Each radar frame's track set, in the common frame and Stone Soup's state order, as
    ``(datetime, set of Track)`` (the input of ``Tracks2GaussianDetectionFeeder``)."""
    from stonesoup.types.state import GaussianState
    from stonesoup.types.track import Track

    for m in _prepare(messages, poses):
        ts = _stamp(m.t)
        x = poses[m.radar].apply_states(m.states)[:, _TO_SS]
        P = poses[m.radar].apply_covs(m.covs)[:, _TO_SS][:, :, _TO_SS]
        yield (
            ts,
            {
                Track([GaussianState(x[j][:, None], P[j], ts)], id=f"{m.radar}:{m.track_ids[j]}")
                for j in range(m.n_tracks)
            },
        )


def fuse_stonesoup(
    messages: Iterable[RadarMessage], poses: Mapping[str, Pose2D], slot_s: float, **kw
) -> TrackTable:
    """Stone Soup's GNN tracker on the radars' tracks, reported on the slot grid."""
    msgs = _prepare(messages, poses)
    if not msgs:
        return TrackTable.empty(with_velocity=True)
    t0 = msgs[0].t - slot_s
    tracker = stonesoup_tracker(stonesoup_scans(msgs, poses), **kw)
    ids: dict[str, int] = {}
    rows: list[tuple[float, int, np.ndarray]] = []
    k = 1  # next slot to report
    last: dict[str, tuple[float, np.ndarray]] = {}

    def report_until(t: float) -> None:
        nonlocal k
        while t0 + k * slot_s < t - 1e-9:
            tau = t0 + k * slot_s
            for tid, (ts, x) in last.items():
                if ts <= tau + 1e-9:
                    dt = tau - ts
                    rows.append(
                        (tau, ids[tid], np.array([x[0] + dt * x[1], x[2] + dt * x[3], x[1], x[3]]))
                    )
            k += 1

    for time, tracks in tracker:
        t = _seconds(time)
        report_until(t)
        last = {}
        for tr in tracks:
            if tr.id not in ids:
                ids[tr.id] = len(ids) + 1
            st = tr.state
            last[tr.id] = (_seconds(st.timestamp), np.asarray(st.state_vector, float).ravel())
    report_until(msgs[-1].t + slot_s)
    return _table(rows)


def fuse_baseline(
    name: str,
    messages: Iterable[RadarMessage],
    poses: Mapping[str, Pose2D],
    slot_s: float,
    **settings,
) -> TrackTable:
    if name == "naive":
        return fuse_naive(messages, poses, slot_s, **settings)
    if name == "stonesoup":
        return fuse_stonesoup(messages, poses, slot_s, **settings)
    if name == "stonesoup-chernoff":
        return fuse_stonesoup(messages, poses, slot_s, **{**CHERNOFF_DEFAULTS, **settings})
    raise ValueError(f"unknown baseline {name!r} (known: {', '.join(BASELINES)})")


# --------------------------------------------------------------------------- tuning

#: Settings tried by `oracle bench tune-baselines`.
TUNING_GRID = {
    "stonesoup": [
        {"gate": g, "delete_after_s": d}
        for g in (18.0, 50.0, 100.0, 200.0, 400.0, 800.0)
        for d in (0.3, 0.7)
    ],
    "naive": [{"merge_gate_m": g} for g in (0.3, 0.5, 0.8)],
    "stonesoup-chernoff": [
        {"gate": g, "omega": w} for g in (18.0, 50.0, 200.0) for w in (0.3, 0.5, 0.7)
    ],
}


def tuning_dataset(people: int = 3, duration_s: float = 40.0, rep: int = 0):
    """12 sequences (2 setups x 6 kinds) of ``people`` people with seeds ``(5 + rep) * 1000``
    and up, disjoint from the benchmark's (which take their thousands from 0 up, one per
    repetition of its cells: 0 and 1)."""
    import itertools

    from oracle_radar.sim.people import TRAJECTORY_KINDS
    from oracle_radar.sim.simulate import Scenario

    return [
        Scenario(
            setup=s,
            trajectory=k,
            n_people=people,
            duration_s=duration_s,
            seed=1000 * (5 + rep) + 100 * s + 10 * people + TRAJECTORY_KINDS.index(k),
        )
        for s, k in itertools.product((1, 2), TRAJECTORY_KINDS)
    ]


def tuning_inputs(scenario):
    """One tuning sequence as the tuning tables use it: the simulation, poses of r1-r3 in
    r1's frame, their messages and the median frame period."""
    from oracle_radar.calibration.calibrator import median_frame_period
    from oracle_radar.sim.cache import cached_simulate

    sim = cached_simulate(scenario)
    combo = ("r1", "r2", "r3")
    poses = {r: p for r, p in sim.poses.relative_to("r1").poses.items() if r in combo}
    msgs = [m for m in sim.messages if m.radar in combo]
    return sim, poses, msgs, median_frame_period(msgs)


def _tune_one(scenario) -> list[tuple[str, int, float, float, float]]:
    from oracle_radar.metrics.evaluate import evaluate_in_world

    sim, poses, msgs, T = tuning_inputs(scenario)
    out = []
    for name, grid in TUNING_GRID.items():
        for i, kw in enumerate(grid):
            tab = fuse_baseline(name, msgs, poses, T, **kw)
            r = evaluate_in_world(sim.truth, sim.poses.poses["r1"], tab)
            out.append((name, i, r.mota, r.motp_m, r.idf1))
    return out


def tune_baselines(workers: int = 1, people: int = 3, split: str | None = None) -> list[dict]:
    """Every setting of :data:`TUNING_GRID` on :func:`tuning_dataset` (radars r1-r3, true
    poses), or with ``split`` on that split's sequences of ``people`` people of the
    protocol's real variant in the paper's two setups (``split="tune"``: the 12 the
    baselines' defaults are chosen on): mean MOTA / MOTP / IDF1 per setting."""
    from oracle_radar.bench.parallel import flat_map

    if split is None:
        seqs = tuning_dataset(people)
    else:
        from oracle_radar.bench.splits import split_scenarios

        seqs = split_scenarios(split, people=(people,), setups=(1, 2), variants=("real",))
    rows = flat_map(_tune_one, seqs, workers, progress="sequences")
    out = []
    for name, grid in TUNING_GRID.items():
        for i, kw in enumerate(grid):
            sel = np.array([r[2:] for r in rows if r[0] == name and r[1] == i], dtype=float)
            out.append(
                {
                    "baseline": name,
                    "settings": kw,
                    "mota": float(100 * sel[:, 0].mean()),
                    "motp_m": float(np.nanmean(sel[:, 1])),
                    "idf1": float(100 * np.nanmean(sel[:, 2])),
                    "runs": len(sel),
                }
            )
    return out
