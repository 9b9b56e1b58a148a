"""HLK-LD2450 modules: the UART protocol (against the manual's own example frame), the
parser on damaged streams, and the whole pipeline on simulated modules against the truth."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import run_oracle
from oracle_radar.io import read_fused, read_poses, read_recording, read_truth
from oracle_radar.io.ld2450 import (
    FRAME_LEN,
    LD2450Parser,
    decode_sign_magnitude,
    encode_frame,
    encode_sign_magnitude,
    ld2450_messages,
    parse_frame,
    read_ld2450,
)
from oracle_radar.metrics.evaluate import evaluate_fused

#: The manual's example (HLK-LD2450 instruction manual, Sec. 6): target 1 at x -782 mm,
#: y 1713 mm, speed -16 cm/s, distance gate 320 mm; targets 2 and 3 absent.
MANUAL_EXAMPLE = bytes.fromhex(
    "AAFF0300" "0E03B18610004001" "0000000000000000" "0000000000000000" "55CC"
)  # fmt: skip
#: An acknowledgement of a command (enable configuration), which the module sends on its
#: data UART between frames after a command.
ACK = bytes.fromhex("FDFCFBFA0800FF0100000100400004030201")


def _frames(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    """n frames of 0-3 random targets (x, y, speed, gate) on the module's 1 mm, 1 cm/s grid."""
    out = []
    for _ in range(n):
        k = int(rng.integers(0, 4))
        t = np.column_stack(
            [
                rng.uniform(-4, 4, k),
                rng.uniform(0.3, 6, k),
                rng.uniform(-2, 2, k),
                rng.choice([0.32, 0.36], k),
            ]
        )
        out.append(np.round(t * [1000, 1000, 100, 1000]) / [1000, 1000, 100, 1000])
    return out


def test_the_manuals_example_frame() -> None:
    f = parse_frame(MANUAL_EXAMPLE)
    assert f.slots.tolist() == [0]
    np.testing.assert_allclose(f.targets, [[-0.782, 1.713, -0.16, 0.32]])
    assert encode_frame(f.targets) == MANUAL_EXAMPLE


def test_sign_magnitude_is_the_manuals_not_twos_complement() -> None:
    raw = np.array([0x0000, 0x8000, 0x8001, 0x0001, 0xFFFF, 0x7FFF, 0x030E, 0x86B1])
    assert decode_sign_magnitude(raw).tolist() == [0, 0, 1, -1, 32767, -32767, -782, 1713]


@given(st.lists(st.integers(-0x7FFF, 0x7FFF), max_size=50))
def test_sign_magnitude_round_trip(values) -> None:
    assert decode_sign_magnitude(encode_sign_magnitude(values)).tolist() == values


def test_frames_in_any_chunks_decode_as_encoded(rng) -> None:
    want = _frames(rng, 40)
    data = b"".join(encode_frame(t) for t in want)
    cuts = np.sort(rng.choice(len(data), 25, replace=False))
    parser = LD2450Parser()
    got = [
        f
        for part in np.split(np.frombuffer(data, np.uint8), cuts)
        for f in parser.feed(part.tobytes())
    ]
    assert [f.index for f in got] == list(range(40))
    for f, t in zip(got, want, strict=True):
        np.testing.assert_allclose(f.targets, t, atol=1e-9)
        assert f.slots.tolist() == list(range(len(t)))
    assert parser.stats.kept == 40 and parser.stats.skipped_bytes == 0


def test_damage_is_dropped_and_counted_and_the_frame_count_holds(rng) -> None:
    want = _frames(rng, 10)
    chunks = [bytearray(encode_frame(t)) for t in want]
    chunks[2][0] ^= 0xFF  # header garbled: frame 2 is lost, counted from the bytes
    chunks[5][-1] ^= 0xFF  # footer garbled: frame 5 is dropped
    # slot 1 of frame 7: a target behind the module (y negative), dropped from its frame
    chunks[7][4 + 8 : 4 + 16] = encode_frame([[0.5, 0.001, 0, 0.32]])[4:12]
    chunks[7][4 + 8 + 3] = 0x07  # y's sign bit clear: -1.793 m
    data = b"\x00\x13" + b"".join(bytes(c) for c in chunks[:4]) + ACK
    data += b"".join(bytes(c) for c in chunks[4:])
    parser = LD2450Parser()
    got = parser.feed(data) + parser.close()
    st_ = parser.stats
    assert [f.index for f in got] == [0, 1, 3, 4, 6, 7, 8, 9]
    assert st_.lost == 1 and st_.bad_footer == 1 and st_.kept == 8 and st_.acks == 1
    assert st_.bad_targets == 1
    f7 = next(f for f in got if f.index == 7)
    assert 1 not in f7.slots.tolist()
    np.testing.assert_allclose(f7.targets, want[7][:1])  # slot 0 as it was, if it held one
    assert st_.skipped_bytes == 2 + FRAME_LEN + len(ACK) + FRAME_LEN


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=400), st.integers(1, 64))
def test_the_parser_never_raises_on_any_bytes(junk, chunk) -> None:
    frame = encode_frame([[1.0, 2.0, 0.5, 0.32]])
    data = junk[: len(junk) // 2] + frame + junk[len(junk) // 2 :] + frame
    parser = LD2450Parser()
    got = []
    for i in range(0, len(data), chunk):
        got += parser.feed(data[i : i + chunk])
    got += parser.close()
    for f in got:
        assert len(f.slots) == len(f.targets) <= 3
        assert np.isfinite(f.targets).all() and (f.targets[:, 1] > 0).all()
    # both intact frames come through unless the junk's bytes complete a header before one
    assert sum(np.allclose(f.targets, [[1.0, 2.0, 0.5, 0.32]]) for f in got) >= 1


def test_messages_are_timed_by_frame_and_carry_targets_as_points() -> None:
    frames = [parse_frame(MANUAL_EXAMPLE, index=k) for k in (0, 1, 3)]
    msgs = list(ld2450_messages(frames, "m1", t0=5.0))
    assert [m.t for m in msgs] == pytest.approx([5.0, 5.1, 5.3])
    np.testing.assert_allclose(msgs[0].points, [[-0.782, 1.713, 0.0, -0.16, 0.0]])
    mirrored = next(ld2450_messages(frames, "m1", mirror_x=True))
    assert mirrored.points[0, 0] == pytest.approx(0.782)
    with pytest.raises(ValueError, match="frame_period_s"):
        next(ld2450_messages(frames, "m1", frame_period_s=0.0))


def test_simulated_modules_are_calibrated_and_fused_beyond_each_one() -> None:
    """Four simulated modules, three people, a noisy UART: the modules' bytes are parsed,
    tracked, self-calibrated and fused; the fused tracks beat every module's own."""
    from oracle_radar.bench.modules import module_scenario, score_sequence

    (s,) = score_sequence(module_scenario(1, "free", 3, seed=7130, duration_s=30.0), 1e-3)
    assert s.frames_kept >= 0.97 * s.frames and s.bad_targets > 0  # damage seen and dropped
    assert s.placed == 4 and s.worst_position_m < 0.15 and s.worst_orientation_deg < 2.0
    assert max(s.single_mota) < 0.8  # one module loses people behind people
    assert s.fused_sf_mota > max(s.single_mota) + 0.1 and s.fused_sf_mota > 0.85
    assert s.fused_gt_mota > 0.85


def test_cli_simulated_captures_import_calibrate_fuse(tmp_path) -> None:
    """``oracle simulate --ld2450`` writes each module's UART bytes; ``oracle import-ld2450``
    of each capture (with its --t0) gives that module's part of the written recording; the
    captures imported, calibrated and fused track the people."""
    d = tmp_path / "sim"
    p = run_oracle(
        "simulate", "--ld2450", "--people", "2", "--duration", "20", "--seed", "3",
        "--byte-errors", "1e-3", "-o", str(d),
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    index = json.loads((d / "ld2450.json").read_text())
    rec = read_recording(d / "recording.jsonl")
    parts = []
    for radar, c in index["captures"].items():
        out = tmp_path / f"{radar}.jsonl"
        p = run_oracle(
            "import-ld2450", str(d / c["file"]), "--radar", radar, "--t0", repr(c["t0"]),
            "-o", str(out),
        )  # fmt: skip
        assert p.returncode == 0, p.stderr
        assert "frames kept" in p.stdout
        mine = read_recording(out)
        theirs = [m for m in rec if m.radar == radar]
        assert [m.t for m in mine] == [m.t for m in theirs]
        for a, b in zip(mine, theirs, strict=True):
            np.testing.assert_allclose(a.states, b.states, atol=1e-4)
        parts.append(out)
    # the targets alone, then oracle track with the module's tracker: the same tracks
    c = index["captures"]["r1"]
    pts, trk = tmp_path / "r1-points.jsonl", tmp_path / "r1-tracked.jsonl"
    p = run_oracle(
        "import-ld2450", str(d / c["file"]), "--radar", "r1", "--t0", repr(c["t0"]),
        "--points-only", "-o", str(pts),
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    assert all(not m.has_tracks for m in read_recording(pts))
    p = run_oracle("track", str(pts), "--tracker", "ld2450", "-o", str(trk))
    assert p.returncode == 0, p.stderr
    for a, b in zip(read_recording(trk), read_recording(parts[0]), strict=True):
        assert a.track_ids.tolist() == b.track_ids.tolist()
        np.testing.assert_allclose(a.states, b.states, atol=1e-4)
    sf = tmp_path / "sf.json"
    p = run_oracle("calibrate", str(d / "recording.jsonl"), "-o", str(sf))
    assert p.returncode == 0, p.stderr
    assert "mirrored" not in p.stderr
    # one module imported as if its x pointed left: the calibration says so
    c = index["captures"]["r3"]
    flipped = tmp_path / "r3-mirrored.jsonl"
    p = run_oracle(
        "import-ld2450", str(d / c["file"]), "--radar", "r3", "--t0", repr(c["t0"]),
        "--mirror-x", "-o", str(flipped),
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    mixed = tmp_path / "mixed.jsonl"
    mixed.write_text(
        "".join(f.read_text() for f in (parts[0], parts[1], flipped, parts[3])), encoding="utf-8"
    )
    p = run_oracle("calibrate", str(mixed), "-o", str(tmp_path / "mixed-poses.json"))
    assert "r3's x axis looks mirrored against the other radars" in p.stderr, p.stderr
    fused = tmp_path / "fused.csv"
    p = run_oracle("fuse", str(d / "recording.jsonl"), "--poses", str(sf), "-o", str(fused))
    assert p.returncode == 0, p.stderr
    ref = read_poses(sf).reference
    r = evaluate_fused(
        read_truth(d / "truth.csv"), read_poses(d / "poses.json"), read_fused(fused), reference=ref
    )
    assert r.mota > 0.85


def test_cli_import_of_a_file_that_is_no_capture_says_so(tmp_path) -> None:
    junk = tmp_path / "junk.bin"
    junk.write_bytes(bytes(range(256)) * 4)
    p = run_oracle("import-ld2450", str(junk), "--radar", "m", "-o", str(tmp_path / "o.jsonl"))
    assert p.returncode != 0
    assert "0 of 0 frames kept, 1024 bytes outside frames" in p.stdout
    assert "no HLK-LD2450 frame found" in p.stderr


def test_read_ld2450_reads_a_capture_file(tmp_path, rng) -> None:
    want = _frames(rng, 12)
    cap = tmp_path / "c.bin"
    cap.write_bytes(b"".join(encode_frame(t) for t in want))
    got = list(read_ld2450(cap, chunk=7))
    assert len(got) == 12
    np.testing.assert_allclose(np.concatenate([f.targets for f in got]), np.concatenate(want))


def test_the_modules_table_counts_ties_and_uncalibrated_runs() -> None:
    from oracle_radar.bench.modules import ModuleScore, format_modules

    def score(single, sf, placed=4):
        return ModuleScore(
            1, "free", 2, 0, 4, 400, 399, 1, single, 0.9, 0.1, sf, 0.1, placed, 0.1, 1.0
        )

    text = format_modules(
        [score((0.5, 0.9), 0.9), score((0.5, 0.8), 0.7), score((0.6, 0.7), float("nan"), 1)]
    )
    row = next(line for line in text.splitlines() if line.startswith("| 2 |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "3" and cells[5] == "80.0 (2 calibrated)"
    assert cells[7] == "1/2" and cells[8] == "9/12"  # a tie counts; 4 + 4 + 1 placed
    assert "1197 of 1200 kept; 3 garbled targets" in text


def test_a_mixed_deployment_of_boards_and_modules_calibrates_and_fuses() -> None:
    """Two TI-class boards (15 Hz point clouds, the per-radar tracker) and two simulated
    HLK-LD2450s (10 Hz, their UART bytes parsed) see the same three people: the four
    calibrate together and the fused tracks beat every radar's own."""
    from oracle_radar.bench.modules import module_scenario, score_sequence

    sc = module_scenario(1, "free", 3, seed=7130, duration_s=30.0)
    (s,) = score_sequence(sc, 1e-4, mixed=2)
    assert s.frames == 2 * 300  # the two modules' frames; the boards send no UART bytes
    assert s.placed == 4 and s.worst_position_m < 0.15 and s.worst_orientation_deg < 2.0
    assert s.fused_sf_mota > max(s.single_mota) + 0.05 and s.fused_sf_mota > 0.85


def test_an_acknowledgement_cut_across_reads_keeps_the_frame_indices(rng) -> None:
    """A command's acknowledgement between frames, the stream cut anywhere (also inside the
    acknowledgement): the same frames with the same indices, the acknowledgement counted."""
    want = _frames(rng, 6)
    head = b"".join(encode_frame(t) for t in want[:3])
    data = head + ACK + b"".join(encode_frame(t) for t in want[3:])
    for cut in range(1, len(data)):
        parser = LD2450Parser()
        got = parser.feed(data[:cut]) + parser.feed(data[cut:]) + parser.close()
        assert [f.index for f in got] == list(range(6)), cut
        assert parser.stats.acks == 1 and parser.stats.lost == 0, cut
