"""Simulator: determinism, field of view, occlusion, timing."""

from __future__ import annotations

import numpy as np
import pytest

from oracle_radar.calibration.rigid import fit_rigid
from oracle_radar.models.pose import Pose2D
from oracle_radar.sim.multipath import (
    GhostEpisode,
    MultipathModel,
    draw_episodes,
    mirror,
    specular_points,
)
from oracle_radar.sim.people import TRAJECTORY_KINDS, make_motion
from oracle_radar.sim.radar import RadarModel, RadarSimulator
from oracle_radar.sim.scenario import (
    L_ROOM,
    SETUPS,
    RadarSite,
    Room,
    grid_hall,
    paper_setup,
    setup_room,
)
from oracle_radar.sim.simulate import Scenario, simulate

QUIET = RadarModel(
    clutter_rate=0.0,
    n_static_reflectors=0,
    ghost_probability=0.0,
    frame_miss_probability=0.0,
    fading_db=0.0,
)


def _radar(model=QUIET, seed=0, pose=Pose2D()):  # noqa: B008 (frozen, immutable)
    return RadarSimulator(RadarSite("r", pose), Room(50, 50), model, np.random.default_rng(seed))


def _count_near(pts, xy, r=0.6):
    return int((np.linalg.norm(pts[:, :2] - xy, axis=1) < r).sum()) if len(pts) else 0


def test_same_seed_same_output_other_seed_differs() -> None:
    sc = Scenario(n_people=2, trajectory="parallel", duration_s=4.0, seed=3)
    a, b = simulate(sc), simulate(sc)
    assert len(a.messages) == len(b.messages)
    for m, n in zip(a.messages, b.messages, strict=True):
        assert (m.radar, m.t, m.rx) == (n.radar, n.t, n.rx)
        np.testing.assert_array_equal(m.points, n.points)
        np.testing.assert_array_equal(m.states, n.states)
    np.testing.assert_array_equal(a.truth.xy, b.truth.xy)
    c = simulate(Scenario(n_people=2, trajectory="parallel", duration_s=4.0, seed=4))
    assert not np.array_equal(a.truth.xy, c.truth.xy)


def test_field_of_view_azimuth_and_range() -> None:
    """A person at boresight is seen; at 80 deg azimuth, behind the radar, or at 9 m, not."""
    moving = np.array([[0.8, 0.0]])

    def mean_points(xy):
        sim = _radar()
        return np.mean([_count_near(sim.frame(xy[None], moving), xy) for _ in range(200)])

    assert mean_points(np.array([0.0, 3.0])) > 5
    a = np.deg2rad(80)
    assert mean_points(np.array([3 * np.sin(a), 3 * np.cos(a)])) < 0.05
    assert mean_points(np.array([0.0, -3.0])) == 0
    assert mean_points(np.array([0.0, 9.0])) < 0.05
    # the count falls with range
    assert mean_points(np.array([0.0, 6.0])) < 0.6 * mean_points(np.array([0.0, 3.0]))


def test_elevation_beam_sees_less_of_a_close_person() -> None:
    sim = _radar()
    near = sim._expected_points(np.array([0.8]))[0]
    mid = sim._expected_points(np.array([2.5]))[0]
    assert near < mid


def test_occlusion_shadow_behind_a_nearer_person() -> None:
    far = np.array([0.0, 5.0])
    near = np.array([0.0, 2.5])
    v = np.array([[0.8, 0.0], [0.8, 0.0]])
    alone = np.mean([_count_near(_radar(seed=s).frame(far[None], v[:1]), far) for s in range(150)])
    hidden = np.mean(
        [_count_near(_radar(seed=s).frame(np.stack([far, near]), v), far) for s in range(150)]
    )
    assert alone > 3
    assert hidden < 0.2 * alone
    # beside, not behind: no shadow
    side = np.array([2.0, 2.5])
    beside = np.mean(
        [_count_near(_radar(seed=s).frame(np.stack([far, side]), v), far) for s in range(150)]
    )
    assert beside > 0.7 * alone


def test_standing_still_loses_points_to_static_clutter_removal() -> None:
    xy = np.array([[0.0, 3.0]])
    walk = np.mean(
        [_count_near(_radar(seed=s).frame(xy, np.array([[1.0, 0]])), xy[0]) for s in range(200)]
    )
    still = np.mean(
        [_count_near(_radar(seed=s).frame(xy, np.zeros((1, 2))), xy[0]) for s in range(200)]
    )
    assert still < 0.5 * walk


def test_multipath_ghost_is_the_mirror_image_in_a_wall() -> None:
    """With only ghosts strong enough to count, points appear at the person's mirror image."""
    model = RadarModel(
        clutter_rate=0.0,
        n_static_reflectors=0,
        ghost_probability=1.0,
        ghost_strength=1.0,
        frame_miss_probability=0.0,
        fading_db=0.0,
    )
    room = Room(4.0, 8.0)
    site = RadarSite("r", Pose2D(2.0, 0.05, 0.0))  # bottom wall middle, looking +y
    sim = RadarSimulator(site, room, model, np.random.default_rng(1))
    person = np.array([[3.0, 3.0]])
    mirror_world = np.array([5.0, 3.0])  # across the wall x = 4
    mirror_local = site.pose.inverse().apply_points(mirror_world[None])[0]
    n = sum(_count_near(sim.frame(person, np.array([[0.0, 1.0]])), mirror_local) for _ in range(50))
    assert n > 20


def test_timing_clock_offsets_latency_and_arrival_order() -> None:
    sim = simulate(Scenario(n_people=1, duration_s=10.0, seed=5))
    rx = np.array([m.rx for m in sim.messages])
    assert np.all(np.diff(rx) >= 0)  # arrival order
    for name, clock in sim.clocks.items():
        msgs = [m for m in sim.messages if m.radar == name]
        t = np.array([m.t for m in msgs])
        assert np.all(np.diff(t) > 0)
        period = np.median(np.diff(t))
        assert period == pytest.approx(1 / 15, rel=0.01)
        # arrival after sensing: rx - t_true > 0, t_true = (t - offset) / (1 + drift)
        t_true = (t - clock.offset_s) / (1 + clock.drift)
        d = np.array([m.rx for m in msgs]) - t_true
        assert d.min() > 0 and np.median(d) < 0.05
    assert len(sim.messages) < 4 * 150  # some frames are lost on the network (1 %)
    assert len({round(c.offset_s, 6) for c in sim.clocks.values()}) == 4


def test_truth_at_50_hz_for_every_person() -> None:
    sim = simulate(Scenario(n_people=3, duration_s=2.0, seed=1, trajectory="circular"))
    assert sorted(set(sim.truth.ids.tolist())) == [1, 2, 3]
    t1 = sim.truth.t[sim.truth.ids == 1]
    np.testing.assert_allclose(np.diff(t1), 0.02, atol=1e-9)
    assert Room().contains(sim.truth.xy, margin_m=0.1).all()


@pytest.mark.parametrize("kind", TRAJECTORY_KINDS)
def test_trajectory_kinds_walk_at_walking_speed_inside_the_room(kind) -> None:
    m = make_motion(kind, 3, 20.0, rng=np.random.default_rng(0))
    speed = np.linalg.norm(m.v_mps, axis=-1)
    assert 0.4 < np.median(speed) < 1.6
    assert Room().contains(m.xy_m.reshape(-1, 2), margin_m=0.1).all()


@pytest.mark.parametrize("kind", TRAJECTORY_KINDS)
@pytest.mark.parametrize("n", [2, 3])
def test_people_never_walk_into_each_other(kind, n) -> None:
    # two bodies of radius 0.18 m (the radar model's) cannot come closer than 0.36 m; a
    # walk through another person is a track no tracker could keep
    for seed in range(5):
        m = make_motion(kind, n, 40.0, rng=np.random.default_rng(seed))
        d = np.linalg.norm(m.xy_m[:, None] - m.xy_m[None, :], axis=-1)
        iu = np.triu_indices(n, 1)
        assert d[iu[0], iu[1]].min() >= 0.4, (kind, n, seed)


@pytest.mark.parametrize("kind", TRAJECTORY_KINDS)
def test_two_walks_are_never_one_rigid_motion_of_each_other(kind) -> None:
    # if one person's walk were the other's moved rigidly (e.g. turned by half a turn about
    # the room's centre), a radar turned that way would see the same scene: no calibration
    # could tell its pose from the truth
    for seed in range(5):
        xy = make_motion(kind, 2, 40.0, rng=np.random.default_rng(seed)).xy_m[:, ::10]
        R, t = fit_rigid(xy[0], xy[1])
        rms = np.sqrt(np.mean(np.sum((xy[0] @ R.T + t - xy[1]) ** 2, axis=1)))
        assert rms > 0.3, (kind, seed, rms)


def test_setups_point_into_the_room() -> None:
    room = Room()
    centre = np.array([[3.5, 2.0]])
    for setup in (1, 2):
        for site in paper_setup(setup, room):
            local = site.pose.inverse().apply_points(centre)[0]
            assert abs(np.degrees(np.arctan2(local[0], local[1]))) < 5
    for setup in SETUPS:  # every radar inside its room, looking into it
        room = setup_room(setup)
        for site in paper_setup(setup):
            assert room.contains(site.pose.t[None])[0]
            ahead = site.pose.apply_points(np.array([[0.0, 0.5]]))
            assert room.contains(ahead, margin_m=0.3)[0], (setup, site.name)
    _, sites = grid_hall(64)
    assert len(sites) == 64 and len({s.name for s in sites}) == 64


def test_l_room_walls_inside_and_the_corner_that_hides() -> None:
    room = L_ROOM  # 8 x 6 m without the corner beyond (4.5, 3)
    walls = room.walls()
    assert len(walls) == 6
    # the walls close the polygon, counter-clockwise (positive shoelace area)
    poly = room.polygon()
    area = 0.5 * np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
    assert area == pytest.approx(8 * 6 - 3.5 * 3)
    assert room.contains(np.array([[1, 5], [7, 1], [4, 2.9]])).all()
    assert not room.contains(np.array([[6, 4], [4.6, 3.1], [-0.1, 1]])).any()
    # from the short arm's far end, the long arm's far end is behind the inner corner
    eye = np.array([2.25, 5.9])
    assert room.blocked(eye, np.array([[7.0, 1.5]])).tolist() == [True]
    assert room.blocked(eye, np.array([[2.0, 1.0], [4.0, 2.0]])).tolist() == [False, False]
    assert not Room().blocked(eye, np.array([[7.0, 1.5]])).any()


@pytest.mark.parametrize("kind", TRAJECTORY_KINDS)
def test_walks_in_the_l_room_stay_inside_and_apart(kind) -> None:
    for seed in range(3):
        m = make_motion(kind, 3, 40.0, room=L_ROOM, rng=np.random.default_rng(seed))
        assert L_ROOM.contains(m.xy_m.reshape(-1, 2), margin_m=0.1).all(), (kind, seed)
        speed = np.linalg.norm(m.v_mps, axis=-1)
        assert 0.4 < np.median(speed) < 1.6
        d = np.linalg.norm(m.xy_m[:, None] - m.xy_m[None, :], axis=-1)
        iu = np.triu_indices(3, 1)
        assert d[iu[0], iu[1]].min() >= 0.4, (kind, seed)
        # both arms are walked
        xy = m.xy_m.reshape(-1, 2)
        assert (xy[:, 0] > 5).any() and (xy[:, 1] > 3.5).any(), (kind, seed)


def test_radar_does_not_see_a_person_behind_the_inner_corner() -> None:
    site = RadarSite("r", Pose2D.from_deg(2.25, 5.95, 180.0))  # looking -y, down the arm
    moving = np.array([[0.8, 0.0]])

    def points_near(xy):
        sim = RadarSimulator(site, L_ROOM, QUIET, np.random.default_rng(0))
        local = site.pose.inverse().apply_points(xy[None])[0]
        return sum(_count_near(sim.frame(xy[None], moving), local) for _ in range(40))

    assert points_near(np.array([2.5, 2.0])) > 40  # in view
    # 5.8 m away and 47 deg off boresight, in view but for the corner
    assert points_near(np.array([6.5, 2.0])) == 0
    open_room = RadarSimulator(site, Room(8, 6), QUIET, np.random.default_rng(0))
    xy = np.array([[6.5, 2.0]])
    local = site.pose.inverse().apply_points(xy)[0]
    assert sum(_count_near(open_room.frame(xy, moving), local) for _ in range(40)) > 20


def test_mirror_and_specular_points_by_hand() -> None:
    a, b = np.array([0.0, 0.0]), np.array([4.0, 0.0])  # the wall y = 0, x in [0, 4]
    p = np.array([[1.0, 2.0], [3.0, 1.0]])
    np.testing.assert_allclose(mirror(p, a, b), [[1.0, -2.0], [3.0, -1.0]])
    s = np.array([3.0, 2.0])
    q, ok = specular_points(s, mirror(p, a, b), a, b)
    # the bounce off y = 0 towards the image of (1, 2) from (3, 2) is halfway: x = 2
    np.testing.assert_allclose(q[0], [2.0, 0.0])
    assert ok.tolist() == [True, True]
    # an image whose bounce falls beyond the wall's end does not happen
    q, ok = specular_points(np.array([10.0, 1.0]), mirror(np.array([[9.0, 1.0]]), a, b), a, b)
    assert not ok[0]


def test_persistent_ghost_follows_its_person_at_one_floor_point_for_every_radar() -> None:
    """Two radars that take part in one episode both see the person's mirror image in the
    wall, at the same world point, for the episode's length and not after it."""
    model = RadarModel(
        clutter_rate=0.0,
        n_static_reflectors=0,
        ghost_probability=0.0,
        frame_miss_probability=0.0,
        fading_db=0.0,
    )
    room = Room(7.0, 4.0)
    mp = MultipathModel(strength=1.0)
    episode = GhostEpisode(0, 2, 0.0, 2.0, frozenset({"a", "b"}))  # wall 2: y = 4
    person = np.array([[3.5, 2.8]])
    image = np.array([3.5, 5.2])
    v = np.array([[0.8, 0.0]])
    for site in (RadarSite("a", Pose2D.from_deg(0.05, 2.0, -90)),
                 RadarSite("b", Pose2D.from_deg(3.5, 0.05, 0.0))):  # fmt: skip
        sim = RadarSimulator(site, room, model, np.random.default_rng(3), mp, (episode,))
        local = site.pose.inverse().apply_points(image[None])[0]
        during = sum(_count_near(sim.frame(person, v, t), local, 0.5) for t in np.arange(0, 2, 0.1))
        after = sum(_count_near(sim.frame(person, v, t), local, 0.5) for t in np.arange(2, 4, 0.1))
        assert during > 20 and after == 0, (site.name, during, after)


def test_ghost_episodes_last_seconds_near_walls_only() -> None:
    t = np.arange(0.0, 200.0, 0.01)
    far = np.tile([[3.5, 2.0]], (len(t), 1))  # 2 m from every wall of the 7 x 4 room
    walls = Room().walls()
    mp = MultipathModel(near_wall_m=1.5, episode_rate_hz=0.2)
    assert draw_episodes(mp, t, far[None], walls, ["a", "b"], np.random.default_rng(0)) == []
    near = np.tile([[3.5, 0.5]], (len(t), 1))  # 0.5 m from the bottom wall only
    eps = draw_episodes(mp, t, near[None], walls, ["a", "b"], np.random.default_rng(0))
    assert {e.wall for e in eps} == {0}
    length = np.array([e.t1_s - e.t0_s for e in eps])
    assert (length >= mp.min_episode_s).all() and (length <= mp.max_episode_s).all()
    assert 0.1 < len(eps) / 200 < 0.2  # about one episode per 1 / rate + its length
    both = np.mean([e.radars == {"a", "b"} for e in eps])
    assert both == pytest.approx(mp.see_probability**2, abs=0.2)


def test_bounce_between_two_people_returns_from_beyond_both() -> None:
    model = RadarModel(
        clutter_rate=0.0,
        n_static_reflectors=0,
        ghost_probability=0.0,
        frame_miss_probability=0.0,
        fading_db=0.0,
        pair_ghost_strength=1.0,
    )
    people = np.array([[-0.5, 3.0], [0.5, 3.0]])  # 1 m apart, 3.04 m from the radar
    v = np.array([[0.0, 0.8], [0.0, 0.8]])
    r = np.linalg.norm(people, axis=1)
    ghost = np.array([0.0, (r[0] + 1.0 + r[1]) / 2])  # half the path, between them
    pts = np.vstack([_radar(model, seed=s).frame(people, v) for s in range(30)])
    assert _count_near(pts, ghost, 0.3) > 30
    apart = np.array([[-1.5, 3.0], [1.5, 3.0]])  # 3 m apart: no bounce
    far = np.array([0.0, (np.linalg.norm(apart, axis=1).sum() + 3.0) / 2])
    pts = np.vstack([_radar(model, seed=s).frame(apart, v) for s in range(30)])
    assert _count_near(pts, far, 0.5) == 0


def test_today_s_model_is_unchanged_without_the_new_effects() -> None:
    """A scenario without persistent ghosts, bounces between people or full merging draws
    what it drew before they existed (the variant "classic")."""
    sc = Scenario(n_people=2, trajectory="free", duration_s=2.0, seed=11)
    a = simulate(sc)
    b = simulate(Scenario(n_people=2, trajectory="free", duration_s=2.0, seed=11, multipath=None))
    for m, n in zip(a.messages, b.messages, strict=True):
        np.testing.assert_array_equal(m.points, n.points)
    assert a.ghosts == ()
