"""Formats: round trips and malformed input (oracle: the spec in shared/spec/formats.md)."""

from __future__ import annotations

import gzip
import json
import math
import re
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import run_oracle
from oracle_radar.io import (
    FormatError,
    PoseSet,
    RadarMessage,
    TrackTable,
    iter_recording,
    parse_message,
    read_fused,
    read_poses,
    read_recording,
    read_truth,
    ti,
    write_fused,
    write_poses,
    write_recording,
    write_truth,
)
from oracle_radar.models.pose import Pose2D

SPEC_EXAMPLE = {
    "radar": "r2",
    "t": 12.3456,
    "frame": 185,
    "tracks": [
        {
            "id": 7,
            "state": [0.41, 2.90, -0.30, 0.85],
            "cov": [[0.01, 0, 0, 0], [0, 0.01, 0, 0], [0, 0, 0.2, 0], [0, 0, 0, 0.2]],
        }
    ],
    "points": [[0.40, 2.95, 0.10, -0.62, 18.5]],
    "rx": 12.3571,
}


def _random_message(rng: np.random.Generator, radar: str, t: float) -> RadarMessage:
    n = int(rng.integers(0, 4))
    A = rng.normal(size=(n, 4, 4))
    covs = A @ np.swapaxes(A, -1, -2) + 0.01 * np.eye(4)
    return RadarMessage.with_tracks(
        radar,
        t,
        rng.choice(1000, n, replace=False),
        rng.normal(size=(n, 4)),
        covs,
        frame=int(t * 15),
        points=rng.normal(size=(int(rng.integers(0, 6)), 5)),
        rx=t + 0.01,
    )


def test_spec_example_parses() -> None:
    m = parse_message(SPEC_EXAMPLE)
    assert m.radar == "r2" and m.t == 12.3456 and m.frame == 185 and m.rx == 12.3571
    assert m.track_ids.tolist() == [7]
    np.testing.assert_array_equal(m.states[0], [0.41, 2.90, -0.30, 0.85])
    assert m.points.shape == (1, 5)


@pytest.mark.parametrize("suffix", [".jsonl", ".jsonl.gz"])
def test_recording_round_trip_is_exact(tmp_path, rng, suffix) -> None:
    msgs = [_random_message(rng, f"r{k % 3}", 0.05 * k) for k in range(50)]
    path = tmp_path / f"rec{suffix}"
    assert write_recording(path, msgs) == 50
    back = read_recording(path)
    assert len(back) == 50
    for a, b in zip(msgs, back, strict=True):
        assert (a.radar, a.t, a.frame, a.rx) == (b.radar, b.t, b.frame, b.rx)
        np.testing.assert_array_equal(a.track_ids, b.track_ids)
        np.testing.assert_array_equal(a.states, b.states)
        np.testing.assert_array_equal(a.covs, b.covs)
        np.testing.assert_array_equal(a.points, b.points)
    if suffix.endswith(".gz"):
        with gzip.open(path, "rt") as fh:
            assert json.loads(fh.readline())["radar"] == "r0"


def test_recording_streams_lazily(tmp_path) -> None:
    """The reader yields good lines before it reaches a broken one (no load-everything)."""
    path = tmp_path / "rec.jsonl"
    good = json.dumps({"radar": "a", "t": 1.0, "tracks": []})
    path.write_text(good + "\n\n" + good.replace("1.0", "2.0") + "\n{broken\n")
    it = iter_recording(path)
    assert next(it).t == 1.0
    assert next(it).t == 2.0
    with pytest.raises(FormatError) as ei:
        next(it)
    assert f"{path}:4:" in str(ei.value) and "invalid JSON" in str(ei.value)


def test_skip_mode_counts_bad_lines(tmp_path) -> None:
    path = tmp_path / "rec.jsonl"
    lines = [
        json.dumps({"radar": "a", "t": 1.0, "tracks": []}),
        "[1, 2]",
        json.dumps({"radar": "a", "t": "x", "tracks": []}),
        json.dumps({"radar": "a", "t": 2.0, "points": []}),
    ]
    path.write_text("\n".join(lines) + "\n")
    errors: list[FormatError] = []
    msgs = list(iter_recording(path, on_error="skip", errors=errors))
    assert [m.t for m in msgs] == [1.0, 2.0]
    assert [e.line for e in errors] == [2, 3]
    assert errors[1].field == "t"


def _with(**changes):
    obj = json.loads(json.dumps(SPEC_EXAMPLE))
    for k, v in changes.items():
        if v is None:
            obj.pop(k, None)
        else:
            obj[k] = v
    return obj


BAD_TRACK_COV = [[1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
ASYM_COV = [[1, 0.5, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]


@pytest.mark.parametrize(
    ("obj", "field", "reason"),
    [
        (_with(radar=None), "radar", "required"),
        (_with(radar=""), "radar", "required"),
        (_with(t=None), "t", "required"),
        (_with(t="12"), "t", "expected a number"),
        (_with(frame=1.5), "frame", "integer"),
        (_with(tracks=None, points=None), "", "at least one"),
        (_with(tracks={"id": 1}), "tracks", "list"),
        (
            _with(tracks=[{"id": 1, "state": [0, 0, 0], "cov": SPEC_EXAMPLE["tracks"][0]["cov"]}]),
            "tracks[0].state",
            "shape",
        ),
        (
            _with(
                tracks=[
                    {
                        "id": 1,
                        "state": [0, 0, 0, float("nan")],
                        "cov": SPEC_EXAMPLE["tracks"][0]["cov"],
                    }
                ]
            ),
            "tracks[0].state",
            "NaN",
        ),
        (
            _with(tracks=[{"id": 1, "state": [0, 0, 0, 0], "cov": BAD_TRACK_COV}]),
            "tracks[0].cov",
            "positive semi-definite",
        ),
        (
            _with(tracks=[{"id": 1, "state": [0, 0, 0, 0], "cov": ASYM_COV}]),
            "tracks[0].cov",
            "positive semi-definite",
        ),
        (
            _with(tracks=[{"id": "7", "state": [0, 0, 0, 0], "cov": ASYM_COV}]),
            "tracks[0].id",
            "integer",
        ),
        (_with(points=[[1, 2, 3], [1, 2]]), "points", "equal length"),
        (_with(points=[[1, float("inf"), 0, 0, 0]]), "points[0]", "NaN"),
        # integers beyond the float range (JSON allows them) are errors, not crashes
        (_with(t=10**400), "t", "not a finite number"),
        (_with(rx=-(10**400)), "rx", "not a finite number"),
        (_with(points=[[10**400, 0, 0, 0, 0]]), "points", "numeric"),
        (
            _with(tracks=[{"id": 1, "state": [10**400, 0, 0, 0], "cov": ASYM_COV}]),
            "tracks[0].state",
            "numeric",
        ),
        (
            _with(tracks=[{"id": 2**64, "state": [0, 0, 0, 0], "cov": ASYM_COV}]),
            "tracks[0].id",
            "64-bit",
        ),
    ],
)
def test_malformed_messages_name_line_and_field(obj, field, reason) -> None:
    with pytest.raises(FormatError) as ei:
        parse_message(obj, source="rec.jsonl", line=9)
    msg = str(ei.value)
    assert msg.startswith("rec.jsonl:9:")
    assert ei.value.field == field
    assert reason in msg


def test_duplicate_track_ids_rejected() -> None:
    tr = SPEC_EXAMPLE["tracks"][0]
    with pytest.raises(FormatError, match="duplicate track id 7"):
        parse_message(_with(tracks=[tr, tr]))


def test_drop_bad_tracks_keeps_the_good_ones() -> None:
    good = SPEC_EXAMPLE["tracks"][0]
    bad = {"id": 8, "state": [0, 0, 0, 0], "cov": BAD_TRACK_COV}
    m = parse_message(_with(tracks=[bad, good]), drop_bad_tracks=True)
    assert m.track_ids.tolist() == [7]
    assert m.extra["dropped_tracks"] == 1


def test_message_arrays_are_read_only() -> None:
    m = parse_message(SPEC_EXAMPLE)
    with pytest.raises(ValueError):
        m.states[0, 0] = 1.0


def test_poses_round_trip_and_relative(tmp_path) -> None:
    ps = PoseSet(
        {"r1": Pose2D.from_deg(1.0, 2.0, 30.0), "r2": Pose2D.from_deg(3.41, 1.22, -87.9)},
        reference="world",
        info={"r2": {"pairs": 3}},
    )
    path = tmp_path / "poses.json"
    write_poses(path, ps)
    back = read_poses(path)
    assert back.reference == "world" and back.names == ["r1", "r2"]
    assert back.info["r2"]["pairs"] == 3
    assert back.poses["r2"].theta_deg == pytest.approx(-87.9)
    rel = back.relative_to("r1")
    assert rel.poses["r1"].x_m == pytest.approx(0.0, abs=1e-12)
    assert rel.poses["r1"].theta_rad == pytest.approx(0.0, abs=1e-12)
    # composing back gives the original pose of r2
    p = back.poses["r1"].compose(rel.poses["r2"])
    assert (p.x_m, p.y_m, p.theta_deg) == pytest.approx((3.41, 1.22, -87.9))


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ('{"radars": {}}', "radars"),
        ('{"radars": {"r1": {"x": 0, "y": 0}}}', "radars.r1.theta_deg"),
        ('{"radars": {"r1": {"x": "0", "y": 0, "theta_deg": 0}}}', "radars.r1.x"),
        ('{"reference": 3, "radars": {"r1": {"x": 0, "y": 0, "theta_deg": 0}}}', "reference"),
    ],
)
def test_malformed_poses(tmp_path, text, field) -> None:
    path = tmp_path / "p.json"
    path.write_text(text)
    with pytest.raises(FormatError) as ei:
        read_poses(path)
    assert ei.value.field == field and str(path) in str(ei.value)


def test_poses_invalid_json_names_line(tmp_path) -> None:
    path = tmp_path / "p.json"
    path.write_text('{\n "radars": {\n ,}\n}')
    with pytest.raises(FormatError) as ei:
        read_poses(path)
    assert ei.value.line == 3


def test_pose_changes_round_trip_to_the_last_bit(tmp_path) -> None:
    from oracle_radar.io.poses import PoseChange, read_pose_changes

    changes = [
        PoseChange.from_values(40, "r3", 1 / 3, -2.0 / 7, 91.0 / 3),
        PoseChange.from_values(7, "r2", 0.1, 0.2, -179.999),
    ]
    path = tmp_path / "c.jsonl"
    path.write_text("".join(json.dumps(c.to_dict()) + "\n\n" for c in changes))
    back = read_pose_changes(path)
    assert back == sorted(changes, key=lambda c: c.slot)  # in slot order, poses exact


@pytest.mark.parametrize(
    ("line", "field"),
    [
        ('{"radar": "r1", "x": 0, "y": 0, "theta_deg": 0}', "slot"),
        ('{"slot": -1, "radar": "r1", "x": 0, "y": 0, "theta_deg": 0}', "slot"),
        ('{"slot": 3, "x": 0, "y": 0, "theta_deg": 0}', "radar"),
        ('{"slot": 3, "radar": "r1", "x": NaN, "y": 0, "theta_deg": 0}', "x"),
        ('{"slot": 3, "radar": "r1", "x": 0, "y": 0}', "theta_deg"),
        ("[1, 2]", ""),
        ("{", ""),
    ],
)
def test_malformed_pose_changes_name_line_and_field(tmp_path, line, field) -> None:
    from oracle_radar.io.poses import read_pose_changes

    path = tmp_path / "c.jsonl"
    ok = '{"slot": 1, "radar": "r1", "x": 0, "y": 0, "theta_deg": 0}'
    path.write_text(ok + "\n" + line + "\n")
    with pytest.raises(FormatError) as ei:
        read_pose_changes(path)
    assert ei.value.line == 2 and ei.value.field == field and str(path) in str(ei.value)


def test_tables_round_trip(tmp_path, rng) -> None:
    t = np.repeat(np.arange(10) * 0.02, 2)
    truth = TrackTable(t, np.tile([1, 2], 10), rng.uniform(0, 5, (20, 2)))
    write_truth(tmp_path / "t.csv", truth)
    back = read_truth(tmp_path / "t.csv")
    np.testing.assert_allclose(back.xy, truth.xy, atol=5e-5)
    assert back.ids.tolist() == truth.ids.tolist()
    fused = TrackTable(t, np.tile([4, 9], 10), rng.uniform(0, 5, (20, 2)), rng.normal(size=(20, 2)))
    write_fused(tmp_path / "f.csv", fused)
    back = read_fused(tmp_path / "f.csv")
    np.testing.assert_allclose(back.v, fused.v, atol=5e-5)
    assert (tmp_path / "f.csv").read_text().splitlines()[0] == "t,track_id,x,y,vx,vy"
    assert (tmp_path / "t.csv").read_text().splitlines()[0] == "t,person,x,y"


@pytest.mark.parametrize(
    ("text", "line", "field"),
    [
        ("t,person,x\n0,1,2\n", 1, ""),
        ("t,person,x,y\n0,1,2,3\n0.1,1,abc,3\n", 3, "x"),
        ("t,person,x,y\n0,1.5,2,3\n", 2, "person"),
        ("t,person,x,y\n0,1,2,nan\n", 2, "y"),
        ("t,person,x,y\n0,1,2\n", 2, "y"),
        ("", 1, ""),
    ],
)
def test_malformed_truth(tmp_path, text, line, field) -> None:
    path = tmp_path / "t.csv"
    path.write_text(text)
    with pytest.raises(FormatError) as ei:
        read_truth(path)
    assert ei.value.line == line and ei.value.field == field


def test_missing_file_is_a_format_error(tmp_path) -> None:
    with pytest.raises(FormatError, match="cannot open"):
        read_recording(tmp_path / "nope.jsonl")


def test_real_bristol_recording_streams(shared_data) -> None:
    """A real recording by other people (points only, three radars) reads cleanly."""
    path = shared_data / "bristol" / "two-people-Apr-13-18-40-14.jsonl.gz"
    it = iter_recording(path)
    first = [next(it) for _ in range(30)]
    assert {m.radar for m in first} == {"ori", "side", "top"}
    assert all(m.points is not None and m.points.shape[1] == 5 and not m.has_tracks for m in first)
    poses = read_poses(shared_data / "bristol" / "poses-configured.json")
    assert {"side", "top"} <= set(poses.names)


# --------------------------------------------------------------------------- TI UART frames
# A test-side encoder of TI's 3D People Tracking frames, written from the layout in
# shared/data/README.md and TI's TLV definitions (struct formats, not the parser's code).

TI_UNITS = (0.01, 0.01, 0.00028, 0.00025, 0.04)  # elevation, azimuth, doppler, range, snr


def _tlv(kind: int, body: bytes) -> bytes:
    return struct.pack("<2I", kind, len(body)) + body


def _ti_frame(number: int, points=(), targets=(), presence: bool = True) -> bytes:
    """points: raw (el int8, az int8, doppler int16, range uint16, snr uint16);
    targets: (tid, (x, y, z), (vx, vy, vz))."""
    tlvs = []
    if points:
        body = struct.pack("<5f", *TI_UNITS) + b"".join(struct.pack("<2bh2H", *p) for p in points)
        tlvs.append(_tlv(1020, body))
    if targets:
        recs = [
            struct.pack("<I27f", tid, *pos, *vel, 0, 0, 0, *([0.0] * 16), 2.5, 0.9)
            for tid, pos, vel in targets
        ]
        tlvs.append(_tlv(1010, b"".join(recs)))
        tlvs.append(_tlv(1011, bytes(len(points))))
    if presence:
        tlvs.append(_tlv(1021, struct.pack("<I", 1)))
    payload = b"".join(tlvs)
    total = 40 + len(payload)
    total += -total % 32  # the demo pads frames to 32 bytes
    head = ti.MAGIC + struct.pack(
        "<8I", 0x03050004, total, 0xA6843, number, 0, len(points), len(tlvs), 0
    )
    return (head + payload).ljust(total, b"\0")


def _ti_stream(n: int = 6) -> tuple[bytes, list[tuple[int, int]]]:
    """n frames of one or two people, and each frame's byte span."""
    out, spans = b"", []
    for k in range(1, n + 1):
        pts = [(-5, 10 * k % 60, 100 - 7 * k, 8000 + 40 * k, 250), (3, -20, -50, 12000, 120)]
        tg = [(0, (0.5, 2.0 + 0.05 * k, -0.4), (0.1, 0.9, 0.0))]
        if k % 2:
            tg.append((1, (-1.0, 3.0, -0.5), (0.0, -0.3, 0.0)))
        f = _ti_frame(k, pts, tg)
        spans.append((len(out), len(out) + len(f)))
        out += f
    return out, spans


def _same_frame(a: ti.TIFrame, b: ti.TIFrame) -> bool:
    return (
        a.frame == b.frame
        and np.array_equal(a.points, b.points)
        and np.array_equal(a.target_ids, b.target_ids)
        and np.array_equal(a.targets, b.targets)
    )


def test_ti_frame_decodes_points_and_targets_as_encoded() -> None:
    """Textbook recomputation: each point is range x unit etc., then x = r cos(el) sin(az),
    y = r cos(el) cos(az), z = r sin(el); targets are read back as packed (float32)."""
    pts = [(-10, 52, -100, 8000, 250), (0, 0, 3, 4000, 25)]
    tg = [(7, (1.0, 2.5, -0.25), (0.5, -0.75, 0.0)), (3, (-2.0, 4.0, 0.5), (0.0, 0.25, 0.125))]
    f = ti.parse_frame(_ti_frame(42, pts, tg))
    assert f is not None and f.frame == 42 and f.n_detected == 2 and not f.damaged
    for (el_i, az_i, dop_i, r_i, snr_i), row in zip(pts, f.points, strict=True):
        u = [float(np.float32(v)) for v in TI_UNITS]  # the units as sent (float32)
        el, az, r = el_i * u[0], az_i * u[1], r_i * u[3]
        want = [
            r * math.cos(el) * math.sin(az),
            r * math.cos(el) * math.cos(az),
            r * math.sin(el),
            dop_i * u[2],
            snr_i * u[4],
        ]
        np.testing.assert_allclose(row, want, rtol=1e-12, atol=1e-12)
    assert f.target_ids.tolist() == [7, 3]
    np.testing.assert_array_equal(f.targets[:, :6], [[*p, *v] for _, p, v in tg])


def test_ti_messages_level_a_tilted_radar_and_give_fresh_ids_to_reused_ones() -> None:
    tilt = math.radians(15.0)
    r = 3.0
    # a point and a target level with the antenna, straight ahead, seen by a radar tilted
    # down by 15 deg: antenna frame (0, r cos, r sin) (above boresight), levelled (0, r, 0)
    el_i = round(15.0 / math.degrees(0.01))  # 26 units of 0.01 rad
    frames = [
        _ti_frame(
            1,
            [(el_i, 0, 0, 12000, 100)],
            [
                (
                    0,
                    (0.0, r * math.cos(tilt), r * math.sin(tilt)),
                    (0.0, math.cos(tilt), math.sin(tilt)),
                )
            ],
        ),
        _ti_frame(2, [(el_i, 0, 0, 12000, 100)], [(0, (0.0, 2.9, -0.8), (0, 1, 0))]),
        _ti_frame(3, [], []),  # nobody tracked: TI's id 0 is free again
        _ti_frame(4, [(el_i, 0, 0, 12000, 100)], [(0, (1.0, 2.0, -0.5), (0, 0, 0))]),
    ]
    parsed = [ti.parse_frame(b) for b in frames]
    msgs = list(ti.ti_messages(parsed, "r9", frame_period_s=0.05, t0=10.0, elevation_tilt_deg=15.0))
    assert [m.t for m in msgs] == pytest.approx([10.0, 10.05, 10.1, 10.15])
    assert [m.track_ids.tolist() for m in msgs] == [[0], [0], [], [1]]
    np.testing.assert_allclose(msgs[0].states[0], [0.0, r, 0.0, 1.0], atol=1e-6)
    el = el_i * float(np.float32(0.01))
    p = msgs[0].points[0]  # the point: range 3 m at elevation 0.26 rad, levelled
    np.testing.assert_allclose(
        p[1:3], [3 * math.cos(el - tilt), 3 * math.sin(el - tilt)], atol=1e-9
    )
    assert msgs[0].covs[0] == pytest.approx(np.diag([0.01, 0.01, 0.25, 0.25]))
    assert all(m.radar == "r9" and m.frame == k + 1 for k, m in enumerate(msgs))


def test_ti_parser_keeps_every_intact_frame_around_damage() -> None:
    """Damage as real captures have it: a zeroed target list, a zeroed presence TLV, a
    frame cut short, junk between frames, a garbled magic word."""
    pts = [(0, 10, 5, 8000, 200)]
    one = [(0, (0.5, 2.0, -0.4), (0.1, 0.9, 0.0))]
    f2 = bytearray(_ti_frame(2, pts, one))
    at = 40 + 8 + 20 + 8  # the target list's TLV header, after the point cloud
    f2[at:] = bytes(len(f2) - at)
    f3 = bytearray(_ti_frame(3, pts, []))
    f3[40 + 8 + 28 :] = bytes(len(f3) - 40 - 8 - 28)  # only the presence TLV zeroed
    f4 = _ti_frame(4, pts, one)[:100]
    f6 = bytearray(_ti_frame(6, pts, one))
    f6[3] ^= 0xFF
    f8 = bytearray(_ti_frame(8, [*pts, (1, 2, 3, 9000, 90), (2, 3, 4, 9500, 80)], one))
    f8[40 + 8 + 20 + 8 + 3 :] = bytes(len(f8) - 79)  # zeroed from inside the second point
    data = (
        _ti_frame(1, pts, one)
        + bytes(f2)
        + bytes(f3)
        + f4
        + _ti_frame(5, pts, one)
        + b"\x07junk"
        + bytes(f6)
        + _ti_frame(7, pts, one)
        + bytes(f8)
    )
    stats = ti.TIStats()
    parser = ti.TIParser(stats=stats)
    frames = parser.feed(data) + parser.close()
    assert [f.frame for f in frames] == [1, 2, 3, 5, 7, 8]
    by = {f.frame: f for f in frames}
    # a point cloud zeroed from its second point on keeps its first; the target list is gone
    assert by[8].damaged and len(by[8].points) == 1 and by[8].target_ids is None
    np.testing.assert_array_equal(by[8].points, by[7].points)
    assert by[2].damaged and by[2].target_ids is None and len(by[2].points) == 1
    assert by[3].damaged and by[3].target_ids.tolist() == []  # no room left for a target
    assert not by[5].damaged and by[5].target_ids.tolist() == [0]
    assert stats.truncated == 1 and stats.damaged == 3 and stats.targets_unknown == 2
    assert stats.points_cut == 1 and stats.points_unknown == 0
    assert stats.skipped_bytes == 5 + len(f6) and stats.kept == 6
    msgs = list(ti.ti_messages(frames, "r1", frame_period_s=0.05))
    assert [m.frame for m in msgs] == [1, 3, 5, 7]  # frames 2 and 8: target list unknown
    assert [m.frame for m in ti.ti_messages(frames, "r1", frame_period_s=0.05, tracks=False)] == [
        1,
        2,
        3,
        5,
        7,
        8,
    ]


def test_ti_parser_drops_garbled_frame_numbers_and_follows_a_restart() -> None:
    nums = [1, 2, 3, 900_000, 4, 5, 2, 6, 1, 2, 3, 4]
    frames = [ti.parse_frame(_ti_frame(n, [], [])) for n in nums]
    parser = ti.TIParser()
    kept = parser.feed(b"".join(_ti_frame(n, [], []) for n in nums))
    assert len(frames) == len(nums)
    # 900000 is far ahead and 2 is behind: dropped; 1, 2, 3 in a row are a restart
    assert [f.frame for f in kept] == [1, 2, 3, 4, 5, 6, 3, 4]
    assert parser.stats.bad_number == 4 and parser.stats.restarts == 1


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    ops=st.lists(
        st.tuples(
            st.sampled_from(["zero", "junk", "delete"]),
            st.integers(0, 10_000),
            st.integers(1, 200),
            st.binary(min_size=1, max_size=8),
        ),
        max_size=3,
    ),
    chunk=st.integers(1, 4096),
)
def test_ti_parser_never_raises_and_keeps_untouched_frames(ops, chunk) -> None:
    """Any zeroed, overwritten or deleted runs of bytes, fed in any chunking: the parser
    never raises, returns every frame no damage touched exactly as it was (but for up to
    two frames after each damage, which a garbled frame number may cost), and anything
    else it returns is a frame it can read."""
    data, spans = _ti_stream(8)
    clean = {f.frame: f for f in ti.TIParser().feed(data)}
    buf = bytearray(data)
    origin = np.arange(len(data))  # each byte's offset in the clean stream
    hit = np.zeros(len(data), dtype=bool)  # clean bytes overwritten or deleted
    for kind, at, n, junk in ops:
        at %= len(buf)
        end = min(len(buf), at + n)
        hit[origin[at:end]] = True
        if kind == "zero":
            buf[at:end] = bytes(end - at)
        elif kind == "junk":
            buf[at:end] = (junk * n)[: end - at]
        else:
            del buf[at:end]
            origin = np.delete(origin, np.s_[at:end])
    touched = {k + 1 for k, (a, b) in enumerate(spans) if hit[a:b].any()}
    parser = ti.TIParser()
    out = []
    for i in range(0, len(buf), chunk):
        out += parser.feed(bytes(buf[i : i + chunk]))
    out += parser.close()
    got = {f.frame: f for f in out}
    intact = [k for k in clean if k not in touched]
    kept = [k for k in intact if k in got and _same_frame(got[k], clean[k])]
    assert len(kept) >= len(intact) - 2 * len(touched)
    for f in out:
        assert f.points is None or f.points.shape[1] == 5
        assert f.target_ids is None or len(f.target_ids) == len(f.targets)


def test_ti_config_reads_period_and_tilt(tmp_path, shared_data) -> None:
    cfg = ti.read_ti_config(shared_data / "ti" / "iwr6843-people-tracking-3d.cfg")
    assert (cfg.frame_period_s, cfg.height_m, cfg.elevation_tilt_deg) == (0.055, 2.0, 15.0)
    p = tmp_path / "new.cfg"
    p.write_text(
        "% newer demos\nsensorPosition 0 0 1.6 0 10 % x y h az el\nframeCfg 0 2 64 0 100 1 0\n"
    )
    cfg = ti.read_ti_config(p)
    assert (cfg.frame_period_s, cfg.height_m, cfg.elevation_tilt_deg) == (0.1, 1.6, 10.0)
    p.write_text("frameCfg 0 2 64 0 x 1 0\n")
    with pytest.raises(FormatError) as ei:
        ti.read_ti_config(p)
    assert ei.value.line == 1 and ei.value.field == "frameCfg"


def test_real_ti_capture(shared_data) -> None:
    """The real IWR6843 capture (392 frames, numbers 1-394, partly zeroed or garbled): every
    intact frame is kept, and what comes out is physically plausible."""
    path = shared_data / "ti" / "iwr6843-people-tracking-3d.bin"
    cfg = ti.read_ti_config(shared_data / "ti" / "iwr6843-people-tracking-3d.cfg")
    stats = ti.TIStats()
    frames = list(ti.read_ti(path, stats=stats))
    nums = [f.frame for f in frames]
    assert nums == sorted(set(nums))
    # 266 and 283 are not in the capture; 282 is cut short by what is left of 283
    assert sorted(set(range(1, 395)) - set(nums)) == [266, 282, 283]
    assert stats.truncated == 2 and stats.bad_header == 0 and stats.bad_number == 0
    assert all(f.points is not None for f in frames)
    # the same frames from any chunking (a serial port delivers whatever it has)
    parser, again = ti.TIParser(), []
    data = path.read_bytes()
    for i in range(0, len(data), 97):
        again += parser.feed(data[i : i + 97])
    assert [f.frame for f in again + parser.close()] == nums
    kw = {"frame_period_s": cfg.frame_period_s, "elevation_tilt_deg": cfg.elevation_tilt_deg}
    msgs = list(ti.ti_messages(frames, "ti", **kw))
    counts = [m.n_tracks for m in msgs]
    assert 150 < len(msgs) < len(frames) and max(counts) == 3 and min(counts) == 0  # 1-3 people
    xy = np.concatenate([m.states[:, :2] for m in msgs])
    # TI's tracker keeps its targets inside the cfg's boundaryBox (x -3..3, y 0..8)
    assert (np.abs(xy[:, 0]) <= 3.05).all() and ((xy[:, 1] >= -0.05) & (xy[:, 1] <= 8.05)).all()
    pts = np.concatenate([m.points for m in msgs])
    # no point at the antenna: the zeroed runs inside point clouds are cut off
    assert np.linalg.norm(pts[:, :3], axis=1).min() > 0.1 and stats.points_cut > 100
    height = pts[:, 2] + cfg.height_m  # levelled: above the floor
    lo, hi = np.percentile(height, [5, 95])
    assert 0.0 < lo < hi < 2.2 and np.abs(pts[:, 3]).max() < 10.0
    # TI reuses an id once its target is gone; the messages' ids are fresh each time
    lives = {}
    for m in msgs:
        for i in m.track_ids.tolist():
            lives.setdefault(i, []).append(m.frame)
    assert len(lives) > 3 and all(v == sorted(v) for v in lives.values())


def _sdk_frame(number: int, xyzv, snr_db) -> bytes:
    """An mmWave SDK out-of-box demo frame: TLV 1 (float32 x, y, z, v), TLV 7 (int16 snr,
    noise in 0.1 dB), TLV 6 (statistics, skipped)."""
    tlvs = [
        _tlv(1, b"".join(struct.pack("<4f", *p) for p in xyzv)),
        _tlv(7, b"".join(struct.pack("<2h", round(s * 10), 300) for s in snr_db)),
        _tlv(6, bytes(24)),
    ]
    payload = b"".join(tlvs)
    total = 40 + len(payload)
    total += -total % 32
    head = ti.MAGIC + struct.pack("<8I", 0x03050004, total, 0xA1843, number, 0, len(xyzv), 3, 0)
    return (head + payload).ljust(total, b"\0")


def test_ti_out_of_box_demo_points(tmp_path) -> None:
    """The SDK's out-of-box demo (an IWR1843 without tracking firmware): points as sent,
    snr from the side info; a zeroed tail cut; no target list, so no tracks are claimed."""
    pts = [(0.5, 2.0, -0.25, 0.75), (-1.0, 3.5, 0.5, -0.5)]
    f1 = _sdk_frame(1, pts, [12.5, 20.0])
    f2 = bytearray(_sdk_frame(2, pts, [12.5, 20.0]))
    f2[40 + 8 + 16 :] = bytes(len(f2) - 64)  # zeroed from the second point on
    stats = ti.TIStats()
    parser = ti.TIParser(stats=stats)
    a, b = parser.feed(f1 + bytes(f2))
    np.testing.assert_array_equal(
        a.points, [[*p, s] for p, s in zip(pts, [12.5, 20.0], strict=True)]
    )
    assert not a.damaged and a.target_ids is None
    assert b.damaged and len(b.points) == 1 and stats.points_cut == 1 and stats.untracked == 2
    assert stats.targets_unknown == 0  # nothing lost: this firmware has no tracker
    assert list(ti.ti_messages([a, b], "r1", frame_period_s=0.05)) == []
    msgs = list(ti.ti_messages([a, b], "r1", frame_period_s=0.05, tracks=False))
    assert [len(m.points) for m in msgs] == [2, 1]
    cap = tmp_path / "oob.bin"
    cap.write_bytes(f1 + bytes(f2))
    p = run_oracle("import-ti", str(cap), "--radar", "r1", "--frame-period", "0.05", "-o",
                   str(tmp_path / "r.jsonl"))  # fmt: skip
    assert p.returncode == 2 and "out-of-box demo" in p.stderr and "--points-only" in p.stderr


def test_line_writer_flushes_every_second_and_gz_members_read_as_one_stream(tmp_path) -> None:
    import gzip

    from oracle_radar.io.durable import LineWriter

    now = [0.0]
    for name in ("a.jsonl", "a.jsonl.gz"):
        path, now[0] = tmp_path / name, 0.0
        w = LineWriter(path, every_s=1.0, clock=lambda: now[0])
        for k in range(30):
            now[0] = 0.1 * k
            w.write(f'{{"k": {k}}}')
        # written out at 1.0, 2.0 (and 2.9 is not a second after 2.0): lines 0-20 are there
        assert w.flushes == 2
        text = (gzip.open if path.suffix == ".gz" else open)(path, "rt").read()
        assert text.splitlines() == [f'{{"k": {k}}}' for k in range(21)]
        now[0] = 3.0
        w.tick()
        w.close()
        text = (gzip.open if path.suffix == ".gz" else open)(path, "rt").read()
        assert text.splitlines() == [f'{{"k": {k}}}' for k in range(30)]
    assert w.flushes == 3


def test_a_radar_message_with_mismatched_shapes_is_refused_naming_them() -> None:
    from oracle_radar.io.recording import RadarMessage

    ids = np.arange(2_000_000)
    with pytest.raises(ValueError, match=r"states has shape \(1, 4\), expected \(2000000, 4\)"):
        RadarMessage("r1", 0.0, track_ids=ids, states=np.zeros((1, 4)), covs=np.zeros((1, 4, 4)))
    with pytest.raises(ValueError, match="covs has shape None"):
        RadarMessage("r1", 0.0, track_ids=ids[:1], states=np.zeros((1, 4)))
    with pytest.raises(ValueError, match="without track_ids"):
        RadarMessage("r1", 0.0, states=np.zeros((1, 4)))
    with pytest.raises(ValueError, match="points has shape"):
        RadarMessage("r1", 0.0, points=np.zeros(5))
    ok = RadarMessage(
        "r1", 0.0, track_ids=ids[:2], states=np.zeros((2, 4)), covs=np.zeros((2, 4, 4))
    )
    assert ok.n_tracks == 2


@pytest.mark.parametrize(
    "units",
    [
        (0.01, 0.01, 0.00028, 1e20, 0.04),  # range unit 1e20: points 1e24 m away
        (0.01, 5.0, 0.00028, 0.00025, 0.04),  # azimuth past a half turn
        (0.01, 0.01, 1e6, 0.00025, 0.04),  # faster than any person
    ],
)
def test_a_ti_point_cloud_with_implausible_units_is_damaged_not_kept(units) -> None:
    pts = [(0, 10, 5, 8000, 200), (1, -3, -5, 9000, 100)]
    good = _ti_frame(1, pts, [])
    body = struct.pack("<5f", *units) + b"".join(struct.pack("<2bh2H", *p) for p in pts)
    at = good.index(struct.pack("<5f", *TI_UNITS))
    bad = good[:at] + body[:20] + good[at + 20 :]
    assert len(bad) == len(good)
    assert not ti.parse_frame(good).damaged
    stats = ti.TIStats()
    f = ti.parse_frame(bad, stats)
    assert f.damaged and f.points is None and stats.points_unknown == 1


def test_a_site_file_is_read_with_rooms_zones_and_an_anchor_and_errors_name_the_field(tmp_path):
    from oracle_radar.io.poses import PoseSet
    from oracle_radar.io.site import parse_site, read_site
    from oracle_radar.models.pose import Pose2D

    rooms = [[[0, 0], [4, 0], [4, 3], [0, 3]], [[4, 0], [9, 0], [9, 2], [4, 2]]]
    p = tmp_path / "site.json"
    p.write_text(json.dumps({"name": "flat", "anchor": {"radar": "a", "x": 1, "y": 2,
                 "theta_deg": 90}, "floor": rooms, "zones": {"desk": rooms[0]}}))  # fmt: skip
    site = read_site(p)
    assert site.name == "flat" and len(site.floor) == 2 and set(site.zones) == {"desk"}
    # the anchor carries any frame onto the plan: the same floor poses from a's or b's frame
    world = PoseSet({"a": Pose2D.from_deg(1, 2, 90), "b": Pose2D.from_deg(5, 1, -30)})
    for frame in ("a", "b"):
        got = site.floor_poses(world.relative_to(frame)).poses
        for r in ("a", "b"):
            assert got[r].x_m == pytest.approx(world.poses[r].x_m, abs=1e-9)
            assert got[r].y_m == pytest.approx(world.poses[r].y_m, abs=1e-9)
            assert got[r].theta_deg == pytest.approx(world.poses[r].theta_deg, abs=1e-9)
    assert site.counts([[1, 1], [2, 2], [6, 1]]) == {"desk": 2}
    for obj, field in (
        ({"zones": {"desk": [[0, 0], [1, 1]]}}, "zones.desk"),
        ({"anchor": {"radar": "a", "x": 1}}, "anchor.y"),
        ({"floor": [[0, 0], [1, 0], [1, float("nan")]]}, "floor"),
        ({"name": "a/b"}, "name"),
    ):
        with pytest.raises(FormatError, match=f"field '{re.escape(field)}'"):
            parse_site(obj, "s.json")


def test_a_boundary_of_several_rooms_reports_tracks_in_any_of_them() -> None:
    from oracle_radar.fusion import FusionConfig
    from oracle_radar.fusion.config import boundary_polygons

    rooms = [[[0, 0], [4, 0], [4, 3], [0, 3]], [[4, 0], [9, 0], [9, 2], [4, 2]]]
    cfg = FusionConfig(slot_s=0.1, boundary=rooms)
    polys = boundary_polygons(cfg.boundary)
    assert len(polys) == 2 and polys[1].shape == (4, 2)
    one = FusionConfig(slot_s=0.1, boundary=rooms[0])
    assert len(boundary_polygons(one.boundary)) == 1
    with pytest.raises(ValueError, match="boundary"):
        FusionConfig(slot_s=0.1, boundary=[rooms[0], [[0, 0], [1, 1]]])
