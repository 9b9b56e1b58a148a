"""The fast message decoder against its oracle: ``json.loads`` and ``parse_message``, the
full check, must give the same message bit for bit, or the same error naming the same
line and field, for every input (real recordings, simulated ones, and messages spoiled in
every way the formats name)."""

from __future__ import annotations

import gzip
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from oracle_radar.io import FormatError, RadarMessage, parse_message, write_recording
from oracle_radar.io.decode import decode_batch, decode_message
from oracle_radar.io.recording import iter_recording

FIELDS = ("radar", "t", "frame", "rx", "extra")
ARRAYS = ("track_ids", "states", "covs", "points")


def _reference(raw: bytes, line: int | None = None, drop_bad_tracks: bool = False, source=None):
    """What the full check gives a line: its message or its error."""
    where = {"source": source or "<message>", "line": line}
    try:
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            return FormatError(f"not UTF-8 text ({exc.reason} at byte {exc.start})", **where)
        try:
            obj = json.loads(text)
        except json.JSONDecodeError as exc:
            return FormatError(f"invalid JSON ({exc.msg} at column {exc.colno})", **where)
        except RecursionError:
            return FormatError("invalid JSON (nested too deep)", **where)
        except ValueError as exc:
            return FormatError(f"invalid JSON ({exc})", **where)
        return parse_message(obj, **where, drop_bad_tracks=drop_bad_tracks)
    except FormatError as err:
        return err


def assert_same(got, want) -> None:
    if isinstance(want, FormatError):
        assert isinstance(got, FormatError), f"decoded {got}, the full check says {want}"
        assert (str(got), got.field, got.line) == (str(want), want.field, want.line)
        return
    assert isinstance(got, RadarMessage), f"{got} where the full check decodes a message"
    assert [getattr(got, f) for f in FIELDS] == [getattr(want, f) for f in FIELDS]
    for f in ARRAYS:
        a, b = getattr(got, f), getattr(want, f)
        if b is None:
            assert a is None, f
            continue
        assert (a.dtype, a.shape) == (b.dtype, b.shape), f
        assert a.tobytes() == b.tobytes(), f  # bit for bit
        assert not a.flags.writeable, f


def _message(rng: np.random.Generator, n: int, points: int | None) -> dict:
    A = rng.normal(size=(n, 4, 4))
    covs = A @ np.swapaxes(A, -1, -2) + 0.01 * np.eye(4)
    obj = {"radar": "r1", "t": float(rng.uniform(0, 100)), "frame": int(rng.integers(0, 9999))}
    obj["tracks"] = [
        {"id": int(i), "state": rng.normal(size=4).tolist(), "cov": c.tolist()}
        for i, c in zip(rng.choice(10**6, n, replace=False), covs, strict=True)
    ]
    if points is not None:
        obj["points"] = rng.normal(size=(points, 5)).tolist()
    obj["rx"] = obj["t"] + 0.01
    return obj


NASTY_VALUES = [
    None, True, False, "1", "", [], {}, [1, 2], [[1, 2, 3, 4]], 0, -0.0, 1e-320, 1.5,
    2**63, 2**64, -(2**63) - 1, 10**400, 123456789012345678901234567890,
    float("nan"), float("inf"), [1, 2, 3, float("nan")], [[0.0] * 4] * 3,
    [[1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
    [[1, 0.5, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
    [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
    [[1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 0, 1, 0]],
    [[1, 0, 0, 0, 0, 1, 0, 0], [0, 0, 1, 0, 0, 0, 0, 1]],
    [[[1, 2, 3, 4]]], [1, [2], 3, 4], [1e308, 1e308, -1e308, 0],
]  # fmt: skip


def _spoil(obj: dict, where: str, value) -> dict:
    tracks = obj.get("tracks")
    tracks = [tr for tr in tracks if isinstance(tr, dict)] if isinstance(tracks, list) else []
    if where.startswith("track.") and tracks:
        tracks[0][where[6:]] = value
    elif where == "track" and tracks:
        obj["tracks"][obj["tracks"].index(tracks[0])] = value
    elif where == "drop.track.id" and tracks:
        tracks[0].pop("id", None)
    elif where.startswith("drop.") and where != "drop.track.id":
        obj.pop(where[5:], None)
    elif where == "dup" and len(tracks) > 1:
        tracks[1]["id"] = tracks[0].get("id")
    elif where == "points.row" and isinstance(obj.get("points"), list) and obj["points"]:
        obj["points"][0] = value
    elif not where.startswith(("track", "points.row", "dup", "drop")):
        obj[where] = value
    return obj


WHERE = [
    "radar", "t", "frame", "rx", "tracks", "points", "source", "track.id", "track.state",
    "track.cov", "track.note", "track", "drop.t", "drop.radar", "drop.tracks", "drop.track.id",
    "dup", "points.row",
]  # fmt: skip


@settings(deadline=None, max_examples=400)  # (the first example loads the PSD kernel)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(0, 4),
    points=st.one_of(st.none(), st.integers(0, 4)),
    spoils=st.lists(
        st.tuples(st.sampled_from(WHERE), st.sampled_from(range(len(NASTY_VALUES)))), max_size=3
    ),
    spaced=st.booleans(),
)
def test_every_message_decodes_as_the_full_check_says(seed, n, points, spoils, spaced) -> None:
    """Random messages spoiled in up to three places (a wrong type, NaN, an id beyond 64
    bits, a covariance not PSD or of the wrong shape, a duplicate id, a missing field, an
    extra one...), written with or without blanks: the same message or the same error."""
    obj = _message(np.random.default_rng(seed), n, points)
    for where, k in spoils:
        obj = _spoil(obj, where, json.loads(json.dumps(NASTY_VALUES[k])))
    text = json.dumps(obj, separators=(", ", ": ") if spaced else (",", ":"))
    raw = text.encode()
    assert_same(decode_batch([raw], lines=[7])[0], _reference(raw, line=7))
    assert_same(decode_batch([text], lines=[7])[0], _reference(raw, line=7))
    for drop in (True, False):
        got = decode_batch([raw], lines=[7], drop_bad_tracks=drop)[0]
        assert_same(got, _reference(raw, line=7, drop_bad_tracks=drop))


def test_a_spoilt_message_in_a_batch_leaves_the_others_as_they_are(monkeypatch) -> None:
    """One batch: good messages around bad ones (a non-PSD covariance, NaN, an id beyond 64
    bits, invalid JSON, bytes that are not UTF-8, an extra field): each is what the full
    check says, in its place, with its own line number, and only the six went through the
    full check."""
    from oracle_radar.io import decode

    slow = []
    full_check = decode._slow
    monkeypatch.setattr(decode, "_slow", lambda raw, *a: slow.append(raw) or full_check(raw, *a))
    rng = np.random.default_rng(3)
    good = [json.dumps(_message(rng, int(rng.integers(0, 4)), None)).encode() for _ in range(40)]
    bad = [
        json.dumps(_spoil(_message(rng, 2, None), "track.cov", NASTY_VALUES[22])).encode(),
        b'{"radar": "r1", "t": NaN, "tracks": []}',
        json.dumps(_spoil(_message(rng, 2, 3), "track.id", 2**64)).encode(),
        b'{"radar": "r1", "t": 1, "tracks": [',
        b'{"radar": "r\xff", "t": 1, "tracks": []}',
        json.dumps({**_message(rng, 1, 2), "source": "ti"}).encode(),
    ]
    raws = good[:10] + bad[:3] + good[10:25] + bad[3:] + good[25:]
    lines = list(range(100, 100 + len(raws)))
    got = decode_batch(raws, source="<message>", lines=lines)
    assert len(got) == len(raws)
    for g, raw, line in zip(got, raws, lines, strict=True):
        assert_same(g, _reference(raw, line=line))
    assert sorted(slow) == sorted(bad)
    assert sum(isinstance(g, FormatError) for g in got) == 5  # the extra field is kept
    assert got[-len(good[25:]) - 1].extra == {"source": "ti"}


def test_recordings_read_as_the_full_check_reads_them(tmp_path, shared_data) -> None:
    """A simulated recording (tracks and points, written by write_recording) and the real
    Bristol recordings (points of real radars): every message bit for bit."""
    rng = np.random.default_rng(11)
    msgs = [
        RadarMessage.with_tracks(
            f"r{i % 3}", i / 15, rng.choice(1000, k := int(rng.integers(0, 5)), replace=False),
            rng.normal(size=(k, 4)), np.eye(4) * rng.uniform(0.01, 1, size=(k, 1, 1)),
            frame=i, points=rng.normal(size=(int(rng.integers(0, 30)), 5)), rx=i / 15 + 0.02,
        )
        for i in range(1500)
    ]  # fmt: skip
    sim = tmp_path / "sim.jsonl.gz"
    write_recording(sim, msgs)
    paths = [sim, *sorted((shared_data / "bristol").glob("*.jsonl.gz"))]
    for path in paths:
        with gzip.open(path, "rb") as fh:
            raws = [(i + 1, line) for i, line in enumerate(fh) if line.strip()]
        got = list(iter_recording(path))
        assert len(got) == len(raws) > 1000, path
        for g, (line, raw) in zip(got, raws, strict=True):
            assert_same(g, _reference(raw, line=line, source=str(path)))


def test_one_message_decodes_or_raises_naming_the_field() -> None:
    msg = decode_message(b'{"radar": "a", "t": 2, "tracks": []}')
    assert msg.n_tracks == 0 and msg.t == 2.0
    with pytest.raises(FormatError, match=r"live:.*'tracks\[0\]\.cov'.*semi-definite"):
        decode_message(
            json.dumps(_spoil(_message(np.random.default_rng(1), 2, None), "track.cov",
                              NASTY_VALUES[22])),
            source="live",
        )  # fmt: skip
    got = decode_message(
        json.dumps(_spoil(_message(np.random.default_rng(1), 3, None), "track.state", [1, 2])),
        drop_bad_tracks=True,
    )
    assert got.n_tracks == 2 and got.extra == {"dropped_tracks": 1}
