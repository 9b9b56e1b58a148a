"""``oracle simulate``, ``track``, ``import-ti``, ``import-ld2450``, ``evaluate``: data in and
out."""

from __future__ import annotations

import argparse
import json

from oracle_radar.cli.common import (
    CliError,
    _add_mirror_option,
    _add_ti_options,
    _add_tracker_options,
    _keep_static,
    _note_clouds,
    _radars,
    _recording,
    _say_skipped,
    _ti_settings,
    _tracker_config,
)
from oracle_radar.sim.kinds import TRAJECTORY_KINDS


def cmd_simulate(a: argparse.Namespace) -> int:
    from oracle_radar.sim.scenario import grid_hall
    from oracle_radar.sim.simulate import Scenario, simulate

    kw = {}
    if a.hall:
        room, sites = grid_hall(a.hall, a.hall_spacing)
        kw = {"room": room, "sites": tuple(sites)}
    if a.ld2450:
        from oracle_radar.sim.ld2450 import LD2450_RADAR
        from oracle_radar.sim.timing import TimingModel

        kw |= {"radar": LD2450_RADAR, "timing": TimingModel(loss_probability=0.0)}
    elif a.byte_errors:
        raise CliError("--byte-errors is for --ld2450")
    sc = Scenario(
        setup=a.setup,
        trajectory=a.trajectory,
        n_people=a.people,
        duration_s=a.duration,
        seed=a.seed,
        **kw,
    )
    if a.ld2450:
        from oracle_radar.sim.ld2450 import write_ld2450

        sim = simulate(sc, run_tracker=False)
        paths = write_ld2450(
            sim,
            a.output,
            byte_error_rate=a.byte_errors,
            points_only=a.points_only,
            seed=a.seed,
        )
        what = "HLK-LD2450 captures"
    else:
        sim = simulate(sc, run_tracker=not a.points_only)
        paths = sim.write(a.output)
        what = f"{len(sim.messages)} messages"
    print(
        f"wrote {what} of {len(sim.sites)} radars, "
        f"{sim.motion.n_people} people, {a.duration:g} s: "
        + ", ".join(str(p) for p in paths.values())
    )
    return 0


def cmd_track(a: argparse.Namespace) -> int:
    from oracle_radar.io.recording import write_recording
    from oracle_radar.sensor.static import count_static
    from oracle_radar.sensor.tracker import track_messages

    cfg = _tracker_config(a)
    tally: dict = {}
    dropped: dict = {}
    msgs = count_static(_recording(a, _radars(a.radars)), tally)
    tracked = track_messages(
        msgs, cfg, keep_points=a.keep_points, keep_static=_keep_static(a), dropped_static=dropped
    )
    n = write_recording(a.output, tracked, point_decimals=4)  # streamed: notes come after
    _say_skipped(a)
    _note_clouds(tally, a, cfg, dropped)
    print(f"wrote {n} messages with tracks to {a.output}")
    return 0


def cmd_import_ti(a: argparse.Namespace) -> int:
    from oracle_radar.io.recording import write_recording
    from oracle_radar.io.ti import TIStats, read_ti, ti_messages
    from oracle_radar.sensor.static import count_static

    period, tilt = _ti_settings(a, need_period=True)
    for name in ("pos_std", "vel_std"):
        if not getattr(a, name) > 0:
            raise CliError(f"--{name.replace('_', '-')} must be positive")
    stats, skipped = TIStats(), [0]
    msgs = ti_messages(
        read_ti(a.capture, stats=stats),
        a.radar,
        frame_period_s=period,
        t0=a.t0,
        elevation_tilt_deg=tilt,
        tracks=not a.points_only,
        points=not a.no_points,
        pos_std_m=a.pos_std,
        vel_std_mps=a.vel_std,
        skipped=skipped,
    )
    tally: dict = {}
    n = write_recording(a.output, count_static(msgs, tally), point_decimals=4)
    what = "points" if a.points_only else "TI's tracks"
    print(f"{a.capture}: {stats.summary()}")
    if not stats.frames:
        raise CliError(
            f"{a.capture}: no TI frame in it (no magic word): is it a capture of the radar's "
            "data UART?"
        )
    if not a.points_only and stats.untracked and not n:
        raise CliError(
            f"{a.capture}: the radar runs the out-of-box demo (points, no tracker): "
            "give --points-only"
        )
    if tally and tally[a.radar][0]:
        total, zero = tally[a.radar][:2]
        print(
            f"{100 * zero / total:.0f} % of the {total} points written have zero doppler "
            "(static; --static-doppler 0 drops them before oracle's tracker)"
        )
    print(
        f"wrote {n} messages with {what} to {a.output} (frame period {period:g} s, "
        f"elevation tilt {tilt:g} deg; {skipped[0]} frames left out: "
        f"{'points' if a.points_only else 'target list'} lost)"
    )
    return 0


def cmd_import_ld2450(a: argparse.Namespace) -> int:
    from oracle_radar.io.ld2450 import LD2450Stats, ld2450_messages, read_ld2450
    from oracle_radar.io.recording import write_recording
    from oracle_radar.sensor.tracker import track_messages

    if not a.frame_period > 0:
        raise CliError("--frame-period must be positive")
    stats = LD2450Stats()
    msgs = ld2450_messages(
        read_ld2450(a.capture, stats=stats),
        a.radar,
        frame_period_s=a.frame_period,
        t0=a.t0,
        mirror_x=a.mirror_x,
    )
    if not a.points_only:
        msgs = track_messages(
            msgs, _tracker_config(a, "ld2450"), keep_points=True, keep_static=True
        )
    n = write_recording(a.output, msgs, point_decimals=4)
    print(f"{a.capture}: {stats.summary()}")
    if not stats.frames:
        raise CliError(
            f"{a.capture}: no HLK-LD2450 frame found (the module's UART, 256000 baud, "
            "frames AA FF 03 00 ... 55 CC)"
        )
    what = "targets as points" if a.points_only else "tracks (oracle's tracker) and targets"
    print(f"wrote {n} messages with {what} to {a.output} (frame period {a.frame_period:g} s)")
    return 0


def cmd_evaluate(a: argparse.Namespace) -> int:
    from oracle_radar.io.poses import read_poses
    from oracle_radar.io.tables import read_fused, read_truth
    from oracle_radar.metrics.evaluate import evaluate_fused

    truth = read_truth(a.truth)
    poses = read_poses(a.truth_poses)
    fused = read_fused(a.tracks)
    if len(truth) and len(fused):
        (t0, t1), (f0, f1) = (truth.t.min(), truth.t.max()), (fused.t.min(), fused.t.max())
        if f1 < t0 or f0 > t1:
            raise CliError(
                f"the tracks of {a.tracks} ({f0:.3f}-{f1:.3f} s) do not overlap the truth of "
                f"{a.truth} ({t0:.3f}-{t1:.3f} s): are they on one clock?"
            )
    try:
        r = evaluate_fused(
            truth, poses, fused, reference=a.reference, max_distance_m=a.max_distance
        )
    except KeyError as exc:
        raise CliError(str(exc.args[0])) from None
    if a.json:
        print(json.dumps(r.as_dict(), indent=2))
    else:
        print(
            f"MOTA {100 * r.mota:.2f} %  MOTP {r.motp_m:.4f} m  IDF1 {100 * r.idf1:.2f} %  "
            f"switches {r.num_switches}  misses {r.num_misses}  "
            f"false positives {r.num_false_positives}  objects {r.num_objects}  "
            f"(gate {a.max_distance:g} m)"
        )
    return 0


def add_simulate(sub) -> None:
    """``oracle simulate``."""
    s = sub.add_parser("simulate", help="simulate radars and people; write recording, truth, poses")
    s.add_argument("-o", "--output", required=True, help="output folder")
    s.add_argument("--setup", type=int, choices=(1, 2), default=1, help="the paper's setup")
    s.add_argument("--trajectory", choices=TRAJECTORY_KINDS, default="free")
    s.add_argument("--people", type=int, default=3, help="number of people (default 3)")
    s.add_argument("--duration", type=float, default=40.0, help="seconds (default 40)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument(
        "--hall",
        type=int,
        default=0,
        metavar="N",
        help="instead of the lab: a hall with N radars on a grid",
    )
    s.add_argument("--hall-spacing", type=float, default=5.0, help="grid spacing of --hall (m)")
    s.add_argument(
        "--points-only", action="store_true", help="write points only (no per-radar tracks)"
    )
    s.add_argument(
        "--ld2450",
        action="store_true",
        help="the radars are HLK-LD2450 modules: also write each one's UART bytes "
        "(NAME.ld2450.bin, first-frame times in ld2450.json); the recording is what "
        "oracle import-ld2450 makes of them",
    )
    s.add_argument(
        "--byte-errors",
        type=float,
        default=0.0,
        metavar="P",
        help="with --ld2450: replace each UART byte by a random one with probability P",
    )
    s.set_defaults(func=cmd_simulate)


def add_track(sub) -> None:
    """``oracle track``."""
    s = sub.add_parser("track", help="run the per-radar tracker over a recording of points")
    s.add_argument("recording")
    s.add_argument(
        "--strict",
        action="store_true",
        help="stop at the first bad line of the recording (default: skip it, named in a warning)",
    )
    s.add_argument("-o", "--output", required=True, help="output recording (.jsonl[.gz])")
    s.add_argument("--radars", help="comma-separated radar names to keep")
    s.add_argument("--keep-points", action="store_true", help="keep points beside tracks")
    _add_tracker_options(s)
    s.set_defaults(func=cmd_track)


def add_import_ti(sub) -> None:
    """``oracle import-ti``."""
    s = sub.add_parser(
        "import-ti",
        help="a capture of a TI People Tracking radar's data port as a recording",
        description="Read the UART frames of TI's 3D People Tracking demo (TLVs 1020 points, "
        "1010 targets), skip what is damaged, write radar messages: TI's targets as tracks "
        "(with points), or points only for oracle's own tracker (--points-only).",
    )
    s.add_argument("capture", help="bytes as they came off the data port (.bin)")
    s.add_argument("-o", "--output", required=True, help="output recording (.jsonl[.gz])")
    _add_ti_options(s, radar_required=True)
    s.add_argument("--t0", type=float, default=0.0, help="time of the first frame (default 0)")
    s.add_argument("--no-points", action="store_true", help="write TI's tracks without points")
    s.add_argument(
        "--pos-std", type=float, default=0.1, metavar="M", help="position std of TI's tracks"
    )
    s.add_argument(
        "--vel-std", type=float, default=0.5, metavar="MPS", help="velocity std of TI's tracks"
    )
    s.set_defaults(func=cmd_import_ti)


def add_import_ld2450(sub) -> None:
    """``oracle import-ld2450``."""
    s = sub.add_parser(
        "import-ld2450",
        help="a capture of an HLK-LD2450's UART as a recording",
        description="Read the 30-byte target frames of an HLK-LD2450 (a 24 GHz module that "
        "tracks up to three people), skip what is damaged, and write radar messages: each "
        "target as a point, tracked by oracle's per-radar tracker (the module's targets "
        "carry no velocity or covariance), or the points only (--points-only).",
    )
    s.add_argument("capture", help="bytes as they came off the UART (.bin)")
    s.add_argument("-o", "--output", required=True, help="output recording (.jsonl[.gz])")
    s.add_argument("--radar", required=True, help="the radar's name")
    s.add_argument(
        "--frame-period", type=float, default=0.1, metavar="S", help="seconds between frames"
    )
    s.add_argument("--t0", type=float, default=0.0, help="time of the first frame (default 0)")
    s.add_argument("--points-only", action="store_true", help="the targets as points, untracked")
    _add_mirror_option(s)
    _add_tracker_options(s)
    s.set_defaults(func=cmd_import_ld2450)


def add_evaluate(sub) -> None:
    """``oracle evaluate``."""
    s = sub.add_parser("evaluate", help="CLEAR-MOT of fused tracks against ground truth")
    s.add_argument("--truth", required=True, help="truth CSV (t,person,x,y), world frame")
    s.add_argument("--truth-poses", required=True, help="true radar poses (world frame)")
    s.add_argument("--tracks", required=True, help="fused tracks CSV (t,track_id,x,y,vx,vy)")
    s.add_argument(
        "--reference",
        help="radar whose frame the tracks are in (default: the first radar of the truth poses)",
    )
    s.add_argument("--max-distance", type=float, default=0.5, help="gate in m (default 0.5)")
    s.add_argument("--json", action="store_true", help="print all metrics as JSON")
    s.set_defaults(func=cmd_evaluate)
