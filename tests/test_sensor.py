"""Per-radar tracker: clustering parity, m/n logic, ids, real data."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.cluster import DBSCAN

from oracle_radar.io.recording import iter_recording
from oracle_radar.sensor.clustering import DENSE_MAX_POINTS, dbscan
from oracle_radar.sensor.static import count_static, point_keys, repeated_share
from oracle_radar.sensor.tracker import RadarTracker, TrackerConfig, track_messages


def _same_partition(X, eps, a: np.ndarray, b: np.ndarray, core: np.ndarray) -> bool:
    """Same noise set, a bijection between the clusters of core points, and every border
    point in a cluster of one of its core neighbours. (A border point that touches two
    clusters belongs to either by definition: sklearn takes the first cluster that
    expands to it, ``dbscan`` the nearest core point.)"""
    if not np.array_equal(a == -1, b == -1):
        return False
    pairs = set(zip(a[core].tolist(), b[core].tolist(), strict=True))
    if not len(pairs) == len(set(a[core].tolist())) == len(set(b[core].tolist())):
        return False
    to_ours = dict((bb, aa) for aa, bb in pairs)
    for i in np.flatnonzero(~core & (a >= 0)):
        near = core & (np.linalg.norm(X - X[i], axis=1) <= eps)
        allowed = set(a[near].tolist())
        if a[i] not in allowed or to_ours[b[i]] not in allowed:
            return False
    return True


@pytest.mark.parametrize("n", [1, 5, 40, 120, DENSE_MAX_POINTS + 50])
def test_dbscan_matches_scikit_learn(n) -> None:
    """Oracle: sklearn.cluster.DBSCAN on the same seeded clouds (both code paths)."""
    for seed in range(40):
        rng = np.random.default_rng(seed)
        X = rng.uniform(0, 3 + n / 40, (n, 2 + seed % 2))
        for eps, ms in ((0.3, 3), (0.5, 5)):
            ours = dbscan(X, eps, ms)
            model = DBSCAN(eps=eps, min_samples=ms).fit(X)
            core = np.zeros(n, dtype=bool)
            core[model.core_sample_indices_] = True
            assert _same_partition(X, eps, ours, model.labels_, core), (seed, eps, ms)


def _person_points(rng, xy, n=12, spread=0.1):
    pts = np.zeros((n, 5))
    pts[:, :2] = xy + rng.normal(0, spread, (n, 2))
    return pts


def test_confirmation_needs_m_of_n_and_id_is_stable(rng) -> None:
    cfg = TrackerConfig(confirm_m=3, confirm_n=5)
    trk = RadarTracker("r", cfg)
    outs = []
    for k in range(8):
        t = k / 15
        outs.append(trk.step(t, _person_points(rng, np.array([0.5 * t, 3.0]))))
    assert [m.n_tracks for m in outs[:2]] == [0, 0]  # tentative for the first m - 1 hits
    assert all(m.n_tracks == 1 for m in outs[2:])
    assert len({int(m.track_ids[0]) for m in outs[2:]}) == 1
    np.testing.assert_allclose(outs[-1].states[0, :2], [0.5 * 7 / 15, 3.0], atol=0.15)
    assert outs[-1].covs.shape == (1, 4, 4)


def test_deletion_after_keep_window_and_fresh_ids(rng) -> None:
    cfg = TrackerConfig(confirm_m=2, confirm_n=3, keep_m=1, keep_n=5)
    trk = RadarTracker("r", cfg)
    k = 0
    for _ in range(6):
        trk.step(k / 15, _person_points(rng, np.array([0.0, 3.0])))
        k += 1
    first_id = int(trk.step(k / 15, _person_points(rng, np.array([0.0, 3.0]))).track_ids[0])
    k += 1
    counts = []
    for _ in range(6):  # person gone: coasts keep_n - 1 frames, then deleted
        counts.append(trk.step(k / 15, np.zeros((0, 5))).n_tracks)
        k += 1
    assert counts[:4] == [1, 1, 1, 1] and counts[-1] == 0
    for _ in range(3):  # the person comes back: a new track with a new id
        out = trk.step(k / 15, _person_points(rng, np.array([0.0, 3.0])))
        k += 1
    assert out.n_tracks == 1 and int(out.track_ids[0]) > first_id


def test_two_people_two_tracks_unique_ids(rng) -> None:
    trk = RadarTracker("r")
    seen: set[int] = set()
    for k in range(30):
        t = k / 15
        pts = np.vstack(
            [
                _person_points(rng, np.array([-1.0 + 0.3 * t, 3.0])),
                _person_points(rng, np.array([1.2, 4.0 - 0.3 * t])),
            ]
        )
        out = trk.step(t, pts)
        assert len(set(out.track_ids.tolist())) == out.n_tracks
        seen |= set(out.track_ids.tolist())
    assert out.n_tracks == 2 and len(seen) == 2
    # velocities are estimated
    v = out.states[np.argsort(out.states[:, 0]), 2:]
    np.testing.assert_allclose(v, [[0.3, 0.0], [0.0, -0.3]], atol=0.15)


def test_split_cluster_of_one_person_is_one_track(rng) -> None:
    """Two clusters 0.5 m apart (a person whose cloud splits) never make two tracks."""
    trk = RadarTracker("r", TrackerConfig(eps_m=0.2, refine_eps_m=None))
    for k in range(20):
        pts = np.vstack(
            [
                _person_points(rng, np.array([0.0, 3.0]), spread=0.03),
                _person_points(rng, np.array([0.45, 3.0]), spread=0.03),
            ]
        )
        out = trk.step(k / 15, pts)
    assert out.n_tracks == 1


def _converging_pair(rng, k):
    """Two people 1.6 m apart who close to 0.6 m and walk on side by side: at 0.6 m with
    0.15 m spread their clouds chain into one DBSCAN cluster (eps 0.4 m)."""
    gap = max(1.6 - 0.1 * k, 0.6)
    return np.vstack(
        [
            _person_points(rng, np.array([-gap / 2, 3.0 + 0.02 * k]), n=15, spread=0.15),
            _person_points(rng, np.array([gap / 2, 3.0 + 0.02 * k]), n=15, spread=0.15),
        ]
    )


@pytest.mark.parametrize("split", [True, False])
def test_side_by_side_people_keep_two_tracks_when_clusters_merge(rng, split) -> None:
    """Once two people are tracked apart, a cluster that holds both tracks' predictions is
    split between them: both tracks live on and stay on their people. Without the split the
    merged cluster feeds one track and the other dies (the reason the split exists)."""
    trk = RadarTracker("r", TrackerConfig(split_clusters=split))
    n_tracks = []
    for k in range(60):
        out = trk.step(k / 15, _converging_pair(rng, k))
        n_tracks.append(out.n_tracks)
    merged = trk._clusters(_converging_pair(rng, 59))[0]
    assert len(merged) == 1  # DBSCAN alone sees one cluster at 0.6 m
    if split:
        assert min(n_tracks[20:]) == 2
        x = np.sort(out.states[:, 0])
        np.testing.assert_allclose(x, [-0.3, 0.3], atol=0.12)
    else:
        assert n_tracks[-1] == 1


def test_split_pieces_are_flagged_and_carry_the_extra_measurement_noise(rng) -> None:
    """The pieces of a split cluster are flagged (a far third person is not), and their
    extra variance shows in the tracks: the same frames with ``split_sigma_m`` 0.3 leave a
    larger position covariance than with 0, and identical tracks before the first split."""
    frames = [_converging_pair(rng, k) for k in range(60)]
    far = _person_points(rng, np.array([3.0, 5.0]), n=15, spread=0.15)
    seeds = np.array([[-0.3, 3.0 + 0.02 * 59], [0.3, 3.0 + 0.02 * 59]])
    z, counts, flags = RadarTracker("r")._clusters(np.vstack([frames[-1], far]), seeds)
    assert len(z) == 3 and counts.sum() == 45
    np.testing.assert_array_equal(flags, np.linalg.norm(z - [3.0, 5.0], axis=1) > 1.0)
    outs = {}
    for sd in (0.0, 0.3):
        trk = RadarTracker("r", TrackerConfig(split_sigma_m=sd))
        outs[sd] = [trk.step(k / 15, f) for k, f in enumerate(frames)]
    same = [np.array_equal(a.covs, b.covs) for a, b in zip(outs[0.0], outs[0.3], strict=True)]
    first = same.index(False)
    assert 5 < first < 50  # the tracks confirm, then the clouds merge and split
    for a, b in zip(outs[0.0][first:], outs[0.3][first:], strict=True):
        assert a.n_tracks == b.n_tracks == 2
        assert np.all(
            np.trace(b.covs[:, :2, :2], axis1=1, axis2=2)
            > np.trace(a.covs[:, :2, :2], axis1=1, axis2=2)
        )


@pytest.mark.parametrize("refine", [None, 0.25])
def test_one_person_with_a_wide_cloud_is_never_split_into_two_tracks(rng, refine) -> None:
    """The split needs two confirmed tracks: a single person's wide cloud stays one track
    (with the finer clustering too: a piece near a track starts none)."""
    trk = RadarTracker("r", TrackerConfig(refine_eps_m=refine))
    for k in range(60):
        out = trk.step(k / 15, _person_points(rng, np.array([0.02 * k, 3.0]), n=30, spread=0.25))
        assert out.n_tracks <= 1
    assert out.n_tracks == 1


def _abreast(rng, k, gap=0.6):
    """Two people side by side from the first frame, ``gap`` apart, walking up together."""
    y = 3.0 + 0.03 * k
    return np.vstack(
        [
            _person_points(rng, np.array([-gap / 2, y]), n=15, spread=0.08),
            _person_points(rng, np.array([gap / 2, y]), n=15, spread=0.08),
        ]
    )


@pytest.mark.parametrize("refine", [None, 0.25])
def test_people_abreast_from_the_start_are_two_tracks_with_the_finer_clustering(
    rng, refine
) -> None:
    """Two people 0.6 m apart from the first frame are one DBSCAN cluster at 0.4 m, and
    with one track the split cannot divide it: one track between them. Clustered again at
    0.25 m, the wide cluster divides and each person has a track on them."""
    cfg = TrackerConfig(refine_eps_m=refine)
    trk = RadarTracker("r", cfg)
    off = RadarTracker("r", TrackerConfig(refine_eps_m=None))
    assert len(off._clusters(_abreast(rng, 0))[0]) == 1
    assert len(RadarTracker("r")._clusters(_abreast(rng, 0))[0]) == 2  # on by default
    for k in range(40):
        out = trk.step(k / 15, _abreast(rng, k))
    if refine is None:
        assert out.n_tracks == 1
        assert abs(out.states[0, 0]) < 0.2  # between the two, on neither
    else:
        assert out.n_tracks == 2
        np.testing.assert_allclose(np.sort(out.states[:, 0]), [-0.3, 0.3], atol=0.08)


def test_stacked_clouds_are_not_clustered_finer(rng) -> None:
    """A cloud that repeats most of the radar's previous cloud is several frames stacked
    into one (as the Bristol recordings are saved), its clusters drawn out along each walk:
    the tracker does not cluster it finer, and counts it. Two people abreast from the start,
    fed as stacks of the last 3 frames, stay one track between them (two from single
    frames); every stack after the first is counted, single frames never."""
    frames = [_abreast(rng, k) for k in range(42)]
    stacked, single = RadarTracker("r"), RadarTracker("r")
    for k in range(2, 42):
        out = stacked.step(k / 15, np.vstack(frames[k - 2 : k + 1]))
        one = single.step(k / 15, frames[k])
    assert stacked.stats_.stacked_clouds == 39 and single.stats_.stacked_clouds == 0
    assert out.n_tracks == 1 and one.n_tracks == 2


def test_repeated_share_counts_exact_repeats_only(rng) -> None:
    """Oracle: the share recomputed by hand on a cloud half of which is the previous cloud's
    points; the same points moved by 1e-9 m repeat nothing."""
    prev = rng.normal(size=(20, 4))
    cur = np.vstack([prev[:10], rng.normal(size=(10, 4))])
    assert repeated_share(point_keys(prev), point_keys(cur)) == 0.5
    assert repeated_share(point_keys(prev), point_keys(prev + 1e-9)) == 0.0
    assert repeated_share(point_keys(prev), set()) == 0.0
    assert len(point_keys(prev[:, :2])) == 20  # x, y only where no z is given


def test_simulated_clouds_are_never_taken_for_stacked_frames() -> None:
    """The simulator's radars report each frame's own points, so the tracker clusters every
    one of them finer: none counts as stacked (the benchmark's numbers rely on it)."""
    from oracle_radar.sim.simulate import Scenario, simulate

    sim = simulate(
        Scenario(setup=1, trajectory="free", n_people=3, duration_s=10.0, seed=2),
        run_tracker=False,
    )
    tally: dict = {}
    for _ in count_static(sim.messages, tally):
        pass
    assert len(tally) == 4
    assert all(clouds > 100 and stacked == 0 for _, _, clouds, stacked in tally.values())


def test_the_finer_clustering_leaves_one_persons_cluster_alone(rng) -> None:
    """A single person's cluster (narrower than refine_std_m) is not clustered again, so
    its centroid is that of eps_m alone; one wide enough to be clustered again that falls
    apart into pieces too small to be measurements stays one cluster."""
    one = _person_points(rng, np.array([0.0, 3.0]), n=20, spread=0.1)
    plain = RadarTracker("r", TrackerConfig(refine_eps_m=None))._clusters(one)
    fine = RadarTracker("r", TrackerConfig(refine_eps_m=0.25))._clusters(one)
    for a, b in zip(plain, fine, strict=True):
        np.testing.assert_array_equal(a, b)
    # a sparse wide cloud: at 0.25 m it falls into specks (or noise), never two clusters
    # of four points, so the cluster of 0.4 m is kept
    sparse = _person_points(rng, np.array([0.0, 3.0]), n=8, spread=0.25)
    cfg = TrackerConfig(refine_eps_m=0.25, refine_std_m=0.0)
    z, counts, _ = RadarTracker("r", cfg)._clusters(sparse)
    z0, counts0, _ = RadarTracker("r", TrackerConfig(refine_eps_m=None))._clusters(sparse)
    if len(z) != len(z0):  # only where the finer clustering found two real pieces
        assert (counts >= cfg.min_cluster_points).sum() >= 2
    assert counts.sum() <= counts0.sum()


@pytest.mark.parametrize(
    "kw", [{"refine_eps_m": 0.5}, {"refine_eps_m": 0.0}, {"refine_std_m": -1.0}]
)
def test_refine_settings_are_checked(kw) -> None:
    with pytest.raises(ValueError, match="refine"):
        TrackerConfig(**kw)


def test_out_of_order_frame_is_dropped_and_counted(rng) -> None:
    trk = RadarTracker("r")
    for k in range(6):
        trk.step(k / 15, _person_points(rng, np.array([0.0, 3.0])))
    before = trk.x_.copy()
    out = trk.step(2 / 15, _person_points(rng, np.array([3.0, 3.0])))
    assert trk.stats_.dropped_frames == 1
    np.testing.assert_array_equal(trk.x_, before)
    assert out.t == pytest.approx(5 / 15)


def test_clutter_alone_makes_no_confirmed_track(rng) -> None:
    trk = RadarTracker("r")
    for k in range(100):
        pts = np.zeros((3, 5))
        pts[:, :2] = rng.uniform([-3, 0.5], [3, 7], (3, 2))
        assert trk.step(k / 15, pts).n_tracks == 0


def test_config_validation() -> None:
    with pytest.raises(ValueError):
        TrackerConfig(confirm_m=5, confirm_n=3)


def test_tracks_real_bristol_points(shared_data) -> None:
    """Real point clouds (two people walking, three radars): the tracker finds people.
    There is no ground truth; the check is that each radar confirms 1-4 concurrent tracks
    for most of the frames where it has points, and never more than 6."""
    path = shared_data / "bristol" / "two-people-Apr-13-18-40-14.jsonl.gz"
    out = list(track_messages(iter_recording(path, radars=["ori", "side"])))
    for radar in ("ori", "side"):
        n = np.array([m.n_tracks for m in out if m.radar == radar])
        assert len(n) > 300
        assert n.max() <= 6
        assert np.mean((n >= 1) & (n <= 4)) > 0.5, radar


def _static_and_walker(rng, n_frames: int = 60):
    """Frames of a walker (moving points, doppler 0.8 m/s) and a static reflector at
    (2, 4) that a radar without static-clutter removal reports every frame (doppler 0)."""
    frames = []
    for k in range(n_frames):
        person = np.zeros((10, 5))
        person[:, :2] = np.array([-1.5 + 0.05 * k, 3.0]) + rng.normal(0, 0.1, (10, 2))
        person[:, 3] = 0.8 + rng.normal(0, 0.1, 10)
        wall = np.zeros((8, 5))
        wall[:, :2] = np.array([2.0, 4.0]) + rng.normal(0, 0.05, (8, 2))
        frames.append(np.vstack([person, wall]))
    return frames


def test_static_points_are_dropped_on_request() -> None:
    """Without static-clutter removal a static reflector is tracked like a person; with
    ``static_doppler_mps=0`` only the walker is, and its track stays on the walker."""
    frames = _static_and_walker(np.random.default_rng(5))
    plain = RadarTracker("r")
    removed = RadarTracker("r", TrackerConfig(static_doppler_mps=0.0))
    for k, pts in enumerate(frames):
        a, b = plain.step(k / 15, pts), removed.step(k / 15, pts)
    near_wall = np.linalg.norm(a.states[:, :2] - [2.0, 4.0], axis=1) < 0.3
    assert a.n_tracks == 2 and near_wall.sum() == 1
    assert b.n_tracks == 1
    walker = [-1.5 + 0.05 * (len(frames) - 1), 3.0]
    assert np.linalg.norm(b.states[0, :2] - walker) < 0.3
    with pytest.raises(ValueError, match="static_doppler_mps"):
        TrackerConfig(static_doppler_mps=-0.1)


def test_static_share_counts_zero_doppler_points() -> None:
    from oracle_radar.io.recording import RadarMessage
    from oracle_radar.sensor.static import static_share

    pts = np.zeros((4, 5))
    pts[1:3, 3] = [0.5, -0.2]  # points 0 and 3 are static
    msgs = [
        RadarMessage("a", 0.0, points=pts),
        RadarMessage("a", 0.1, points=np.zeros((0, 5))),
        RadarMessage("b", 0.0, points=pts[:2]),
        RadarMessage("c", 0.0),  # no points: left out
    ]
    assert static_share(msgs) == {"a": 0.5, "b": 0.5}


def test_static_clutter_removal_on_real_bristol_points(shared_data) -> None:
    """Real radars configured without static-clutter removal ('side' and 'top' report walls
    and furniture every frame): by default their zero-doppler bin is dropped, as with
    ``static_doppler_mps=0`` (the same tracks), and 'side' then holds at most 2 tracks (two
    people) in most frames where it has any, against 5 or more when the points are kept.
    'ori' too reports a fifth to a third of its points at zero doppler: no radar that
    removes static clutter does, so its bin is dropped as well."""
    from oracle_radar.sensor.static import static_share

    path = shared_data / "bristol" / "two-people-Jun-05-16-07-02.jsonl.gz"
    msgs = list(iter_recording(path))
    share = static_share(msgs)
    assert share["side"] > 0.5 and share["top"] > 0.5 and share["ori"] < 0.3

    def tracks(radar, **kw):
        return [m for m in track_messages(msgs, **kw) if m.radar == radar]

    dropped: dict = {}
    auto = tracks("side", dropped_static=dropped)
    assert set(dropped) == {"ori", "side", "top"}
    assert dropped["side"] > 0.5 and 0.05 < dropped["ori"] < 0.5
    n = np.array([m.n_tracks for m in auto])
    assert np.median(n[n > 0]) <= 2
    kept = np.array([m.n_tracks for m in tracks("side", keep_static=True)])
    assert np.median(kept) >= 5
    zero = tracks("side", config=TrackerConfig(static_doppler_mps=0.0))
    assert [m.t for m in auto] == [m.t for m in zero]
    for a, b in zip(auto, zero, strict=True):
        np.testing.assert_array_equal(a.states, b.states)


def test_the_static_probe_holds_a_radar_s_first_clouds_then_tracks_them_all(rng) -> None:
    """The default rule looks at a radar's first clouds before tracking any: every cloud is
    tracked once, each radar's in its own order; a radar with fewer clouds than the probe
    is tracked at the end; with a static-clutter setting given nothing is held."""
    from oracle_radar.io.recording import RadarMessage
    from oracle_radar.sensor.static import STATIC_PROBE_CLOUDS

    def cloud(radar, k):
        pts = _person_points(rng, np.array([0.0, 3.0 + 0.05 * k]))
        pts[:, 3] = 0.5
        return RadarMessage(radar, k / 15, frame=k + 1, points=pts)

    msgs = [cloud("a", k) for k in range(30)] + [cloud("b", k) for k in range(5)]
    dropped: dict = {}
    out = list(track_messages(msgs, dropped_static=dropped))
    assert dropped == {}  # moving points only: nothing is dropped
    assert [(m.radar, m.frame) for m in out if m.radar == "a"] == [("a", k + 1) for k in range(30)]
    assert [m.radar for m in out[-5:]] == ["b"] * 5
    assert len(out) == len(msgs)
    a_alone = list(track_messages(msgs[:30], keep_static=True))
    for x, y in zip([m for m in out if m.radar == "a"], a_alone, strict=True):
        np.testing.assert_array_equal(x.states, y.states)
    explicit = list(track_messages(msgs, TrackerConfig(static_doppler_mps=0.1)))
    assert [m.radar for m in explicit] == [m.radar for m in msgs]
    assert STATIC_PROBE_CLOUDS < 30
    # a radar with a tenth of its points at exactly zero doppler removes no static clutter
    wall = [m.replace(points=np.vstack([m.points, [[2.0, 4.0, 0.5, 0.0, 9.0]]])) for m in msgs]
    list(track_messages(wall, dropped_static=dropped))
    assert set(dropped) == {"a", "b"} and dropped["a"] == pytest.approx(1 / 13)


def test_corrupt_far_points_are_dropped_and_counted(rng) -> None:
    """Points beyond any radar's reach (here 1e308 m, finite) are corrupt: dropped and
    counted before clustering (no overflow), and the person's track is the same as without
    them."""
    frames = [
        _person_points(rng, np.array([0.0, 3.0 + 0.03 * k]), n=12, spread=0.1) for k in range(20)
    ]
    clean, dirty = RadarTracker("r"), RadarTracker("r")
    for k, pts in enumerate(frames):
        bad = np.zeros((3, pts.shape[1]))
        bad[0, 0], bad[1, 1], bad[2, 2] = 1e308, -1e308, 5e3
        a, b = clean.step(k / 15, pts), dirty.step(k / 15, np.vstack([pts, bad]))
    assert dirty.stats_.bad_points == 3 * len(frames) and clean.stats_.bad_points == 0
    np.testing.assert_array_equal(a.states, b.states)
    assert a.n_tracks == 1


# --------------------------------------------------------------------------- other trackers


def test_plain_tracker_confirms_on_3_of_5_follows_and_deletes(rng) -> None:
    from oracle_radar.sensor.plain import PlainConfig, PlainTracker

    cfg = PlainConfig()
    trk = PlainTracker("r", cfg)
    outs = []
    for k in range(30):
        t = k / 15
        outs.append(trk.step(t, _person_points(rng, np.array([0.6 * t, 3.0]))))
    assert [m.n_tracks for m in outs[:2]] == [0, 0] and outs[2].n_tracks == 1
    assert len({int(m.track_ids[0]) for m in outs[2:]}) == 1
    np.testing.assert_allclose(outs[-1].states[0], [0.6 * 29 / 15, 3.0, 0.6, 0.0], atol=0.15)
    # its own covariance: the isotropic centroid std, not our range/azimuth model
    P = outs[-1].covs[0]
    assert P[0, 0] == pytest.approx(P[1, 1]) and P[0, 0] < cfg.sigma_m**2
    counts = [trk.step((30 + k) / 15, np.zeros((0, 5))).n_tracks for k in range(cfg.max_misses)]
    assert counts[: cfg.max_misses - 1] == [1] * (cfg.max_misses - 1) and counts[-1] == 0


def test_plain_tracker_neither_splits_a_merged_cluster_nor_confirms_flicker(rng) -> None:
    from oracle_radar.sensor.plain import PlainTracker

    trk = PlainTracker("r")
    for k in range(20):  # two people 0.45 m apart: one DBSCAN cluster, one track
        pts = np.vstack([_person_points(rng, np.array([x, 3.0]), 12, 0.05) for x in (0, 0.45)])
        out = trk.step(k / 15, pts)
    assert out.n_tracks == 1
    trk = PlainTracker("r")
    for k in range(20):  # a cluster seen every third frame never reaches 3 of 5
        pts = _person_points(rng, np.array([1.0, 2.0])) if k % 3 == 0 else np.zeros((0, 5))
        assert trk.step(k / 15, pts).n_tracks == 0


def test_firmware_tracks_fixed_covariance_and_ids_reused_from_a_pool() -> None:
    from oracle_radar.io.recording import RadarMessage
    from oracle_radar.sensor.plain import FirmwareConfig, firmware_tracks

    cfg = FirmwareConfig(position_std_m=0.2, velocity_std_mps=0.5, id_pool=3)

    def msg(t, ids):
        n = len(ids)
        covs = np.repeat(np.eye(4)[None] * 0.01, n, axis=0)
        return RadarMessage.with_tracks("r", t, ids, np.ones((n, 4)) * t, covs)

    frames = [msg(0, [7, 8]), msg(1, [7, 8, 9]), msg(2, [8, 9]), msg(3, [8, 9, 10]),
              msg(4, [8, 9, 10, 11]), msg(5, [11])]  # fmt: skip
    out = list(firmware_tracks(frames, cfg))
    assert [m.track_ids.tolist() for m in out] == [
        [0, 1], [0, 1, 2], [1, 2],
        [1, 2, 0],  # 7's unit 0 is free again: 10 takes it
        [1, 2, 0],  # no unit left for 11: not reported
        [1],  # 8, 9, 10 ended and freed 1, 2, 0 in that order: 11 takes the first
    ]  # fmt: skip
    np.testing.assert_allclose(out[1].covs[2], np.diag([0.04, 0.04, 0.25, 0.25]))
    np.testing.assert_array_equal(out[3].states, frames[3].states)
