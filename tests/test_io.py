"""Formats: round trips and malformed input (oracle: the spec in shared/spec/formats.md)."""

from __future__ import annotations

import gzip
import json

import numpy as np
import pytest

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
