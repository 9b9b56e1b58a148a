"""The command line, run as a user runs it (a subprocess of the installed entry point)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import run_oracle
from oracle_radar.io import (
    TrackTable,
    read_fused,
    read_poses,
    read_recording,
    read_truth,
    write_fused,
)


def oracle(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    p = run_oracle(*args)
    if check and p.returncode != 0:
        raise AssertionError(p.stderr)
    return p


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    d = tmp_path_factory.mktemp("sim")
    oracle(
        "simulate",
        "--setup",
        "2",
        "--trajectory",
        "parallel",
        "--people",
        "2",
        "--duration",
        "6",
        "--seed",
        "11",
        "-o",
        str(d),
    )
    return d


def test_simulate_writes_the_three_files(simulated) -> None:
    msgs = read_recording(simulated / "recording.jsonl")
    assert {m.radar for m in msgs} == {"r1", "r2", "r3", "r4"}
    assert all(m.has_tracks and m.points is not None and m.rx is not None for m in msgs)
    truth = read_truth(simulated / "truth.csv")
    assert set(truth.ids.tolist()) == {1, 2}
    assert read_poses(simulated / "poses.json").names == ["r1", "r2", "r3", "r4"]


def test_evaluate_truth_against_itself(simulated, tmp_path) -> None:
    """Truth mapped into r2's frame and scored back: MOTA 1, MOTP 0 (the frame contract)."""
    truth = read_truth(simulated / "truth.csv")
    poses = read_poses(simulated / "poses.json")
    inv = poses.poses["r2"].inverse()
    keep = np.round(truth.t / 0.02).astype(int) % 5 == 0  # 10 Hz slots
    fused = TrackTable(
        truth.t[keep],
        truth.ids[keep] + 40,
        inv.apply_points(truth.xy[keep]),
        np.zeros((keep.sum(), 2)),
    )
    write_fused(tmp_path / "f.csv", fused)
    p = oracle(
        "evaluate",
        "--truth",
        str(simulated / "truth.csv"),
        "--truth-poses",
        str(simulated / "poses.json"),
        "--tracks",
        str(tmp_path / "f.csv"),
        "--reference",
        "r2",
        "--json",
    )
    r = json.loads(p.stdout)
    assert r["mota"] == 1.0 and r["motp_m"] < 1e-3 and r["num_switches"] == 0
    # the wrong reference frame is caught by the metric: everything misses
    p = oracle(
        "evaluate",
        "--truth",
        str(simulated / "truth.csv"),
        "--truth-poses",
        str(simulated / "poses.json"),
        "--tracks",
        str(tmp_path / "f.csv"),
        "--json",
    )
    assert json.loads(p.stdout)["mota"] < 0.1


def test_track_turns_points_into_tracks(simulated, tmp_path) -> None:
    src = tmp_path / "points.jsonl"
    oracle("simulate", "--people", "1", "--duration", "4", "--points-only", "-o", str(tmp_path))
    assert not any(m.has_tracks for m in read_recording(tmp_path / "recording.jsonl"))
    (tmp_path / "recording.jsonl").rename(src)
    oracle("track", str(src), "-o", str(tmp_path / "tracks.jsonl.gz"), "--radars", "r1,r2")
    out = read_recording(tmp_path / "tracks.jsonl.gz")
    assert {m.radar for m in out} == {"r1", "r2"}
    assert all(m.has_tracks and m.points is None for m in out)
    assert max(m.n_tracks for m in out) >= 1


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (
            ["evaluate", "--truth", "MISSING.csv", "--truth-poses", "x", "--tracks", "y"],
            "MISSING.csv",
        ),
        (["track", "NOPE.jsonl", "-o", "out.jsonl"], "NOPE.jsonl"),
    ],
)
def test_bad_input_exits_nonzero_with_one_line(tmp_path, args, needle) -> None:
    p = run_oracle(*args, cwd=tmp_path)
    assert p.returncode != 0
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0]


def test_malformed_recording_names_file_line_field(tmp_path) -> None:
    rec = tmp_path / "bad.jsonl"
    rec.write_text(
        '{"radar": "a", "t": 0, "points": []}\n{"radar": "a", "t": null, "points": []}\n'
    )
    p = oracle("track", str(rec), "--strict", "-o", str(tmp_path / "o.jsonl"), check=False)
    assert p.returncode == 2
    assert f"{rec}:2: field 't'" in p.stderr
    p = oracle("track", str(rec), "-o", str(tmp_path / "o.jsonl"), check=False)
    assert p.returncode == 0 and f"1 bad line(s) of {rec} skipped" in p.stderr
    assert f"{rec}:2: field 't'" in p.stderr


def test_fuse_goes_past_cut_deep_huge_and_damaged_lines_naming_them(simulated, tmp_path) -> None:
    """What a crash or a bad disk leaves (a cut last line, a damaged .gz) and what an
    attacker might write (nesting 100,000 deep, a number of 5,000 digits): skipped with a
    warning naming each line, the rest fused; --strict stops at the first, naming it."""
    import gzip

    lines = (simulated / "recording.jsonl").read_text().splitlines()
    n = len(lines)
    bad = [*lines[:10], "[" * 100_000, *lines[10:20], '{"radar": "r1", "t": 1' + "0" * 5000 + "}"]
    bad += [*lines[20:], lines[-1][: len(lines[-1]) // 2]]
    rec = tmp_path / "bad.jsonl"
    rec.write_text("\n".join(bad))
    poses, out = str(simulated / "poses.json"), str(tmp_path / "f.csv")
    p = oracle("fuse", str(rec), "--poses", poses, "-o", out, check=False)
    assert p.returncode == 0, p.stderr
    assert f"3 bad line(s) of {rec} skipped" in p.stderr
    for k, why in (
        (11, "invalid JSON (nested too deep)"),
        (22, "invalid JSON ("),
        (n + 3, "invalid"),
    ):
        assert f"{rec}:{k}: {why}" in p.stderr
    assert "Traceback" not in p.stderr and len(read_fused(out)) > 50
    p = oracle("fuse", str(rec), "--strict", "--poses", poses, "-o", out, check=False)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert f"{rec}:11: invalid JSON (nested too deep)" in p.stderr
    # one flipped byte in the middle of a .gz: what comes before it is fused
    gz = tmp_path / "bad.jsonl.gz"
    data = bytearray(gzip.compress("\n".join(lines).encode()))
    data[len(data) // 2] ^= 0xFF
    gz.write_bytes(bytes(data))
    p = oracle("fuse", str(gz), "--poses", poses, "-o", out, check=False)
    assert p.returncode == 0 and "Traceback" not in p.stderr, p.stderr
    assert "unreadable from here on" in p.stderr and len(read_fused(out)) > 0


def test_demo_writes_picture_and_summary(tmp_path) -> None:
    p = oracle("demo", "-o", str(tmp_path / "demo"), "--duration", "8")
    summary = json.loads((tmp_path / "demo" / "summary.json").read_text())
    assert set(summary["per_radar"]) == {"r1", "r2", "r3", "r4"}
    assert all(0.0 < v["mota"] <= 1.0 for v in summary["per_radar"].values())
    png = (tmp_path / "demo" / "scene.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    assert "MOTA" in p.stdout and "r4" in p.stdout
    assert summary["kernels"] in ("compiled", "python")  # python: the first run here


def test_help_lists_the_contract_commands() -> None:
    out = oracle("--help").stdout
    for cmd in ("simulate", "evaluate", "demo", "track", "bench"):
        assert cmd in out


def test_import_ti_capture_then_fuse_it(shared_data, tmp_path) -> None:
    """A real TI People Tracking capture, as a user would bring one: imported (TI's own
    tracks, and points for oracle's tracker), then fused like any recording."""
    cap = shared_data / "ti" / "iwr6843-people-tracking-3d.bin"
    cfg = shared_data / "ti" / "iwr6843-people-tracking-3d.cfg"
    rec, pts = tmp_path / "ti.jsonl.gz", tmp_path / "points.jsonl"
    p = oracle("import-ti", str(cap), "--radar", "ti", "--cfg", str(cfg), "-o", str(rec))
    assert "391 of 391 frames kept, truncated 2" in p.stdout
    msgs = read_recording(rec)
    assert len(msgs) > 150 and all(m.has_tracks and m.radar == "ti" for m in msgs)
    assert all(m.points is not None for m in msgs)
    assert np.diff([m.t for m in msgs]).min() >= 0.055 - 1e-9  # frame numbers x 55 ms
    oracle(
        "import-ti", str(cap), "--radar", "ti", "--cfg", str(cfg), "--points-only", "-o", str(pts)
    )
    only = read_recording(pts)
    assert len(only) == 391 and not any(m.has_tracks for m in only)
    poses = tmp_path / "poses.json"
    poses.write_text('{"reference": "ti", "radars": {"ti": {"x": 0, "y": 0, "theta_deg": 0}}}')
    # TI's tracks, and oracle's tracker on the points (one track too many at times, two
    # in a few slots: 12 of 391 with the finer clustering, none without)
    for src, most, usual in ((rec, 3, 3), (pts, 5, 4)):
        out = tmp_path / f"{src.name}.csv"
        oracle("fuse", str(src), "--poses", str(poses), "-o", str(out))
        rows = np.genfromtxt(out, delimiter=",", names=True)
        per_slot = np.unique(rows["t"], return_counts=True)[1]
        assert len(rows) > 100 and per_slot.max() <= most  # 1-3 people in the room
        assert np.mean(per_slot <= usual) >= 0.95, np.bincount(per_slot)
    bad = oracle("import-ti", str(cap), "--radar", "ti", "-o", str(rec), check=False)
    assert bad.returncode == 2 and "frame period is unknown" in bad.stderr


def test_the_cli_starts_without_the_heavy_modules() -> None:
    """`oracle --help` and argument errors come back fast: the CLI imports Numba, SciPy's
    signal and image modules and the simulator only in the commands that need them."""
    heavy = ("numba", "numpy", "scipy.signal", "scipy.ndimage", "oracle_radar.sim.simulate")
    code = (
        "import sys, oracle_radar.cli as c; c.build_parser(); "
        f"print([m for m in {heavy!r} if m in sys.modules])"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert p.stdout.strip() == "[]", p.stdout


def test_fusing_tracks_imports_neither_the_optimisers_nor_the_clustering() -> None:
    """The fusion center and the recording reader, all `oracle fuse` needs for radars that
    send tracks, leave out SciPy's optimisers (calibration), its k-d trees and sparse graphs
    (clustering points) and its convex hulls (until two radars first share a track)."""
    heavy = ("scipy.optimize", "scipy.spatial", "scipy.sparse", "oracle_radar.calibration.pairwise")
    code = (
        "import sys; import oracle_radar.fusion, oracle_radar.sensor.tracker, "
        "oracle_radar.io.decode, oracle_radar.calibration; "
        f"print([m for m in {heavy!r} if m in sys.modules])"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert p.stdout.strip() == "[]", p.stdout


def test_cli_refine_eps_is_checked_and_reaches_the_tracker(shared_data, tmp_path) -> None:
    """``--refine-eps`` reaches the tracker: a radius not below the clustering radius is
    refused, naming the option; the default is 0.25 m and 0 turns the finer clustering
    off (on the TI capture's points, single frames). On the Bristol clouds, 10 stacked
    frames each, the tracker does not cluster finer and says so."""
    cap = shared_data / "ti" / "iwr6843-people-tracking-3d.bin"
    cfg = shared_data / "ti" / "iwr6843-people-tracking-3d.cfg"
    rec = tmp_path / "points.jsonl"
    p = run_oracle(
        "import-ti", str(cap), "--radar", "ti", "--cfg", str(cfg), "--points-only", "-o", str(rec)
    )
    assert p.returncode == 0, p.stderr
    bad = run_oracle("track", str(rec), "-o", str(tmp_path / "bad.jsonl"), "--refine-eps", "0.5")
    assert bad.returncode != 0 and "--refine-eps" in bad.stderr, bad.stderr
    outs = {}
    runs = (("default", ()), ("off", ("--refine-eps", "0")), ("refined", ("--refine-eps", "0.25")))
    for name, extra in runs:
        p = run_oracle("track", str(rec), "-o", str(tmp_path / f"{name}.jsonl"), *extra)
        assert p.returncode == 0, p.stderr
        assert "stacked" not in p.stderr
        outs[name] = list(read_recording(tmp_path / f"{name}.jsonl"))
    assert len(outs["off"]) == len(outs["refined"]) == len(outs["default"])
    for a, b in zip(outs["default"], outs["refined"], strict=True):
        assert a.n_tracks == b.n_tracks and np.array_equal(a.states, b.states)
    # frames are the same; some tracks differ where a cloud was wider than one person
    assert any(
        a.n_tracks != b.n_tracks or not np.array_equal(a.states, b.states)
        for a, b in zip(outs["off"], outs["refined"], strict=True)
    )
    bristol = shared_data / "bristol" / "two-people-Apr-13-18-40-14.jsonl.gz"
    p = run_oracle("track", str(bristol), "-o", str(tmp_path / "b.jsonl"))
    assert p.returncode == 0, p.stderr
    assert "of radar side's 367 clouds repeat most of the cloud before" in p.stderr, p.stderr


@pytest.mark.parametrize(
    "command",
    [
        ["fuse", "r.jsonl", "--poses", "p.json", "-o", "f.csv"],
        ["bench", "accuracy"],
        ["bench", "modules"],
    ],
)
def test_the_consistency_check_is_off_unless_asked_for(command) -> None:
    """``--consistency-check`` on ``oracle fuse``, ``bench accuracy`` and ``bench modules``
    turns on the check the fusion center leaves off by default, with its gate."""
    from oracle_radar.cli import _consistency, build_parser
    from oracle_radar.fusion import FusionConfig
    from oracle_radar.fusion.config import CONSISTENCY_GATE

    parser = build_parser()
    assert FusionConfig().consistency_gate is None
    assert _consistency(parser.parse_args(command)) is None
    assert _consistency(parser.parse_args([*command, "--no-consistency-check"])) is None
    on = _consistency(parser.parse_args([*command, "--consistency-check"]))
    assert on == {"consistency_gate": CONSISTENCY_GATE}
    assert FusionConfig(**on).consistency_gate == CONSISTENCY_GATE


def test_fusion_settings_for_a_study_are_parsed_and_checked() -> None:
    """``oracle bench accuracy --fusion-set KEY=VALUE``: values typed (none, booleans,
    numbers), unknown keys and the benchmark's own slot and rule refused by name, and a
    value FusionConfig refuses refused with its reason; ``--calibration-set`` the same with
    CalibrationConfig."""
    from oracle_radar.cli import CliError, _fusion_settings

    got = _fusion_settings(["gate=50", "gate_slot_s=none", "q_accel=1.5", "merge_veto=false"])
    assert got == {"gate": 50, "gate_slot_s": None, "q_accel": 1.5, "merge_veto": False}
    for bad in ("slot_s=0.1", "rule=ci", "no_such=1", "gate"):
        with pytest.raises(CliError, match="--fusion-set"):
            _fusion_settings([bad])
    with pytest.raises(CliError, match="association"):
        _fusion_settings(["association=nearest"])
    from oracle_radar.cli.common import _calibration_settings

    got = _calibration_settings(["min_pairs=2", "max_lookalike=0.4", "lookalike_refuses=false"])
    assert got == {"min_pairs": 2, "max_lookalike": 0.4, "lookalike_refuses": False}
    for bad in ("gate=50", "min_pairs"):
        with pytest.raises(CliError, match="--calibration-set"):
            _calibration_settings([bad])
    with pytest.raises(CliError, match="min_pairs must be at least 1"):
        _calibration_settings(["min_pairs=0"])
    p = run_oracle("bench", "accuracy", "--calibration-set", "min_pairs=2", "-o", "unused")
    assert p.returncode != 0 and "--split only" in p.stderr
    p = run_oracle("bench", "accuracy", "--fusion-set", "nokey=1", "-o", "unused")
    assert p.returncode != 0 and "nokey" in p.stderr
    p = run_oracle("bench", "accuracy", "--split", "tune", "--walks", "zigzag", "-o", "unused")
    assert p.returncode != 0 and "zigzag" in p.stderr and "in-line" in p.stderr


def test_every_mistake_gets_a_clear_answer(simulated, tmp_path) -> None:
    """A new user's mistakes: each one line on stderr, exit 2, naming what is wrong."""
    rec, poses = str(simulated / "recording.jsonl"), str(simulated / "poses.json")
    out = str(tmp_path / "f.csv")
    empty = tmp_path / "empty.jsonl"
    empty.write_text("")
    text = tmp_path / "notes.txt"
    text.write_text("hello\n")
    late = tmp_path / "late.csv"
    tab = read_truth(simulated / "truth.csv")
    write_fused(late, TrackTable(tab.t + 1000.0, tab.ids, tab.xy, np.zeros_like(tab.xy)))
    cases = [
        (["fuse", rec, "--poses", poses, "--slot", "0", "-o", out], "--slot must be a positive"),
        (["fuse", str(empty), "--poses", poses, "-o", out], "no track sets to fuse"),
        (
            ["import-ti", str(text), "--radar", "r1", "--frame-period", "0.05", "-o", out],
            "no TI frame in it",
        ),
        (
            [
                "evaluate",
                "--truth",
                str(simulated / "truth.csv"),
                "--truth-poses",
                poses,
                "--tracks",
                str(late),
            ],
            "do not overlap the truth",
        ),
        (
            ["serve", "--poses", poses, "--slot", "0.1", "-o", str(tmp_path / "no" / "f.csv")],
            "does not exist",
        ),
    ]
    for args, needle in cases:
        p = oracle(*args, check=False)
        assert p.returncode == 2 and needle in p.stderr, (args, p.stderr)
        assert "Traceback" not in p.stderr
    # a radar in the poses with no message: fused, with a warning that names it
    more = json.loads(open(poses).read())
    more["radars"]["r9"] = more["radars"]["r1"]
    (tmp_path / "p9.json").write_text(json.dumps(more))
    p = oracle("fuse", rec, "--poses", str(tmp_path / "p9.json"), "-o", out, check=False)
    assert p.returncode == 0 and "radar(s) r9 have no message in" in p.stderr


def test_fuse_on_a_site_gives_floor_coordinates_and_zone_counts(simulated, tmp_path) -> None:
    """Poses in r1's frame (as oracle calibrate writes them) put on the floor plan by the
    site's anchor (r1's place in the room): the fused tracks are in room coordinates (scored
    against the truth with no further transform), nobody is reported outside the floor, and
    the zone counts match the people in each zone in most slots."""
    from oracle_radar.io import write_poses
    from oracle_radar.io.poses import PoseSet
    from oracle_radar.metrics.evaluate import evaluate_fused
    from oracle_radar.models.pose import Pose2D

    world = read_poses(simulated / "poses.json")
    rel = tmp_path / "poses-r1.json"
    write_poses(rel, world.relative_to("r1"))
    r1 = world.poses["r1"]
    zones = {
        "left": [[0, 0], [3.5, 0], [3.5, 4], [0, 4]],
        "right": [[3.5, 0], [7, 0], [7, 4], [3.5, 4]],
    }
    site = tmp_path / "site.json"
    anchor = {"radar": "r1", "x": r1.x_m, "y": r1.y_m, "theta_deg": r1.theta_deg}
    room = [[0, 0], [7, 0], [7, 4], [0, 4]]
    site.write_text(json.dumps({"name": "lab", "anchor": anchor, "floor": room, "zones": zones}))
    out, zcsv = tmp_path / "f.csv", tmp_path / "zones.csv"
    rec = str(simulated / "recording.jsonl")
    oracle(
        "fuse",
        rec,
        "--poses",
        str(rel),
        "--site",
        str(site),
        "-o",
        str(out),
        "--zones-out",
        str(zcsv),
    )
    fused = read_fused(out)
    floor = PoseSet({"floor": Pose2D(0.0, 0.0, 0.0)})
    r = evaluate_fused(read_truth(simulated / "truth.csv"), floor, fused, reference="floor")
    assert r.mota > 0.8, r
    assert ((fused.xy >= -1e-9) & (fused.xy <= [7 + 1e-9, 4 + 1e-9])).all()
    # the same fusion in the world frame of the simulation: the same tracks
    world_out = tmp_path / "w.csv"
    oracle("fuse", rec, "--poses", str(simulated / "poses.json"), "-o", str(world_out),
           "--boundary", "0,0 7,0 7,4 0,4")  # fmt: skip
    np.testing.assert_allclose(read_fused(world_out).xy, fused.xy, atol=2e-4)
    lines = zcsv.read_text().splitlines()
    assert lines[0] == "t,zone,count"
    rows = [ln.split(",") for ln in lines[1:]]
    slots = sorted({float(t) for t, _, _ in rows})
    assert len(rows) == 2 * len(slots) and {z for _, z, _ in rows} == {"left", "right"}
    truth = read_truth(simulated / "truth.csv")
    exact = []
    for t, zone, count in rows:
        at = np.abs(truth.t - float(t)) < 0.011
        xs = truth.xy[at][:, 0]
        want = int(((xs < 3.5) if zone == "left" else (xs >= 3.5)).sum())
        exact.append(int(count) == want)
    assert np.mean(exact) > 0.85
    p = oracle(
        "fuse", rec, "--poses", str(rel), "-o", str(out), "--zones-out", str(zcsv), check=False
    )
    assert p.returncode == 2 and "--zones-out needs --site" in p.stderr
