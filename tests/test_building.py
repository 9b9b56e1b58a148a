"""Buildings: a site's areas, the building map that keeps one id per person across them,
and ``oracle fuse`` of a site with areas."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from conftest import run_oracle
from oracle_radar.fusion.building import BuildingMap, fuse_areas
from oracle_radar.fusion.slot import SlotOutput
from oracle_radar.io import read_fused, read_poses
from oracle_radar.io.errors import FormatError

T = 0.1


def _bg(*args: str) -> subprocess.Popen:
    """An ``oracle`` command running in the background, its output piped."""
    return subprocess.Popen(
        [sys.executable, "-m", "oracle_radar.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """The lab (setup 2, four radars), two people walking side by side for 10 s."""
    d = tmp_path_factory.mktemp("sim")
    p = run_oracle("simulate", "--setup", "2", "--trajectory", "parallel", "--people", "2",
                   "--duration", "10", "--seed", "11", "-o", str(d))  # fmt: skip
    assert p.returncode == 0, p.stderr
    return d


def _out(t, tracks) -> SlotOutput:
    """A slot output of ``tracks``: ``[(id, x, y), ...]``, moving +x at 1 m/s, std 0.1 m."""
    ids = np.array([i for i, _, _ in tracks], dtype=np.int64)
    x = np.array([[px, py, 1.0, 0.0] for _, px, py in tracks]).reshape(-1, 4)
    C = np.tile(np.diag([0.01, 0.01, 0.04, 0.04]), (len(tracks), 1, 1))
    return SlotOutput(t, ids, x, C)


def test_a_site_lists_areas_of_radars_and_errors_name_the_field() -> None:
    from oracle_radar.io.site import parse_site

    site = parse_site(
        {
            "name": "b",
            "areas": {
                "west": {"radars": ["r1", "r2"], "floor": [[0, 0], [5, 0], [5, 4], [0, 4]]},
                "east": {"radars": ["r2", "r3"]},
            },
        }
    )
    assert site.area("west").radars == ("r1", "r2") and site.area("west").floor.shape == (4, 2)
    assert site.area("east").floor is None
    with pytest.raises(KeyError, match=r"no area 'north' .*west, east"):
        site.area("north")
    for areas, field in (
        ({"west": {"radars": []}}, "areas.west.radars"),
        ({"west": {"radars": ["r1", "r1"]}}, "areas.west.radars"),
        ({"west": {}}, "areas.west.radars"),
        ({"we/st": {"radars": ["r1"]}}, "areas.we/st"),
        ({"west": {"radars": ["r1"], "floor": [[0, 0], [1, 1]]}}, "areas.west.floor"),
        ({"west": ["r1"]}, "areas.west"),
    ):
        with pytest.raises(FormatError, match=f"field '{re.escape(field)}'"):
            parse_site({"areas": areas}, "s.json")
    assert parse_site({}).areas == {}


def test_a_person_walking_from_one_area_into_the_next_keeps_one_id_and_is_reported_once():
    """Area A sees the walk up to x = 6, area B from x = 4 on, each with its own track
    ids: one building id all the way, one row per slot in the overlap."""
    bmap = BuildingMap(slot_s=T)
    ids, rows = set(), []
    for k in range(100):
        t, x = k * T, k * T  # 1 m/s along y = 2
        outs = {}
        outs["A"] = _out(t, [(11, x, 2.0)] if x <= 6 else [])
        outs["B"] = _out(t, [(37, x + 0.05, 2.02)] if x >= 4 else [])
        out = bmap.step(t, outs)
        rows.append(len(out.ids))
        ids.update(out.ids.tolist())
    assert ids == {1} and all(n == 1 for n in rows)
    assert bmap.stats.handovers == 1 and bmap.stats.started == 1
    assert bmap.stats.reported_once == sum(1 for k in range(100) if 4 <= k * T <= 6)


def test_two_people_in_the_overlap_keep_their_own_ids() -> None:
    """Two people 1.5 m apart walking side by side through the overlap: each area's two
    tracks pair with the right building ids (the nearer, by Mahalanobis), never crossed."""
    bmap = BuildingMap(slot_s=T)
    for k in range(60):
        t, x = k * T, k * T
        a = [(1, x, 1.0), (2, x, 2.5)] if x <= 4 else []
        b = [(8, x + 0.05, 2.5), (9, x - 0.05, 1.0)] if x >= 2 else []
        out = bmap.step(t, {"A": _out(t, a), "B": _out(t, b)})
        if x <= 4 or x >= 2:
            assert len(out.ids) == 2
        by_y = dict(zip(np.round(out.states[:, 1]).tolist(), out.ids.tolist(), strict=True))
        assert by_y == {1.0: 1, 2.0: 2} or by_y == {1.0: 1, 3.0: 2}, by_y
    assert bmap.stats.started == 2 and bmap.stats.merged == 0


def test_a_blind_stretch_between_areas_is_crossed_and_a_stranger_gets_a_new_id() -> None:
    bmap = BuildingMap(slot_s=T, stitch_s=2.0)
    seen = []
    for k in range(60):
        t = k * T
        a = [(1, t, 2.0)] if t <= 2.0 else []
        b = [(5, t, 2.0)] if t >= 2.6 else []  # 0.6 s unseen, 0.6 m on
        b += [(6, 9.0, 0.5)] if t >= 3.0 else []  # someone else, far away
        out = bmap.step(t, {"A": _out(t, a), "B": _out(t, b)})
        seen.append(dict(zip(out.ids.tolist(), out.states[:, 0].tolist(), strict=True)))
    walker = {i for s in seen for i, x in s.items() if x < 8}
    assert walker == {1} and bmap.stats.gap_links == 1
    assert {i for s in seen for i, x in s.items() if x > 8} == {2}


def test_areas_that_disagree_split_and_two_ids_of_one_person_merge() -> None:
    """A's and B's tracks linked as one person drift 3 m apart: two people, the later link
    leaves (a new id). Two ids that only disjoint areas report, together for merge_s: one
    person, the younger id folds into the older."""
    bmap = BuildingMap(slot_s=T, split_m=1.0)
    for k in range(20):
        t = k * T
        y_b = 2.0 if k < 10 else 2.0 + 0.3 * (k - 9)
        out = bmap.step(t, {"A": _out(t, [(1, 3.0, 2.0)]), "B": _out(t, [(2, 3.0, y_b)])})
    assert bmap.stats.split == 1 and set(out.ids.tolist()) == {1, 2}
    # two ids started apart (each area alone at first), then side by side
    bmap = BuildingMap(slot_s=T, merge_s=0.5)
    for k in range(30):
        t = k * T
        a = [(1, 3.0, 2.0)]
        b = [(2, 6.0 - min(k, 10) * 0.3, 2.0)]  # reaches x = 3.0 at k = 10
        out = bmap.step(t, {"A": _out(t, a), "B": _out(t, b)})
    assert bmap.stats.merged == 1 and out.ids.tolist() == [1]


def test_the_track_that_followed_the_person_keeps_the_building_id() -> None:
    """A and B both follow a walker under building id 1, A's link made first. A's track
    goes unreported for 1 s and comes back 2 m off the walk (it followed someone else):
    the two drift apart, and the one nearer where id 1 would be now keeps it, B's, however
    late its link was made."""
    bmap = BuildingMap(slot_s=T)
    for k in range(40):
        t = x = k * T  # 1 m/s along y = 2
        a = [(1, x, 2.0)] if k < 10 else [(1, x, 4.0)] if k >= 20 else []
        b = [(2, x + 0.05, 2.02)] if k >= 3 else []
        out = bmap.step(t, {"A": _out(t, a), "B": _out(t, b)})
    walker = out.ids[np.argmin(np.abs(out.states[:, 1] - 2.0))]
    assert walker == 1 and bmap.stats.split == 1 and len(out.ids) == 2


def test_a_track_beyond_its_floor_neither_takes_up_an_id_nor_starts_one() -> None:
    """A walker on A's floor is lost for 1 s. Meanwhile A reports a track beyond its floor
    near where they were (an edge radar's stray): it is not reported, takes up nobody's id
    and starts none. When A finds the walker again on its floor, the new track takes up
    their id across the gap."""
    west = np.array([[0, 0], [5, 0], [5, 4], [0, 4]], dtype=float)
    bmap = BuildingMap(slot_s=T, floors={"A": west}, floor_margin_m=0.25)
    ids = set()
    for k in range(60):
        t = k * T
        x = 3.5 + 0.02 * k  # slowly towards the floor's edge at x = 5
        a = [(1, x, 2.0)] if k < 20 else [(3, x, 2.0)] if k >= 30 else []
        a += [(2, 5.6, 2.2)] if 20 <= k < 28 else []  # beyond the floor, in reach
        out = bmap.step(t, {"A": _out(t, a)})
        assert not (out.states[:, 0] > 5.25).any()
        ids.update(out.ids.tolist())
    assert ids == {1} and bmap.stats.started == 1 and bmap.stats.gap_links == 1
    assert bmap.stats.outside_floor == 8


def test_an_area_answers_on_its_own_floor_only() -> None:
    """A track that area A sees beyond its floor (where only its edge radars see) is not
    reported unless an area whose floor holds it reports it too."""
    west = np.array([[0, 0], [5, 0], [5, 4], [0, 4]], dtype=float)
    east = np.array([[5, 0], [10, 0], [10, 4], [5, 4]], dtype=float)
    bmap = BuildingMap(slot_s=T, floors={"A": west, "B": east}, floor_margin_m=0.25)
    out = bmap.step(0.0, {"A": _out(0.0, [(1, 2.0, 2.0), (2, 7.0, 2.0), (3, 5.2, 1.0)])})
    assert sorted(out.states[:, 0].tolist()) == [2.0, 5.2]
    assert bmap.stats.outside_floor == 1
    out = bmap.step(T, {"A": _out(T, [(2, 7.0, 2.0)]), "B": _out(T, [(4, 7.0, 2.0)])})
    assert out.states[:, 0].tolist() == [7.0] and bmap.stats.reported_once == 1


def test_one_area_of_every_radar_fuses_as_the_fusion_center_alone(simulated) -> None:
    """Through fuse_areas, one area holding every radar reports what one fusion center
    does, slot by slot (only the ids are the map's)."""
    from oracle_radar.fusion import FusionConfig, fuse_messages
    from oracle_radar.io import read_recording

    msgs = read_recording(simulated / "recording.jsonl")
    poses = read_poses(simulated / "poses.json")
    cfg = FusionConfig(slot_s=1 / 15)
    fused = fuse_areas(msgs, poses, {"all": tuple(poses.names)}, cfg)
    t0 = min(m.t for m in msgs if m.has_tracks) - cfg.slot_s
    alone, _ = fuse_messages(msgs, poses, cfg, t0=t0)
    got = {round(s.t, 6): s for s in fused.slots}
    n = 0
    for s in alone:
        if not len(s.ids):
            continue
        g = got[round(s.t, 6)]
        order = np.argsort(s.states[:, 0])
        np.testing.assert_allclose(np.sort(g.states[:, 0]), s.states[order, 0])
        n += 1
    assert n > 100 and fused.map.stats.handovers == 0 and set(fused.cpu_s) == {"all"}


def test_several_areas_report_their_own_ids_to_the_map() -> None:
    """Radar a loses its person for 1.6 s and finds them again as a new track where they
    have walked to. Fused alone (one area, as `oracle fuse` does) the new track is reported
    under the first one's id. As one of two areas, the area reports it under its own id:
    the map's links are by area id, and an id taken up by whoever walks in next at an
    area's edge would carry the last person's building id."""
    from dataclasses import replace

    from oracle_radar.fusion import FusionConfig
    from oracle_radar.fusion.building import area_config
    from oracle_radar.io.recording import RadarMessage
    from oracle_radar.models.pose import Pose2D

    T = 1 / 15
    cfg = FusionConfig(slot_s=T)
    assert area_config(cfg, 2) == replace(cfg, stitch_s=None) and area_config(cfg, 1) is cfg
    C = np.diag([0.05**2, 0.05**2, 0.2**2, 0.2**2])
    msgs = []
    for k in range(80):
        t = (k + 0.3) * T
        ida = [1] if k <= 20 else [2] if k >= 45 else []
        msgs.append(
            RadarMessage.with_tracks(
                "a",
                t,
                ida,
                np.array([[t, 0.0, 1.0, 0.0]] * len(ida)).reshape(-1, 4),
                np.repeat(C[None], len(ida), 0),
            )
        )
        msgs.append(
            RadarMessage.with_tracks("b", t + 0.2 * T, [7], np.array([[t, 9.0, 1.0, 0.0]]), C[None])
        )
    poses = {"a": Pose2D(), "b": Pose2D()}

    def ids(fused, area):
        return {i for s in fused.per_area[area] for i in s.ids.tolist()}

    assert len(ids(fuse_areas(msgs, poses, {"west": ("a",)}, cfg), "west")) == 1
    both = fuse_areas(msgs, poses, {"west": ("a",), "east": ("b",)}, cfg)
    assert len(ids(both, "west")) == 2 and len(ids(both, "east")) == 1


def test_fuse_a_site_with_areas_and_one_area_alone(simulated, tmp_path) -> None:
    """``oracle fuse --site`` of a site with areas fuses area by area and joins them;
    ``--area`` fuses that area's radars alone (the same as restricting to them), reporting
    its tracks under their own ids (``--stitch 0``), for the map."""
    poses = simulated / "poses.json"
    names = read_poses(poses).names
    west, east = names[:2], names[2:]
    site = tmp_path / "site.json"
    site.write_text(json.dumps({"name": "lab", "areas": {"west": {"radars": west},
                    "east": {"radars": east}}}))  # fmt: skip
    plain = tmp_path / "plain.json"
    plain.write_text(json.dumps({"name": "lab"}))
    rec = str(simulated / "recording.jsonl")
    out = tmp_path / "b.csv"
    p = run_oracle("fuse", rec, "--poses", str(poses), "--site", str(site), "-o", str(out))
    assert p.returncode == 0, p.stderr
    assert "as 2 areas" in p.stdout and "building map: hand-overs" in p.stdout
    assert len(read_fused(out)) > 0
    one, ref = tmp_path / "w.csv", tmp_path / "r.csv"
    p = run_oracle("fuse", rec, "--poses", str(poses), "--site", str(site), "--area", "west",
                   "-o", str(one))  # fmt: skip
    assert p.returncode == 0, p.stderr
    p = run_oracle("fuse", rec, "--poses", str(poses), "--site", str(plain), "--radars",
                   ",".join(west), "--stitch", "0", "-o", str(ref))  # fmt: skip
    assert p.returncode == 0, p.stderr
    a, b = read_fused(one), read_fused(ref)
    assert len(a) == len(b) and np.array_equal(a.ids, b.ids)
    np.testing.assert_allclose(a.xy, b.xy)
    p = run_oracle("fuse", rec, "--poses", str(poses), "--site", str(site), "--area", "north",
                   "-o", str(one))  # fmt: skip
    assert p.returncode != 0 and "no area 'north'" in p.stderr and "west, east" in p.stderr
    p = run_oracle("fuse", rec, "--poses", str(poses), "--area", "west", "-o", str(one))
    assert p.returncode != 0 and "--area needs --site" in p.stderr


def test_the_maps_mahalanobis_distances_match_a_textbook_solve() -> None:
    from oracle_radar.fusion.building import _mahalanobis

    rng = np.random.default_rng(4)
    xa, xb = rng.normal(size=(5, 2)), rng.normal(size=(3, 2))
    A = rng.normal(size=(5, 2, 2))
    B = rng.normal(size=(3, 2, 2))
    Ca = A @ A.transpose(0, 2, 1) + 0.1 * np.eye(2)
    Cb = B @ B.transpose(0, 2, 1) + 0.1 * np.eye(2)
    got = _mahalanobis(xa, Ca, xb, Cb, 2.0)
    for i in range(5):
        for j in range(3):
            d = xa[i] - xb[j]
            want = d @ np.linalg.solve(Ca[i] + Cb[j], d) if d @ d <= 4.0 else np.inf
            assert got[i, j] == pytest.approx(want, rel=1e-9)


def _site_of_two_areas():
    from oracle_radar.io.site import parse_site

    return parse_site({"name": "b", "areas": {
        "west": {"radars": ["r1"], "floor": [[0, 0], [5, 0], [5, 4], [0, 4]]},
        "east": {"radars": ["r2"], "floor": [[5, 0], [10, 0], [10, 4], [5, 4]]}}})  # fmt: skip


def test_the_map_service_steps_a_slot_once_every_area_sent_it_or_it_waited_long_enough():
    """Area payloads as an area's service publishes them (with covariances): a slot goes
    once both areas sent it; an area that went quiet holds nothing up past the latency;
    late slots, malformed payloads and areas the site does not list are dropped and
    counted, and the map's state stays whole."""
    from oracle_radar.service.building import MapService, area_slot_json, area_topic

    now = [100.0]
    got = []
    svc = MapService(_site_of_two_areas(), T, max_latency_s=0.25, quiet_s=1.0,
                     on_slot=got.append, clock=lambda: now[0])  # fmt: skip
    W, E = area_topic("b", "west"), area_topic("b", "east")
    assert svc.receive(area_slot_json(_out(1.0, [(1, 4.8, 2.0)])), W)
    assert len(got) == 1  # only west has spoken so far: west alone is every area heard
    got.clear()
    now[0] = 100.1
    assert svc.receive(area_slot_json(_out(1.1, [(7, 4.95, 2.0)])), E)
    assert got == []  # east has spoken now: the slot waits for west
    assert svc.receive(area_slot_json(_out(1.1, [(1, 4.9, 2.0)])), W)
    assert len(got) == 1 and got[0].ids.tolist() == [1] and svc.map.stats.handovers == 1
    # east goes quiet: west's next slot waits the latency, then goes alone
    now[0] = 100.2
    assert svc.receive(area_slot_json(_out(1.2, [(1, 5.0, 2.0)])), W)
    assert len(got) == 1
    svc.tick(100.3)
    assert len(got) == 1
    svc.tick(100.5)
    assert len(got) == 2 and got[1].t == pytest.approx(1.2)
    # late, malformed, a stranger's area, a covariance that is not PSD
    assert not svc.receive(area_slot_json(_out(1.1, [(7, 4.9, 2.0)])), E)
    assert not svc.receive(b"{not json", W)
    assert not svc.receive(area_slot_json(_out(1.3, [])), area_topic("b", "north"))
    bad = json.loads(area_slot_json(_out(1.3, [(1, 5.1, 2.0)])))
    bad["tracks"][0]["P"][0] = -1.0
    assert not svc.receive(json.dumps(bad).encode(), W)
    st = svc.stats
    assert (st.late, st.malformed, st.unknown_area) == (1, 2, 1)
    assert svc.receive(area_slot_json(_out(1.3, [(1, 5.1, 2.0)])), W)
    svc.tick(101.5)
    assert got[-1].ids.tolist() == [1]


def test_a_building_through_a_real_broker(simulated, broker, tmp_path) -> None:
    """Two areas of the lab, each fused by its own ``oracle serve --area`` from its radars,
    and ``oracle map`` joining them, through a real broker: the building's tracks arrive
    on oracle/SITE/tracks with few ids (one per person, give or take a hand-over), on the
    floor, and the zones and the site's availability are published as for one area."""
    import threading

    from oracle_radar.service.bus import MqttBus, parse_address

    host, port = parse_address(broker)
    names = read_poses(simulated / "poses.json").names
    site = tmp_path / "site.json"
    west = {"radars": names[:2], "floor": [[0, 0], [3.5, 0], [3.5, 4], [0, 4]]}
    east = {"radars": names[2:], "floor": [[3.5, 0], [7, 0], [7, 4], [3.5, 4]]}
    room = [[0, 0], [7, 0], [7, 4], [0, 4]]
    site.write_text(
        json.dumps({"name": "lab", "zones": {"all": room}, "areas": {"west": west, "east": east}})
    )
    got: dict[str, list[bytes]] = {}
    online = threading.Event()

    def heard(topic: str, payload: bytes) -> None:
        got.setdefault(topic, []).append(payload)
        if topic == "oracle/lab/status" and payload == b"online":
            online.set()

    client = MqttBus(host, port)
    client.subscribe("oracle/lab/#", heard)
    common = ("--site", str(site), "--slot", "0.0667", "--broker", broker, "--max-latency", "0.5",
              "--session", "none")  # fmt: skip
    areas = [
        subprocess.Popen([sys.executable, "-m", "oracle_radar.cli", "serve", "--poses",
                          str(simulated / "poses.json"), "--area", name, "--idle-exit", "2",
                          *common], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for name in ("west", "east")
    ]  # fmt: skip
    bmap = subprocess.Popen([sys.executable, "-m", "oracle_radar.cli", "map", "--idle-exit", "3",
                             *common[:-2]], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip
    for p in areas:
        assert "fusing radars" in p.stdout.readline()
    assert "building map of lab" in bmap.stdout.readline()
    assert online.wait(10)
    node = run_oracle("node", "--broker", broker, "--replay", str(simulated / "recording.jsonl"))
    assert node.returncode == 0, node.stderr
    for p in [*areas, bmap]:
        out, err = p.communicate(timeout=60)
        assert p.returncode == 0, err
    client.close()
    assert "hand-overs" in out
    slots = [json.loads(b) for b in got.get("oracle/lab/tracks", [])]
    assert len(slots) > 50
    ids = {tr["id"] for s in slots for tr in s["tracks"]}
    assert 1 <= len(ids) <= 6, ids
    for s in slots:
        for tr in s["tracks"]:
            assert -0.1 <= tr["x"] <= 7.1 and -0.1 <= tr["y"] <= 4.1
    assert len(got.get("oracle/lab/areas/west/fused", [])) > 50
    assert len(got.get("oracle/lab/areas/east/fused", [])) > 50
    zone = [json.loads(b) for b in got.get("oracle/lab/zones/all", [])]
    assert max(z["count"] for z in zone) >= 1
    assert got["oracle/lab/status"][-1] == b"offline"


def test_an_area_process_that_dies_costs_only_its_own_area(simulated, broker, tmp_path):
    """Mid-run, the east area's fusion process is killed: the map keeps publishing the
    building's slots from the west area (each waits at most the map's latency for the dead
    area, none once it has been quiet for a while), and what it reports from then on lies
    on the west area's side of the floor."""
    import signal
    import threading
    import time

    from oracle_radar.service.bus import MqttBus, parse_address

    host, port = parse_address(broker)
    names = read_poses(simulated / "poses.json").names
    west = {"radars": names[:2], "floor": [[0, 0], [3.5, 0], [3.5, 4], [0, 4]]}
    east = {"radars": names[2:], "floor": [[3.5, 0], [7, 0], [7, 4], [3.5, 4]]}
    site = tmp_path / "site.json"
    site.write_text(json.dumps({"name": "lab", "areas": {"west": west, "east": east}}))
    slots: list[tuple[float, dict]] = []  # (arrival, payload) of the building's slots
    enough = threading.Event()
    after_kill = threading.Event()
    killed_at: list[float] = []

    def heard(topic: str, payload: bytes) -> None:
        slots.append((time.monotonic(), json.loads(payload)))
        if len(slots) >= 30:
            enough.set()
        if killed_at and sum(1 for t, _ in slots if t > killed_at[0] + 2.5) >= 10:
            after_kill.set()

    client = MqttBus(host, port)
    client.subscribe("oracle/lab/tracks", heard)
    common = ("--site", str(site), "--slot", "0.0667", "--broker", broker, "--session", "none")
    areas = {
        name: subprocess.Popen([sys.executable, "-m", "oracle_radar.cli", "serve", "--poses",
                                str(simulated / "poses.json"), "--area", name, "--idle-exit",
                                "2", "--max-latency", "0.3", *common], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
        for name in ("west", "east")
    }  # fmt: skip
    bmap = subprocess.Popen([sys.executable, "-m", "oracle_radar.cli", "map", "--idle-exit", "3",
                             "--max-latency", "0.5", *common], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    for p in areas.values():
        assert "fusing radars" in p.stdout.readline()
    assert "building map of lab" in bmap.stdout.readline()
    node = subprocess.Popen([sys.executable, "-m", "oracle_radar.cli", "node", "--broker", broker,
                             "--replay", str(simulated / "recording.jsonl")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    assert enough.wait(20)
    areas["east"].send_signal(signal.SIGKILL)
    killed_at.append(time.monotonic())
    assert after_kill.wait(20), len(slots)
    node.communicate(timeout=30)
    areas["west"].communicate(timeout=30)
    areas["east"].wait(timeout=10)
    _, err = bmap.communicate(timeout=30)
    assert bmap.returncode == 0, err
    client.close()
    k = killed_at[0]
    later = [(t, s) for t, s in slots if t > k + 2.5]
    gaps = np.diff([t for t, _ in slots if t > k])
    assert gaps.max() < 0.5 + 0.6, gaps.max()  # the latency, and a loaded machine's slack
    xs = [tr["x"] for _, s in later for tr in s["tracks"]]
    assert xs and max(xs) <= 3.5 + 0.5 + 0.3  # west's floor (and its margin, a track's step)


def test_areas_on_their_own_brokers_bridged_to_the_centre(simulated, tmp_path) -> None:
    """Each area's radars and fusion service on the area's own mosquitto, bridged to the
    site's central one where the map runs (oracle broker-setup --bridge's topics): the
    building's tracks come from both areas; when the east broker dies, the map goes on
    with the west area's tracks (only that area's output is lost)."""
    import threading
    import time

    from oracle_radar.service.broker import LocalBroker
    from oracle_radar.service.bus import MqttBus, parse_address

    names = read_poses(simulated / "poses.json").names
    west = {"radars": names[:2], "floor": [[0, 0], [3.5, 0], [3.5, 4], [0, 4]]}
    east = {"radars": names[2:], "floor": [[3.5, 0], [7, 0], [7, 4], [3.5, 4]]}
    site = tmp_path / "site.json"
    site.write_text(json.dumps({"name": "lab", "areas": {"west": west, "east": east}}))
    with LocalBroker(tmp_path / "centre") as centre:
        brokers = {
            name: LocalBroker(tmp_path / name, bridge_to=centre.address)
            for name in ("west", "east")
        }
        try:
            slots: list[tuple[float, dict]] = []
            both = threading.Event()
            after: list[float] = []
            went_on = threading.Event()

            def heard(topic: str, payload: bytes) -> None:
                s = json.loads(payload)
                slots.append((time.monotonic(), s))
                xs = [tr["x"] for _, s in slots for tr in s["tracks"]]
                if xs and min(xs) < 3.0 and max(xs) > 4.0:
                    both.set()
                if after and sum(1 for t, _ in slots if t > after[0] + 2.5) >= 10:
                    went_on.set()

            client = MqttBus(*parse_address(centre.address))
            client.subscribe("oracle/lab/tracks", heard)
            procs = [
                _bg("serve", "--poses", str(simulated / "poses.json"), "--site", str(site),
                    "--area", name, "--slot", "0.0667", "--broker", brokers[name].address,
                    "--session", "none", "--idle-exit", "2", "--max-latency", "0.3")
                for name in ("west", "east")
            ]  # fmt: skip
            bmap = _bg("map", "--site", str(site), "--slot", "0.0667", "--broker", centre.address,
                       "--session", "none", "--idle-exit", "3", "--max-latency", "0.5")  # fmt: skip
            for p in procs:
                assert "fusing radars" in p.stdout.readline()
            assert "building map of lab" in bmap.stdout.readline()
            nodes = [
                _bg("node", "--broker", brokers[name].address, "--replay",
                    str(simulated / "recording.jsonl"), "--radars", ",".join(area["radars"]))
                for name, area in (("west", west), ("east", east))
            ]  # fmt: skip
            assert both.wait(20), "the building's tracks never came from both areas"
            brokers["east"].kill()
            after.append(time.monotonic())
            assert went_on.wait(20), len(slots)
            for p in [*nodes, procs[0]]:
                p.communicate(timeout=30)
            procs[1].kill()
            procs[1].communicate(timeout=10)
            _, err = bmap.communicate(timeout=30)
            assert bmap.returncode == 0, err
            client.close()
        finally:
            for b in brokers.values():
                if b.proc.poll() is None:
                    b.close()
    later = [s for t, s in slots if t > after[0] + 2.5]
    xs = [tr["x"] for s in later for tr in s["tracks"]]
    assert xs and max(xs) <= 3.5 + 0.5 + 0.3


def test_broker_setup_writes_an_area_brokers_bridge(tmp_path) -> None:
    """``oracle broker-setup --bridge``: the bridge's topics and the central broker's
    bridge account in mosquitto's configuration; the central setup has that account in
    its ACL; an address that is not host:port is refused, naming it."""
    centre = tmp_path / "centre"
    p = run_oracle("broker-setup", "--radars", "r1,r2", "-o", str(centre))
    assert p.returncode == 0, p.stderr
    acl = (centre / "acl").read_text()
    assert "user bridge\ntopic readwrite oracle/radar/#\ntopic readwrite oracle/+/areas/#" in acl
    area = tmp_path / "west"
    p = run_oracle("broker-setup", "--radars", "r1", "-o", str(area), "--bridge",
                   "10.0.0.5:1883", "--bridge-password-file",
                   str(centre / "accounts" / "bridge.password"))  # fmt: skip
    assert p.returncode == 0, p.stderr
    conf = (area / "mosquitto.conf").read_text()
    password = (centre / "accounts" / "bridge.password").read_text().strip()
    for line in ("connection west", "address 10.0.0.5:1883", "topic oracle/radar/# both 1",
                 "topic oracle/+/areas/# out 1", "remote_username bridge",
                 f"remote_password {password}", "try_private true"):  # fmt: skip
        assert line in conf.splitlines(), line
    assert (area / "mosquitto.conf").stat().st_mode & 0o077 == 0  # (a password in it)
    p = run_oracle(
        "broker-setup", "--radars", "r1", "-o", str(tmp_path / "x"), "--bridge", "nohost"
    )
    assert p.returncode != 0 and "'nohost'" in p.stderr


def test_a_secured_area_broker_bridges_as_the_centres_bridge_account(tmp_path) -> None:
    """Two brokers set up by ``oracle broker-setup``, the area's with ``--bridge``, run for
    real: a radar's message on the area's broker reaches the centre's fusion account and
    one on the centre reaches the area's, the area's slots go out to the centre, and what
    the bridge does not carry (``oracle/fused``) stays in the area."""
    import getpass
    import threading

    from oracle_radar.service.broker import LocalBroker, free_port
    from oracle_radar.service.bus import MqttAuth, MqttBus, read_password

    user = getpass.getuser()
    pc, pw_ = free_port(), free_port()
    centre, west = tmp_path / "centre", tmp_path / "west"
    for args in (
        ("--radars", "r1,r2", "-o", str(centre), "--port", str(pc)),
        ("--radars", "r1", "-o", str(west), "--port", str(pw_), "--bridge", f"127.0.0.1:{pc}",
         "--bridge-password-file", str(centre / "accounts" / "bridge.password")),
    ):  # fmt: skip
        p = run_oracle("broker-setup", *args, "--bind", "127.0.0.1", "--run-as", user)
        assert p.returncode == 0, p.stderr

    def auth(setup, account):
        return MqttAuth(account, read_password(str(setup / "accounts" / f"{account}.password")))

    got: dict[str, list[bytes]] = {}
    arrived = {k: threading.Event() for k in ("radar at centre", "slot at centre", "radar at west")}

    def heard(where):
        def on(topic: str, payload: bytes) -> None:
            got.setdefault(f"{where} {topic}", []).append(payload)
            kind = "slot" if "/areas/" in topic else "radar" if "/radar/" in topic else None
            if kind:
                arrived[f"{kind} at {where}"].set()

        return on

    with LocalBroker(tmp_path / "run-c", port=pc, config=centre / "mosquitto.conf"):
        with LocalBroker(tmp_path / "run-w", port=pw_, config=west / "mosquitto.conf"):
            c_fusion = MqttBus("127.0.0.1", pc, auth=auth(centre, "fusion"))
            w_fusion = MqttBus("127.0.0.1", pw_, auth=auth(west, "fusion"))
            for topic in ("oracle/radar/#", "oracle/lab/areas/#", "oracle/fused"):
                c_fusion.subscribe(topic, heard("centre"))
            w_fusion.subscribe("oracle/radar/r2", heard("west"))
            w_r1 = MqttBus("127.0.0.1", pw_, auth=auth(west, "r1"))
            c_r2 = MqttBus("127.0.0.1", pc, auth=auth(centre, "r2"))
            for _ in range(100):  # (until the bridge has connected)
                w_r1.publish("oracle/radar/r1", b'{"r1": 1}')
                c_r2.publish("oracle/radar/r2", b'{"r2": 1}')
                w_fusion.publish("oracle/fused", b'{"stays": 1}')
                w_fusion.publish("oracle/lab/areas/west/fused", b'{"slot": 1}')
                if all(e.wait(0.1) for e in arrived.values()):
                    break
            for c in (w_r1, c_r2, w_fusion, c_fusion):
                c.close()
    assert all(e.is_set() for e in arrived.values()), sorted(got)
    assert got["centre oracle/radar/r1"][0] == b'{"r1": 1}'
    assert "centre oracle/fused" not in got
    assert "centre oracle/radar/r2" in got  # (the centre's own radar, heard there)


def test_aligned_centres_step_the_same_slots_whatever_their_first_message() -> None:
    """Two areas' fusion centers that started from different messages, ``aligned``: their
    slots end on the same whole multiples of the slot length, so the map joins slot k of
    one with slot k of the other; unaligned, the first message sets the grid as before."""
    from oracle_radar.fusion import FusionCenter, FusionConfig
    from oracle_radar.models.pose import Pose2D

    T = 1 / 15
    poses = {"r1": Pose2D(0.0, 0.0, 0.0)}

    def first_slots(t_first: float, aligned: bool) -> list[float]:
        c = FusionCenter(poses, FusionConfig(slot_s=T), aligned=aligned)
        for k in range(20):
            c.push(
                {
                    "radar": "r1",
                    "t": t_first + k * T,
                    "tracks": [
                        {"id": 1, "state": [1.0, 2.0, 0.0, 0.0], "cov": (0.01 * np.eye(4)).tolist()}
                    ],
                }
            )
        return [s.t for s in c.step(t_first + 2.0)]  # fmt: skip

    a = first_slots(1_766_000_000.013, True)
    b = first_slots(1_766_000_000.051, True)
    assert len(a) > 10 and len(b) > 10
    for t in (*a, *b):
        assert abs(t / T - round(t / T)) < 1e-4
    assert set(np.round(np.array(a) / T).astype(np.int64)) & set(
        np.round(np.array(b) / T).astype(np.int64)
    )
    u = first_slots(1_766_000_000.013, False)
    assert u[0] == pytest.approx(1_766_000_000.013 - T, abs=1e-6)  # tau_0: a slot before it
    assert a[0] <= 1_766_000_000.013 - T < a[0] + T


def test_the_clients_sockets_send_small_messages_at_once(broker) -> None:
    """The bus's client turns Nagle's algorithm off (a slot's message would otherwise wait
    for the acknowledgement of the one before, up to 40 ms), and so does the broker."""
    import socket

    from oracle_radar.service.bus import MqttBus, parse_address

    client = MqttBus(*parse_address(broker))
    try:
        sock = client.client.socket()
        assert sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY) != 0
    finally:
        client.close()


@pytest.mark.skipif(not shutil.which("mosquitto"), reason="the bridged brokers are mosquitto")
def test_bench_building_live_runs_a_small_floor_as_processes_through_bridges() -> None:
    """``oracle bench building --live`` on a small floor: a building slot for (nearly)
    every slot an area published (one whose every area message reaches the map after it
    stepped the next is lost, counted late), each after the areas' own wait for late
    messages (0.1 s), the live tracks scoring as the offline fusion of the same track sets
    (the areas' slots on one grid)."""
    p = run_oracle("bench", "building", "--live", "--radars", "4", "--people", "3",
                   "--duration", "8")  # fmt: skip
    assert p.returncode == 0, p.stderr
    row = next(line for line in p.stdout.splitlines() if re.match(r"\| \d", line))
    cells = [c.strip() for c in row.strip("|").split("|")]
    heard, missing = re.match(r"(\d+) \((\d+)\)", cells[2]).groups()
    assert int(heard) >= 8 * 15 * 0.9 and int(missing) <= 2, row
    p50, p99, _ = (float(v) for v in cells[4].split(" / "))
    assert 100 <= p50 <= p99 < 2000, row
    live, offline = (float(v) for v in re.match(r"([\d.]+) \(([\d.]+)\)", cells[5]).groups())
    assert abs(live - offline) <= 3.0, row


def test_self_calibrated_hall_poses_are_anchored_by_the_centre_radar() -> None:
    """``oracle bench building --self-calibrated``'s poses: the reference is the radar
    nearest the hall's centre and lands exactly on its true pose (the anchor), every radar
    placed has its errors against the truth, and each is a number."""
    from oracle_radar.bench.building import self_calibrated_poses
    from oracle_radar.bench.speed import hall_scenario
    from oracle_radar.sim.cache import cached_simulate

    poses, errors = self_calibrated_poses(4, 3, 20.0)
    sim = cached_simulate(hall_scenario(4, 3, 20.0))
    centre = np.array([sim.room.width_m, sim.room.depth_m]) / 2
    nearest = min(sim.poses.poses, key=lambda r: np.hypot(*(sim.poses.poses[r].t - centre)))
    assert errors[nearest] == pytest.approx((0.0, 0.0), abs=1e-9)
    assert set(errors) == set(poses.poses) <= set(sim.poses.poses)
    assert all(np.isfinite(e).all() for e in errors.values())
