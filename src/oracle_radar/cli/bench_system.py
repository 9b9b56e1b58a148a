"""``oracle bench ...`` of the running system and of real data: speed, whole commands, the
live service, the view left open, soak, the pose watch, mirrored radars, cheap modules,
real recordings and a building's areas (the accuracy benchmarks on simulated splits are in
:mod:`.bench`)."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

from oracle_radar.cli.common import (
    CliError,
    _add_consistency_check,
    _add_tracker_options,
    _consistency,
    _keep_static,
    _live,
    _tracker_config,
    _write_json,
)


def cmd_bench_live(a: argparse.Namespace) -> int:
    import dataclasses

    _live()
    from oracle_radar.bench.live import format_live, live_latency
    from oracle_radar.bench.speed import lab_scenario

    if not a.duration > 0:
        raise CliError("--duration must be positive")
    lab = lab_scenario(a.duration)
    if a.calibrate is not None and not 0 < a.calibrate < a.duration:
        raise CliError("--calibrate must be positive and shorter than --duration")
    r = live_latency(lab, calibrate_s=a.calibrate, secure=a.secure)
    print(format_live(r))
    _write_json(a.json, dataclasses.asdict(r))
    return 0 if r.same_output else 1


def cmd_bench_speed(a: argparse.Namespace) -> int:
    from oracle_radar.bench.speed import speed_report

    text = speed_report(
        repeats=a.repeats,
        quick=a.quick,
        hall_duration_s=a.hall_duration,
        stonesoup=not a.no_stonesoup,
        output=a.output,
        command=shlex.join(["oracle", *a.argv]),
        commands=not a.no_commands,
    )
    print(text)
    if a.output:
        out = Path(a.output)
        print(f"wrote {out / 'speed.md'}, speed.json and speed.png", file=sys.stderr)
    return 0


def cmd_bench_commands(a: argparse.Namespace) -> int:
    from oracle_radar.bench.command import command_speed, format_command_speed

    if not (0 < a.duration and a.repeats >= 1):
        raise CliError("--duration must be > 0 and --repeats >= 1")
    c = command_speed((a.duration, 2 * a.duration), a.repeats)
    print(format_command_speed(c))
    _write_json(a.json, c.to_dict())
    return 0


def cmd_bench_realdata(a: argparse.Namespace) -> int:
    from oracle_radar.bench.realdata import fuse_real
    from oracle_radar.io.poses import read_poses

    res = fuse_real(
        a.recording,
        read_poses(a.poses),
        a.picture,
        title=f"{Path(a.recording).name}: each radar's own tracks",
        tracker=_tracker_config(a),
        keep_static=_keep_static(a),
    )
    print(json.dumps(res, indent=2))
    if a.picture:
        print(f"wrote {a.picture}", file=sys.stderr)
    return 0


def cmd_bench_view(a: argparse.Namespace) -> int:
    from oracle_radar.bench.view import format_view, run_view

    if not (a.minutes > 0 and a.rate > 0 and a.every > 0):
        raise CliError("--minutes, --rate and --every must be positive")
    try:
        print(format_view(run_view(a.minutes, a.rate, a.every)))
    except RuntimeError as exc:
        raise CliError(str(exc)) from None
    return 0


def cmd_bench_soak(a: argparse.Namespace) -> int:
    from oracle_radar.bench.soak import format_soak, run_soak

    if not (a.hours > 0 and a.every > 0):
        raise CliError("--hours and --every must be positive")
    print(format_soak(run_soak(a.hours, a.every)))
    return 0


def cmd_bench_watch(a: argparse.Namespace) -> int:
    import dataclasses

    from oracle_radar.bench.watch import format_watch, run_watch, watch_scenarios

    scores = run_watch(
        watch_scenarios(seeds=range(a.seeds)), workers=a.workers, turn_deg=a.turn, shift_m=a.shift
    )
    print(format_watch(scores))
    _write_json(a.json, [dataclasses.asdict(s) for s in scores])
    return 0


def cmd_bench_mirror(a: argparse.Namespace) -> int:
    import dataclasses

    from oracle_radar.bench.calibration import calibration_scenarios
    from oracle_radar.bench.mirror import format_mirror, run_mirror

    scores = run_mirror(calibration_scenarios(seeds=range(a.seeds)), workers=a.workers)
    print(format_mirror(scores))
    _write_json(a.json, [dataclasses.asdict(s) for s in scores])
    return 0


def cmd_bench_modules(a: argparse.Namespace) -> int:
    import dataclasses

    from oracle_radar.bench.modules import format_modules, module_scenarios, run_modules

    people = [int(v) for v in a.people.split(",")]
    scen = module_scenarios(seeds=range(a.seeds), people=people, duration_s=a.duration)
    if not 0 <= a.mixed <= 4:
        raise CliError("--mixed: 0 to 4 of the setups' four radars")
    scores = run_modules(
        scen,
        workers=a.workers,
        byte_error_rate=a.byte_errors,
        mixed=a.mixed,
        fusion=_consistency(a),
    )
    print(format_modules(scores))
    _write_json(a.json, [dataclasses.asdict(s) for s in scores])
    return 0


def add_watch(b) -> None:
    """``oracle bench watch``."""
    s = b.add_parser(
        "watch", help="the live service's pose watch on the simulator: false alarms, a moved radar"
    )
    s.add_argument("--seeds", type=int, default=1, help="seeds per setup x walk x people")
    s.add_argument("--turn", type=float, default=10.0, metavar="DEG", help="r3's turn")
    s.add_argument("--shift", type=float, default=0.2, metavar="M", help="r3's shift")
    s.add_argument("--workers", type=int, default=2)
    s.add_argument("--json", help="also write every sequence's result as JSON to this file")
    s.set_defaults(func=cmd_bench_watch)


def add_mirror(b) -> None:
    """``oracle bench mirror``."""
    s = b.add_parser(
        "mirror",
        help="self-calibration's check for a radar whose x axis is mirrored, on the simulator",
    )
    s.add_argument("--seeds", type=int, default=1, help="seeds per setup x walk x people")
    s.add_argument("--workers", type=int, default=2)
    s.add_argument("--json", help="also write every calibration's result as JSON to this file")
    s.set_defaults(func=cmd_bench_mirror)


def add_modules(b) -> None:
    """``oracle bench modules``."""
    s = b.add_parser(
        "modules",
        help="the pipeline on simulated HLK-LD2450 modules: UART bytes to fused tracks",
        description="Setups 1 and 2, free and parallel walks: each radar is a simulated "
        "HLK-LD2450 (three targets a frame, 10 Hz) whose UART bytes are parsed, tracked, "
        "self-calibrated and fused; MOTA of each module against the fused tracks.",
    )
    s.add_argument("--seeds", type=int, default=2, help="seeds per setup x walk x people")
    s.add_argument("--people", default="1,2,3", help="comma-separated numbers of people")
    s.add_argument("--duration", type=float, default=40.0)
    s.add_argument(
        "--byte-errors", type=float, default=1e-4, metavar="P", help="UART byte error rate"
    )
    s.add_argument(
        "--mixed",
        type=int,
        default=0,
        metavar="K",
        help="the first K radars of each setup are TI-class boards (15 Hz point clouds) "
        "among the modules",
    )
    _add_consistency_check(
        s,
        "fuse with the consistency check (as oracle fuse --consistency-check; a module "
        "blurs two people at one range into one target, which the check is for)",
    )
    s.add_argument("--workers", type=int, default=2)
    s.add_argument("--json", help="also write every sequence's scores as JSON to this file")
    s.set_defaults(func=cmd_bench_modules)


def add_view(b) -> None:
    """``oracle bench view``."""
    s = b.add_parser(
        "view", help="the live view left open in headless Chromium: keeping up, memory"
    )
    s.add_argument("--minutes", type=float, default=10.0, help="how long (10)")
    s.add_argument("--rate", type=float, default=15.0, help="slots per second (15)")
    s.add_argument("--every", type=float, default=60.0, metavar="S", help="probe every S s")
    s.set_defaults(func=cmd_bench_view)


def add_soak(b) -> None:
    """``oracle bench soak``."""
    s = b.add_parser(
        "soak", help="the live service's memory over hours of simulated messages (RSS)"
    )
    s.add_argument("--hours", type=float, default=2.0, help="simulated hours (2)")
    s.add_argument("--every", type=float, default=10.0, metavar="MIN", help="read RSS every MIN")
    s.set_defaults(func=cmd_bench_soak)


def add_realdata(b) -> None:
    """``oracle bench realdata``."""
    s = b.add_parser("realdata", help="fuse a real recording (no truth): track counts, picture")
    s.add_argument("recording")
    s.add_argument("--poses", required=True, help="poses of the recording's radars")
    s.add_argument("--picture", help="write a PNG of per-radar and fused tracks")
    _add_tracker_options(s)
    s.set_defaults(func=cmd_bench_realdata)


def add_speed(b) -> None:
    """``oracle bench speed``."""
    s = b.add_parser(
        "speed", help="tracker, calibration and fusion speed, 1 to 64 radars; vs Stone Soup"
    )
    s.add_argument("--repeats", type=int, default=5)
    s.add_argument(
        "--hall-duration",
        type=float,
        default=10.0,
        help="seconds simulated for the large halls (default 10)",
    )
    s.add_argument(
        "--quick",
        action="store_true",
        help="only the lab (4 radars, 3 people); Stone Soup on its first 10 s; whole "
        "commands on 20 and 40 s",
    )
    s.add_argument("--no-stonesoup", action="store_true", help="skip the Stone Soup comparison")
    s.add_argument(
        "--no-commands",
        action="store_true",
        help="skip the whole commands (oracle fuse on 300 and 600 s of the lab as processes, "
        "beside a bare typed decode of the same recording)",
    )
    s.add_argument("-o", "--output", help="also write speed.md, speed.json, speed.png here")
    s.set_defaults(func=cmd_bench_speed)


def add_commands(b) -> None:
    """``oracle bench commands``."""
    s = b.add_parser(
        "commands",
        help="whole commands as processes: oracle fuse on the lab beside a bare decode",
        description="oracle fuse on DURATION and 2 x DURATION seconds of the lab (4 radars, "
        "3 people, tracks only) as whole processes, beside a bare typed decode of the same "
        "recording, the package's reader, the full check per line, oracle --help and "
        "import oracle_radar (the section 'Whole commands' of oracle bench speed)",
    )
    s.add_argument("--duration", type=float, default=300.0, help="seconds (default 300)")
    s.add_argument("--repeats", type=int, default=3, help="processes per figure (median)")
    s.add_argument("--json", help="also write the figures as JSON to this file")
    s.set_defaults(func=cmd_bench_commands)


def add_live(b) -> None:
    """``oracle bench live``."""
    s = b.add_parser(
        "live", help="latency of nodes -> MQTT broker -> fusion service, lab replayed live"
    )
    s.add_argument(
        "--duration", type=float, default=20.0, help="seconds of the lab replayed (default 20)"
    )
    s.add_argument(
        "--calibrate",
        type=float,
        metavar="S",
        help="give the service no poses: it calibrates itself from the first S seconds",
    )
    s.add_argument("--json", help="also write the figures as JSON here")
    s.add_argument(
        "--secure",
        action="store_true",
        help="through a mosquitto set up as oracle broker-setup writes it: an account per "
        "radar node, the ACL, TLS (needs mosquitto and openssl)",
    )
    s.set_defaults(func=cmd_bench_live)


def cmd_bench_building(a: argparse.Namespace) -> int:
    import dataclasses

    from oracle_radar.bench.building import FULL, QUICK, building_rows, format_building

    n_radars, n_people, duration_s, tilings = QUICK if a.quick else FULL
    if a.radars:
        n_radars = a.radars
    if a.people:
        n_people = a.people
    if a.live:
        from oracle_radar.bench.building_live import format_live_building, live_building

        r = live_building(
            n_radars, n_people, a.duration or duration_s, a.tiles or 2,
            bridged=not a.one_broker, seed=a.seed, kill_at_s=a.kill_area,
        )  # fmt: skip
        print(format_live_building(r))
        _write_json(a.json, dataclasses.asdict(r))
        return 0
    poses = None
    if a.self_calibrated:
        from oracle_radar.bench.building import self_calibrated_poses

        poses, errors = self_calibrated_poses(
            n_radars, n_people, a.duration or duration_s, seed=a.seed
        )
        pos = max(e[0] for e in errors.values())
        theta = max(e[1] for e in errors.values())
        gross = sorted(r for r, (d, th) in errors.items() if d > 0.5 or th > 5.0)
        print(
            f"self-calibrated from the same walk: {len(errors)} of {n_radars} radars placed "
            f"(the others left out of every area), {len(gross)} of them off by more than "
            f"0.5 m or 5 deg ({', '.join(gross) or 'none'}); largest errors {pos:.3f} m, "
            f"{theta:.2f} deg"
        )
        for r in sorted(gross, key=lambda r: -errors[r][0]):
            i = poses.info.get(r, {})
            print(
                f"  {r}: off {errors[r][0]:.2f} m, {errors[r][1]:.1f} deg; stated std "
                f"{i.get('std_x_m', float('nan')):.2f} / {i.get('std_y_m', float('nan')):.2f} m, "
                f"{i.get('std_theta_deg', float('nan')):.1f} deg, from "
                f"{i.get('trajectory_pairs', 0)} trajectory pairs, {i.get('overlap_s', 0):g} s "
                f"with {', '.join(i.get('pairs_with', []))}"
            )
    rows = building_rows(
        n_radars, n_people, a.duration or duration_s, tilings, seed=a.seed, workers=a.workers,
        poses=poses,
    )  # fmt: skip
    how = "self-calibrated poses" if poses is not None else "true poses"
    print(format_building(rows, n_radars, n_people, how))
    _write_json(a.json, [dataclasses.asdict(r) for r in rows])
    return 0


def add_building(b) -> None:
    """``oracle bench building``."""
    s = b.add_parser(
        "building",
        help="a floor fused as N areas by N processes and joined by the building map, "
        "against one process fusing every radar",
        description="The simulator's large hall (radars on a grid, people walking across "
        "it) cut into square areas, each fused from the radars that see into it by its own "
        "fusion center in its own process; the building map keeps one id per person. "
        "Building-wide MOTA and IDF1, identity switches at hand-overs, and the fusion's "
        "time against one process fusing every radar. True poses.",
    )
    s.add_argument(
        "--quick",
        action="store_true",
        help="16 radars, 12 people, 60 s, 1 and 4 areas (default: 64 radars, 40 people, "
        "120 s, 1, 4 and 16 areas)",
    )
    s.add_argument("--radars", type=int, help="radars on the hall's grid")
    s.add_argument("--people", type=int, help="people walking")
    s.add_argument("--duration", type=float, help="seconds")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--workers", type=int, help="processes for the areas (default: the cores)")
    s.add_argument(
        "--self-calibrated",
        action="store_true",
        help="fuse with the poses oracle calibrate finds from the same walk (anchored by the "
        "true pose of the radar nearest the floor's centre) instead of the true ones",
    )
    s.add_argument(
        "--live",
        action="store_true",
        help="run it as a deployment, in real time: an oracle serve --area process per area "
        "on its own mosquitto bridged to a central one where oracle map runs; latency from "
        "a slot's end to the building's tracks, slots lost, MOTA / IDF1 against the offline "
        "fusion, the processes' CPU (needs mosquitto)",
    )
    s.add_argument("--tiles", type=int, help="with --live: areas per side of the hall (2)")
    s.add_argument(
        "--one-broker", action="store_true", help="with --live: every process on one mosquitto"
    )
    s.add_argument(
        "--kill-area",
        type=float,
        metavar="S",
        help="with --live: S seconds in, kill the first area's process and start it again at "
        "once; how long that area was dark and what the building lost",
    )
    s.add_argument("--json", help="also write the rows as JSON to this file")
    s.set_defaults(func=cmd_bench_building)
