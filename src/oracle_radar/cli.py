"""The ``oracle`` command: parses arguments and calls the library; nothing else."""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from oracle_radar import __version__
from oracle_radar.io.errors import FormatError
from oracle_radar.sim.people import TRAJECTORY_KINDS


class CliError(Exception):
    """A one-line reason for a non-zero exit."""


def _radars(value: str | None) -> list[str] | None:
    if value is None:
        return None
    names = [v.strip() for v in value.split(",") if v.strip()]
    if not names:
        raise CliError("--radars needs at least one radar name")
    return names


def _write_json(path: str | None, obj: object) -> None:
    """The benchmarks' ``--json FILE``: write ``obj`` there when asked."""
    if path:
        Path(path).write_text(json.dumps(obj, indent=2) + "\n", encoding="utf-8")


# --------------------------------------------------------------------------- commands


def _add_tracker_options(s: argparse.ArgumentParser) -> None:
    s.add_argument(
        "--tracker",
        choices=("cloud", "ld2450"),
        help="what the points are: a radar's point cloud, several points per person, "
        "clustered (cloud, the default), or an HLK-LD2450's targets, one point per person "
        "(ld2450, the default for an LD2450 source)",
    )
    s.add_argument(
        "--static-doppler",
        type=float,
        metavar="MPS",
        help="drop points whose |doppler| is at most MPS m/s before tracking: static-clutter "
        "removal for radars configured without it (0: the zero-doppler bin only; by default "
        "that bin is dropped for a radar whose first points are mostly at zero doppler)",
    )
    s.add_argument(
        "--keep-static",
        action="store_true",
        help="keep the zero-doppler points of a radar whose points are mostly at zero doppler "
        "(by default its zero-doppler bin is dropped before tracking, and a note says so)",
    )
    s.add_argument(
        "--refine-eps",
        type=float,
        metavar="M",
        help="cluster again with this radius (m) every cluster wider than one person, to "
        "divide people who walk abreast (TrackerConfig.refine_eps_m; default 0.25 for point "
        "clouds; 0: off)",
    )


def _add_ti_options(s: argparse.ArgumentParser, radar_required: bool) -> None:
    """A TI radar's name, configuration and mounting (``import-ti``, ``node``)."""
    s.add_argument("--radar", required=radar_required, help="the radar's name")
    s.add_argument("--cfg", help="the chirp configuration (.cfg): frame period, elevation tilt")
    s.add_argument("--frame-period", type=float, metavar="S", help="seconds between frames")
    s.add_argument(
        "--elevation-tilt",
        type=float,
        metavar="DEG",
        help="downward tilt of the radar, levelled out of points and tracks (default: the "
        "cfg's sensorPosition, else 0)",
    )
    s.add_argument(
        "--points-only",
        action="store_true",
        help="the points, for oracle's tracker, not TI's tracks",
    )


def _add_mirror_option(s: argparse.ArgumentParser) -> None:
    s.add_argument(
        "--mirror-x",
        action="store_true",
        help="an HLK-LD2450 whose x points left when looking along its boresight",
    )


def _refine_eps(value: float) -> float | None:
    """``--refine-eps``: 0 turns the finer clustering off."""
    return None if value == 0 else value


def _tracker_config(a: argparse.Namespace, default: str = "cloud"):
    import dataclasses

    from oracle_radar.io.ld2450 import TRACKER as LD2450_TRACKER
    from oracle_radar.sensor.tracker import TrackerConfig

    base = LD2450_TRACKER if (a.tracker or default) == "ld2450" else TrackerConfig()
    try:
        base = dataclasses.replace(base, static_doppler_mps=a.static_doppler)
    except ValueError as exc:
        raise CliError(f"--static-doppler: {exc}") from None
    if a.refine_eps is not None:
        try:
            base = dataclasses.replace(base, refine_eps_m=_refine_eps(a.refine_eps))
        except ValueError as exc:
            raise CliError(f"--refine-eps: {exc}") from None
    return base


def _keep_static(a: argparse.Namespace, default: str = "cloud") -> bool:
    """Whether a radar's zero-doppler points are kept however many they are: asked for, or
    an HLK-LD2450 (its points are targets, and a person standing still has speed 0)."""
    return a.keep_static or (a.tracker or default) == "ld2450"


def _note_clouds(
    tally: dict[str, list], a: argparse.Namespace, tracker, dropped: dict[str, float]
) -> None:
    """A note per radar whose zero-doppler bin was dropped (``dropped``: radar -> share of
    zero-doppler points), or, with ``--keep-static``, that would have been,
    and, where ``tracker`` clusters finer, per radar whose clouds are stacked frames, from a
    :func:`~oracle_radar.sensor.tracker.count_static` tally."""
    from oracle_radar.sensor.tracker import STATIC_AUTO_SHARE

    for r, share in dropped.items():
        print(
            f"oracle: note: {100 * share:.0f} % of radar {r}'s first points have zero doppler "
            "(static clutter the radar did not remove): its zero-doppler bin is dropped "
            "before tracking (--keep-static keeps it)",
            file=sys.stderr,
        )
    for r, (n, zero, clouds, stacked) in tally.items():
        if a.static_doppler is None and a.keep_static and zero > STATIC_AUTO_SHARE * n:
            print(
                f"oracle: note: {100 * zero / n:.0f} % of radar {r}'s points have zero doppler "
                "(static clutter the radar did not remove); kept (--keep-static)",
                file=sys.stderr,
            )
        if tracker.refine_eps_m is not None and stacked > 0.5 * clouds:
            print(
                f"oracle: note: {stacked} of radar {r}'s {clouds} clouds repeat most of the "
                "cloud before (several frames stacked into each); the tracker does not "
                "cluster those finer (--refine-eps)",
                file=sys.stderr,
            )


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


def _recording(a: argparse.Namespace, radars=None):
    """The messages of ``a.recording``: a bad line (cut, malformed, a damaged ``.gz``) is
    skipped and named afterwards (:func:`_say_skipped`); with ``--strict`` the first one
    stops the command with its file, line and field."""
    from oracle_radar.io.recording import iter_recording

    a.skipped_lines = []
    mode = "raise" if getattr(a, "strict", False) else "skip"
    return iter_recording(a.recording, radars=radars, on_error=mode, errors=a.skipped_lines)


def _say_skipped(a: argparse.Namespace) -> None:
    errs = getattr(a, "skipped_lines", [])
    if errs:
        some = errs if len(errs) <= 5 else [*errs[:4], "...", errs[-1]]  # (the last: why it ends)
        shown = "; ".join(str(e) for e in some)
        print(
            f"oracle: warning: {len(errs)} bad line(s) of {a.recording} skipped (--strict "
            f"stops at the first): {shown}",
            file=sys.stderr,
        )


def cmd_track(a: argparse.Namespace) -> int:
    from oracle_radar.io.recording import write_recording
    from oracle_radar.sensor.tracker import count_static, track_messages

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


def _ti_settings(a: argparse.Namespace, need_period: bool) -> tuple[float | None, float]:
    """(frame period s, downward tilt deg) of a TI radar: the options, else its --cfg."""
    from oracle_radar.io.ti import read_ti_config

    cfg = read_ti_config(a.cfg) if a.cfg else None
    period = a.frame_period if a.frame_period is not None else cfg and cfg.frame_period_s
    if need_period and (not period or period <= 0):
        raise CliError("the frame period is unknown: give --frame-period or a --cfg with frameCfg")
    tilt = a.elevation_tilt
    if tilt is None:
        tilt = cfg.elevation_tilt_deg if cfg and cfg.elevation_tilt_deg is not None else 0.0
    return period, tilt


def cmd_import_ti(a: argparse.Namespace) -> int:
    from oracle_radar.io.recording import write_recording
    from oracle_radar.io.ti import TIStats, read_ti, ti_messages
    from oracle_radar.sensor.tracker import count_static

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


def _live():
    """The service modules, or a clear reason why they cannot run."""
    try:
        import paho.mqtt.client  # noqa: F401
    except ImportError:
        raise CliError(
            "the live service needs paho-mqtt: pip install '.[live]' in the oracle-radar folder"
        ) from None
    from oracle_radar.service import bus

    return bus


def _add_bus_options(s: argparse.ArgumentParser, session: str | None = None) -> None:
    s.add_argument(
        "--session",
        default=session,
        metavar="ID",
        help="the MQTT client id whose session the broker keeps while this client is away "
        "(clean session off: subscriptions and QoS 1 messages wait for it)"
        + (f" (default {session}; 'none': a fresh session)" if session else ""),
        type=lambda v: None if v.lower() == "none" else v,
    )
    s.add_argument("--username", help="the MQTT account (oracle broker-setup writes one per node)")
    s.add_argument(
        "--password-file",
        metavar="FILE",
        help="the account's password, first line of FILE (else $ORACLE_MQTT_PASSWORD; never "
        "on the command line)",
    )
    s.add_argument(
        "--tls-ca", metavar="CA.pem", help="TLS: the CA that signed the broker's certificate"
    )
    s.add_argument("--tls-cert", metavar="CERT.pem", help="TLS: this client's certificate")
    s.add_argument("--tls-key", metavar="KEY.pem", help="TLS: this client's key")
    s.add_argument(
        "--transport",
        choices=("tcp", "websockets"),
        default="tcp",
        help="MQTT over TCP (default) or over WebSocket (a broker behind a web proxy)",
    )


def _bus_auth(a: argparse.Namespace, bus):
    """The account and TLS settings of ``serve`` / ``node``."""
    try:
        password = bus.read_password(a.password_file)
        if a.password_file and a.username is None:
            raise bus.BusError("--password-file needs --username")
        return bus.MqttAuth(
            a.username, password if a.username else None, a.tls_ca, a.tls_cert, a.tls_key
        )
    except bus.BusError as exc:
        raise CliError(str(exc)) from None


def cmd_broker_setup(a: argparse.Namespace) -> int:
    from oracle_radar.service.broker import FUSION_ACCOUNT, write_broker_setup

    radars = _radars(a.radars) or []
    try:
        files = write_broker_setup(
            a.output, radars, port=a.port, bind=a.bind, tls_cert=a.tls_cert,
            tls_key=a.tls_key, tls_ca=a.tls_ca, require_certificate=a.require_certificate,
            run_as=a.run_as,
        )  # fmt: skip
    except (ValueError, OSError) as exc:
        raise CliError(f"broker-setup: {exc}") from None
    out = Path(a.output)
    tls = " --tls-ca CA.pem" if a.tls_cert else ""
    print(f"wrote {out / 'mosquitto.conf'}, passwd, acl and {len(files)} accounts")
    print(f"run the broker: mosquitto -c {out / 'mosquitto.conf'}")
    print(
        f"the service: oracle serve ... --username {FUSION_ACCOUNT} --password-file "
        f"{files[FUSION_ACCOUNT]}{tls}"
    )
    for r in radars:
        print(
            f"node {r}: oracle node ... --radar {r} --username {r} --password-file {files[r]}{tls}"
        )
    return 0


def cmd_serve(a: argparse.Namespace) -> int:
    import signal

    bus = _live()
    from oracle_radar.fusion import FusionConfig
    from oracle_radar.io.poses import poses_to_dict, read_poses, write_poses
    from oracle_radar.service.fusion import (
        CalibratingService,
        FusionService,
        run_service,
        slot_json,
    )

    if (a.poses is None) == (a.calibrate is None):
        raise CliError("give --poses POSES.json, or --calibrate SECONDS to calibrate live")
    if not a.slot > 0:
        raise CliError("--slot must be a positive number of seconds")
    poses = read_poses(a.poses) if a.poses else None
    site = zones = None
    if a.site:
        from oracle_radar.io.site import read_site
        from oracle_radar.service import zones as zones_mod

        site = read_site(a.site)
        if poses is not None:
            try:
                poses = site.floor_poses(poses)
            except KeyError as exc:
                raise CliError(f"{a.site}: {exc.args[0]}") from None
        zones = zones_mod.ZoneWatch(site, hold_s=a.zone_hold)
    for option, path in (
        ("-o", a.output),
        ("--record", a.record),
        ("--adopt-poses", a.adopt_poses),
    ):
        if path and not Path(path).parent.is_dir():
            raise CliError(f"{option} {path}: the folder {Path(path).parent} does not exist")
    host, port = bus.parse_address(a.broker)
    try:
        client = bus.MqttBus(
            host, port, auth=_bus_auth(a, bus), session=a.session, transport=a.transport,
            will=None if site is None else (zones_mod.status_topic(site.name), b"offline"),
        )  # fmt: skip
    except bus.BusError as exc:
        raise CliError(str(exc)) from None
    view = None
    if a.web is not None:
        from oracle_radar.service.web import LiveView

        def known_poses() -> dict:
            ps = poses if poses is not None else service.poses_
            return {} if ps is None else poses_to_dict(ps)["radars"]

        try:
            view = LiveView(
                a.web_host,
                a.web,
                lambda: service.stats.as_dict(),
                known_poses,
                lambda: service.radar_status.as_dict(time.time()),
                site=(lambda: {}) if site is None else (lambda: zones_mod.site_json(site)),
                zones=(lambda: {}) if zones is None else zones.as_dict,
            )
        except OSError as exc:
            client.close()
            raise CliError(f"--web {a.web}: cannot serve on {a.web_host}:{a.web}: {exc}") from None
        print(f"live view on http://{a.web_host}:{view.port}/", flush=True)

    if site is not None:  # Home Assistant finds the zones; every zone starts empty
        for topic, body in zones_mod.discovery_messages(site):
            client.publish(topic, body, retain=True)
        for zone in site.zones:
            client.publish(
                zones_mod.zone_topic(site.name, zone), zones.payload(zone, time.time()), retain=True
            )
        client.publish(zones_mod.status_topic(site.name), b"online", retain=True)

    def on_slot(slot) -> None:
        body = slot_json(slot)
        client.publish(bus.FUSED_TOPIC, body)
        if view is not None:
            view.publish(body)
        if zones is not None:
            for zone in zones.update(slot.t, slot.ids, slot.states[:, :2]):
                client.publish(
                    zones_mod.zone_topic(site.name, zone), zones.payload(zone, slot.t), retain=True
                )

    def on_poses(found, cal) -> None:
        if a.poses_out:
            write_poses(a.poses_out, found)
        lost = "; ".join(f"{r} not placed: {why}" for r, why in cal.unreachable_.items())
        print(
            f"calibrated: radars {', '.join(found.names)} in the frame of {found.reference}"
            + (f"; {lost}" if lost else ""),
            flush=True,
        )
        for line in _mirror_warnings(cal):
            print(f"oracle: warning: {line}", file=sys.stderr, flush=True)
        if a.watch_poses is not None:  # from now on, watch the poses found
            start_watch(found)
            service.on_message = watching[0].saw

    if not a.max_ahead > 0:
        raise CliError("--max-ahead must be a positive number of seconds")
    cfg = FusionConfig(
        slot_s=a.slot,
        max_latency_s=_max_latency(a),
        boundary=None if site is None else _floor(site),
        max_ahead_s=a.max_ahead,
    )
    watching: list = []  # the pose watch, once there are poses to watch
    if a.watch_poses is not None and not a.watch_poses > 0:
        raise CliError("--watch-poses must be a positive number of seconds")

    if a.adopt_poses and a.watch_poses is None:
        raise CliError("--adopt-poses needs --watch-poses SECONDS (what finds the new pose)")

    def start_watch(p) -> None:
        from oracle_radar.service.watch import PoseWatch

        def said(drift) -> None:
            then = "using it from the next slot" if a.adopt_poses else "recalibrate to use it"
            print(f"oracle: warning: {drift}; {then}", file=sys.stderr, flush=True)
            if not a.adopt_poses:
                return
            # the pose found is in the watch's reference radar's frame: into the service's
            service.adopt_pose(drift.radar, p.poses[watching[0].reference].compose(drift.pose))
            watching[0].adopt(drift)

        watching.append(PoseWatch(p, every_s=a.watch_poses, on_drift=said, in_process=False))

    if a.watch_poses is not None and poses is not None:
        start_watch(poses)
    if poses is not None:
        service = FusionService(
            poses.poses,
            cfg,
            record=a.record,
            on_slot=on_slot,
            on_message=watching[0].saw if watching else None,
            pose_log=a.adopt_poses,
            output=a.output,
            keep_slots=False,
        )
        what = f"fusing radars {', '.join(poses.names)}"
    else:
        try:
            service = CalibratingService(
                cfg,
                reference=a.reference,
                radars=_radars(a.radars),
                every_s=a.calibrate,
                keep_s=a.keep,
                record=a.record,
                on_slot=on_slot,
                on_poses=on_poses,
                pose_log=a.adopt_poses,
                output=a.output,
                keep_slots=False,
                frame=None if site is None else site.floor_poses,
            )
        except ValueError as exc:
            raise CliError(f"--calibrate: {exc}") from None
        what = f"calibrating from the first {a.calibrate:g} s of messages, then fusing"
    client.subscribe(bus.RADAR_TOPIC + "#", lambda topic, payload: service.receive(payload, topic))
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    print(f"{what} from {host}:{port}, slots of {a.slot:g} s", flush=True)
    run_service(
        service, tick_s=min(a.slot / 2, 0.05), duration_s=a.duration, idle_exit_s=a.idle_exit,
        stop=lambda: bool(stop), on_tick=lambda now: watching and watching[0].poll(now),
    )  # fmt: skip
    if watching:
        watching[0].join()
    service.close()
    if site is not None:
        client.publish(zones_mod.status_topic(site.name), b"offline", retain=True)
    client.close()
    if view is not None:
        view.close()
    st = service.stats
    print(
        f"received {service.received} messages, accepted {st.accepted}; late {st.late}, "
        f"duplicate {st.duplicate}, malformed {st.malformed}, unknown radar {st.unknown_radar}, "
        f"on another radar's topic {st.wrong_topic}, too frequent {st.too_frequent}, "
        f"too large {st.too_large}; "
        f"{service.n_slots} slots" + (f" -> {a.output}" if a.output else "")
    )
    waits = _waits_line(service.waits, cfg.max_latency_s)
    if waits:
        print(waits)
    if watching:
        moved = ", ".join(sorted(watching[0].moved)) or "none"
        print(
            f"poses watched: {watching[0].checks} checks; radars that look moved: {moved}"
            + "".join(
                f"; {c.radar}'s new pose used from slot {c.slot}" for c in service.pose_changes
            )
        )
    if client.errors:
        print(
            f"oracle: warning: {client.errors} messages failed in the service "
            f"(last: {client.last_error})",
            file=sys.stderr,
        )
    if poses is None and service.fusion is None:
        print(
            f"oracle: warning: no radar could be calibrated in {service.tries} tries",
            file=sys.stderr,
        )
    dropped = service.dropped if poses is None else 0
    if dropped:
        print(
            f"kept the last {service.keep_s:g} s of messages while waiting for a calibration: "
            f"{dropped} older ones not fused"
        )
    used = a.poses or a.poses_out
    if a.record and used and service.t0 is not None:
        radars = "" if poses is not None else f" --radars {','.join(service.poses_.names)}"
        since = f" --since-rx {service.since_rx!r}" if dropped else ""
        changes = f" --pose-changes {a.adopt_poses}" if service.pose_changes else ""
        print(
            f"oracle fuse {a.record} --poses {used}{radars} --slot {a.slot!r} "
            f"--t0 {service.t0!r} --until {service.until!r}{since}{changes} "
            f"--max-latency {a.max_latency!r} -o FUSED.csv gives the same fused tracks"
        )
    return 0


def cmd_node(a: argparse.Namespace) -> int:
    bus = _live()
    from oracle_radar.io import ld2450
    from oracle_radar.io.recording import iter_recording
    from oracle_radar.io.ti import TIStats, read_ti, ti_messages
    from oracle_radar.service.node import (
        RadarConfigError,
        configure_ti_radar,
        paced,
        run_node,
        serial_ld2450_messages,
        serial_reader,
        serial_ti_messages,
        teed,
    )

    kinds = ("replay", "ti_capture", "ti_serial", "ld2450_capture", "ld2450_serial")
    sources = [k for k in kinds if getattr(a, k)]
    if len(sources) != 1:
        raise CliError(
            "give one source: --replay, --ti-capture, --ti-serial, --ld2450-capture or "
            "--ld2450-serial"
        )
    (kind,) = sources
    is_ld = kind.startswith("ld2450")
    if a.ti_cli and kind != "ti_serial":
        raise CliError("--ti-cli configures a radar read with --ti-serial")
    if a.save_bytes and not kind.endswith("serial"):
        raise CliError("--save-bytes saves what a serial source reads")
    stop_radar = capture = None
    stats = ld2450.LD2450Stats() if is_ld else TIStats()
    if kind.startswith("ti_"):  # the frame period (a capture's time base) and the tilt
        period, tilt = _ti_settings(a, need_period=kind == "ti_capture")
        ti_kw = {"elevation_tilt_deg": tilt, "tracks": not a.points_only}
    if kind == "replay":
        msgs = paced(iter_recording(a.replay, radars=_radars(a.radars)))
    elif not a.radar:
        raise CliError(f"--{kind.replace('_', '-')} needs --radar NAME")
    elif kind == "ld2450_capture":
        frames = ld2450.read_ld2450(a.ld2450_capture, stats=stats)
        msgs = paced(ld2450.ld2450_messages(frames, a.radar, mirror_x=a.mirror_x))
    elif kind == "ti_capture":
        frames = read_ti(a.ti_capture, stats=stats)
        msgs = paced(ti_messages(frames, a.radar, frame_period_s=period, **ti_kw))
    else:
        device = getattr(a, kind)
        baud = a.baud or (ld2450.BAUD if is_ld else 921600)

        def configure_again() -> None:  # the radar came back (replugged, rebooted)
            if not (a.ti_cli and a.cfg):
                return
            try:
                configure_ti_radar(a.ti_cli, a.cfg, a.cli_baud)
                print(f"configured the radar on {a.ti_cli} again", flush=True)
            except (OSError, RadarConfigError) as exc:
                print(f"oracle: warning: configuring it again: {exc}", file=sys.stderr, flush=True)

        if a.reopen is not None and not a.reopen >= 0:
            raise CliError("--reopen must be a number of seconds >= 0")
        try:
            read = serial_reader(
                device, baud, eof_idle_s=a.eof_idle, reopen_s=a.reopen, on_reopen=configure_again
            )
        except ImportError:
            raise CliError(
                f"--{kind.replace('_', '-')} needs pyserial: pip install '.[live]' in the "
                "oracle-radar folder"
            ) from None
        except OSError as exc:
            raise CliError(str(exc)) from None
        if a.save_bytes:
            try:
                capture = open(a.save_bytes, "wb")  # open while the node runs
            except OSError as exc:
                raise CliError(f"--save-bytes: {exc}") from None
            read = teed(read, capture)
        print(f"reading {device} at {baud} baud", flush=True)  # open: bytes count from now
        if a.ti_cli:
            if not a.cfg:
                raise CliError("--ti-cli needs --cfg, the configuration to send")
            try:
                stop_radar = configure_ti_radar(a.ti_cli, a.cfg, a.cli_baud)
            except ImportError:
                raise CliError(
                    "--ti-cli needs pyserial: pip install '.[live]' in the oracle-radar folder"
                ) from None
            except (OSError, RadarConfigError) as exc:
                raise CliError(str(exc)) from None
            print(f"configured the radar on {a.ti_cli} from {a.cfg}", flush=True)
        if is_ld:
            msgs = serial_ld2450_messages(read, a.radar, stats=stats, mirror_x=a.mirror_x)
        else:
            msgs = serial_ti_messages(read, a.radar, stats=stats, **ti_kw)
    host, port_ = bus.parse_address(a.broker)
    try:
        client = bus.MqttBus(
            host, port_, auth=_bus_auth(a, bus), session=a.session, transport=a.transport
        )
    except bus.BusError as exc:
        raise CliError(str(exc)) from None
    tracker = _tracker_config(a, "ld2450" if is_ld else "cloud")

    def stopped(*_) -> None:  # systemd's stop (SIGTERM) ends the node as Ctrl-C does
        raise KeyboardInterrupt

    import signal

    signal.signal(signal.SIGTERM, stopped)
    try:
        n = run_node(
            msgs,
            client.publish,
            tracker=tracker,
            keep_static=_keep_static(a, "ld2450" if is_ld else "cloud"),
        )
    except KeyboardInterrupt:
        n = None
    finally:
        if stop_radar is not None:
            stop_radar()
        if capture is not None:
            capture.close()
    client.close(timeout_s=15.0)  # (what a broker outage held back is sent first)
    if kind != "replay":
        print(f"{getattr(a, kind)}: {stats.summary()}")
    print(f"published {n if n is not None else 'some'} track sets to {host}:{port_}")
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


def cmd_calibrate(a: argparse.Namespace) -> int:
    from oracle_radar.calibration import CalibrationConfig, CalibrationError, Calibrator
    from oracle_radar.io.poses import write_poses
    from oracle_radar.sensor.tracker import count_static

    cfg = CalibrationConfig(
        method=a.method, masking=not a.no_masking, estimate_clock=a.estimate_clock, slot_s=a.slot
    )
    tracker = _tracker_config(a)
    radars = _radars(a.radars)
    tally: dict = {}
    msgs = list(count_static(_recording(a, radars), tally))
    _say_skipped(a)
    try:
        cal = Calibrator(
            reference=a.reference,
            radars=radars,
            config=cfg,
            tracker=tracker,
            keep_static=_keep_static(a),
            check_mirror=not a.no_mirror_check,
        ).fit(msgs)
    except CalibrationError as exc:
        raise CliError(str(exc)) from None
    _note_clouds(tally, a, tracker, cal.static_dropped_)
    placed = [r for r in cal.poses_.names if r != cal.poses_.reference]
    if not placed:
        reasons = "; ".join(f"{r}: {why}" for r, why in cal.unreachable_.items())
        raise CliError(f"no radar could be calibrated against {cal.poses_.reference} ({reasons})")
    write_poses(a.output, cal.poses_)
    for r in placed:
        i = cal.poses_.info[r]
        p = cal.poses_.poses[r]
        print(
            f"{r}: x {p.x_m:+.3f} m  y {p.y_m:+.3f} m  theta {p.theta_deg:+.2f} deg  "
            f"(std {i['std_x_m']:.3f}/{i['std_y_m']:.3f} m, {i['std_theta_deg']:.2f} deg; "
            f"{i['trajectory_pairs']} pairs, {i['overlap_s']:.0f} s, RMS {i['rms_m']:.3f} m)"
        )
    for r, why in cal.unreachable_.items():
        print(f"oracle: warning: {r} not calibrated: {why}", file=sys.stderr)
    for line in _mirror_warnings(cal):
        print(f"oracle: warning: {line}", file=sys.stderr)
    print(f"wrote {a.output} (frame of {cal.poses_.reference})")
    return 0


def _mirror_warnings(cal) -> list[str]:
    """One line per radar the calibration found mirrored (``Calibrator.check_mirror``)."""
    return [
        f"{r}'s x axis looks mirrored against the other radars: its tracks with x flipped "
        f"match {flipped} points of theirs, as they are {as_is}; its pose is not to be "
        "trusted: check how the radar reports x (--mirror-x for an HLK-LD2450)"
        for r, (as_is, flipped) in cal.mirrored_.items()
    ]


def _polygon(text: str | None) -> tuple[tuple[float, float], ...] | None:
    """``"x,y x,y x,y ..."`` (m) as vertices; None for None."""
    if text is None:
        return None
    try:
        return tuple(
            (float(x), float(y)) for x, y in (v.split(",") for v in text.replace(";", " ").split())
        )
    except ValueError:
        raise CliError(f"--boundary: expected 'x,y x,y x,y ...' in metres, got {text!r}") from None


def _fusion_settings(pairs: Sequence[str]) -> dict:
    """``KEY=VALUE`` strings as :class:`FusionConfig` settings: ``none`` is None, ``true`` /
    ``false`` booleans, then an int, a float or the text; unknown keys, and the slot and
    rule the benchmark sets itself, are refused."""
    import dataclasses

    from oracle_radar.fusion import FusionConfig

    names = {f.name for f in dataclasses.fields(FusionConfig)} - {"slot_s", "rule"}
    out: dict = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or key not in names:
            raise CliError(
                f"--fusion-set {pair!r}: not KEY=VALUE with KEY a FusionConfig setting "
                f"({', '.join(sorted(names))})"
            )
        low = text.strip().lower()
        if low == "none":
            value = None
        elif low in ("true", "false"):
            value = low == "true"
        else:
            try:
                value = int(text)
            except ValueError:
                try:
                    value = float(text)
                except ValueError:
                    value = text
        out[key] = value
    try:
        FusionConfig(**out)
    except (TypeError, ValueError) as exc:
        raise CliError(f"--fusion-set: {exc}") from None
    return out


def _consistency(a: argparse.Namespace) -> dict | None:
    """The FusionConfig settings of ``--consistency-check`` (None: the defaults)."""
    from oracle_radar.fusion.config import CONSISTENCY_GATE

    return {"consistency_gate": CONSISTENCY_GATE} if a.consistency_check else None


def _waits_line(waits: dict[str, float], max_latency_s: float) -> str | None:
    """The per-radar longest wait of a track set after its slot's end, against the
    budget (what --max-latency has to cover); None without arrival times."""
    if not waits:
        return None
    each = ", ".join(f"{r} {w:.3f} s" for r, w in sorted(waits.items()))
    return (
        f"latest arrival of a track set after its slot's end: {each} "
        f"(a slot is fused {max_latency_s:g} s after its end: --max-latency)"
    )


def _max_latency(a: argparse.Namespace) -> float:
    if not 0 <= a.max_latency < math.inf:
        raise CliError("--max-latency must be a finite number of seconds >= 0")
    return a.max_latency


def _floor(site):
    """A site's floor as the fusion center's boundary (None: no floor given)."""
    if not site.floor:
        return None
    return tuple(tuple(map(tuple, p.tolist())) for p in site.floor)


def cmd_fuse(a: argparse.Namespace) -> int:
    import dataclasses

    from oracle_radar.fusion import FusionConfig, fuse_messages, slots_to_table
    from oracle_radar.io.poses import read_pose_changes, read_poses
    from oracle_radar.io.tables import write_fused
    from oracle_radar.sensor.tracker import count_static, track_messages

    poses = read_poses(a.poses)
    changes = read_pose_changes(a.pose_changes) if a.pose_changes else []
    unknown = sorted({c.radar for c in changes} - set(poses.poses))
    if unknown:
        raise CliError(f"{a.pose_changes}: radar(s) {', '.join(unknown)} not in {a.poses}")
    if a.frame:
        try:
            into = poses.poses[a.frame].inverse()
            poses = poses.relative_to(a.frame)
        except KeyError as exc:
            raise CliError(str(exc.args[0])) from None
        changes = [dataclasses.replace(c, pose=into.compose(c.pose)) for c in changes]
    site = None
    if a.zones_out and not a.site:
        raise CliError("--zones-out needs --site (the zones are in the site file)")
    if a.site:
        from oracle_radar.io.site import read_site

        if a.frame or a.boundary:
            raise CliError("--site gives the frame (the floor plan) and the boundary (its floor)")
        site = read_site(a.site)
        try:
            floor = site.floor_poses(poses)
        except KeyError as exc:
            raise CliError(f"{a.site}: {exc.args[0]}") from None
        if site.anchor is not None:
            radar = site.anchor[0]
            into = site.anchor[1].compose(poses.poses[radar].inverse())
            changes = [dataclasses.replace(c, pose=into.compose(c.pose)) for c in changes]
        poses = floor
    radars = _radars(a.radars)
    tracker = _tracker_config(a)
    tally: dict = {}
    dropped: dict = {}
    msgs = list(
        track_messages(
            count_static(_recording(a, radars), tally),
            tracker,
            keep_static=_keep_static(a),
            dropped_static=dropped,
        )
    )
    _say_skipped(a)
    _note_clouds(tally, a, tracker, dropped)
    names = sorted({m.radar for m in msgs})
    absent = [r for r in radars or [] if r not in names]
    if absent:
        raise CliError(f"{a.recording}: no message of radar(s) {', '.join(absent)}")
    missing = [r for r in names if r not in poses.poses]
    if missing:
        raise CliError(
            f"{a.poses}: no pose for radar(s) {', '.join(missing)} of the recording "
            "(restrict with --radars)"
        )
    if not any(m.has_tracks for m in msgs):
        raise CliError(f"{a.recording}: no track sets to fuse (no message with tracks)")
    unused = sorted(set(poses.poses) - set(names))
    if unused and radars is None:
        print(
            f"oracle: warning: {a.poses}: radar(s) {', '.join(unused)} have no message in "
            f"{a.recording}",
            file=sys.stderr,
        )
    if a.slot is not None and not a.slot > 0:
        raise CliError("--slot must be a positive number of seconds")
    make = FusionConfig.paper if a.association == "paper" else FusionConfig
    try:
        kw = _consistency(a) or {}
        if a.no_shared_area:
            kw["shared_margin_m"] = None
        if a.report_unfed:
            kw["unfed_report_s"] = None
        if a.fixed_gates:
            kw["gate_slot_s"] = None
        cfg = make(
            slot_s=a.slot,
            rule=a.fusion,
            ridge=a.ridge,
            boundary=_polygon(a.boundary) if site is None else _floor(site),
            max_latency_s=_max_latency(a),
            **kw,
        )
    except ValueError as exc:
        raise CliError(f"fusion settings: {exc}") from None
    slots, center = fuse_messages(
        msgs,
        {r: poses.poses[r] for r in names},
        cfg,
        t0=a.t0,
        until=a.until,
        since_rx=a.since_rx,
        pose_changes=[c for c in changes if c.radar in names],
    )
    table = slots_to_table(slots)
    write_fused(a.output, table)
    if a.zones_out:
        from oracle_radar.io.tables import write_zone_counts

        n_rows = write_zone_counts(a.zones_out, site, slots)
        print(f"wrote {n_rows} zone counts ({len(site.zones)} zones) -> {a.zones_out}")
    st = center.stats
    rep = center.repairs
    print(
        f"fused {st.accepted} track sets of {len(names)} radars into {len(slots)} slots of "
        f"{center.T:.4f} s: {len(set(table.ids.tolist()))} central tracks, {len(table)} rows "
        f"-> {a.output}"
    )
    print(
        f"dropped: late {st.late}, future {st.future}, duplicate {st.duplicate}, "
        f"malformed {st.malformed}, bad tracks {st.bad_tracks}, unknown radar "
        f"{st.unknown_radar}; restarts {st.restarts}; silences that ended every track "
        f"{st.gaps}" + (f"; pose changes applied {st.pose_changes}" if changes else "")
    )
    waits = _waits_line(center.waits, cfg.max_latency_s)
    if waits:
        print(waits)
    print(
        f"central tracks: started {st.started}, confirmed {st.confirmed}, merged {st.merged} "
        f"(vetoed {st.merges_vetoed}), deleted {st.deleted - st.merged}; "
        f"leftovers absorbed {st.absorbed} (second people started {st.second_people}); "
        f"duplicate track-slots not reported {st.suppressed}; "
        f"sensor tracks taken off by the consistency check {st.ejected} "
        f"({st.ejected_coasting} coasting, {st.rejoined} joined another)"
        + (f"; track-slots outside the boundary {st.outside}" if cfg.boundary else "")
        + (
            f"; one radar's track-slots outside the shared area {st.outside_shared}"
            if cfg.shared_margin_m is not None
            else ""
        )
        + (
            f"; track-slots unfed for over {cfg.unfed_report_s:g} s {st.unfed}"
            if cfg.unfed_report_s is not None
            else ""
        )
    )
    print(
        f"covariance repairs: PD (Eq. 16) {rep.pd_repairs}, ridge (Eq. 17-18) "
        f"{rep.ridge_repairs} of {rep.checked} checked"
    )
    return 0


def cmd_bench_calibration(a: argparse.Namespace) -> int:
    from oracle_radar.bench.calibration import (
        calibration_scenarios,
        format_calibration,
        format_clock,
        run_calibration_bench,
        summarize_calibration,
    )

    scores = run_calibration_bench(
        calibration_scenarios(
            seeds=range(a.first_seed, a.first_seed + a.seeds), duration_s=a.duration
        ),
        a.workers,
    )
    summary = summarize_calibration(scores)
    print(format_calibration(summary))
    print(format_clock(summary))
    _write_json(a.json, summary)
    return 0


def cmd_bench_fusion(a: argparse.Namespace) -> int:
    from oracle_radar.bench.calibration import calibration_scenarios
    from oracle_radar.bench.fusion import (
        METHODS,
        best_single_check,
        error_mix,
        format_sweep,
        format_tab2,
        run_fusion_bench,
        run_slot_sweep,
        summarize_sweep,
        summarize_tab2,
    )

    scen = calibration_scenarios(seeds=range(a.seeds), duration_s=a.duration)
    report = {}
    if not a.sweep_only:
        scores = run_fusion_bench(scen, a.workers, rules=METHODS)
        for rule in METHODS:
            summary = summarize_tab2(scores, rule)
            print(f"fusion rule: {rule}")
            print(format_tab2(summary))
            report[rule] = {f"{n}p-{k}r-{lab}": v for (n, k, lab), v in summary.items()}
        for lab in ("GT", "SF"):
            wins, runs = best_single_check(scores, label=lab)
            print(
                f"3 people, 3 radars, {lab} poses: fused MOTA above the best single radar of "
                f"the combination in {wins} of {runs} runs"
            )
            report[f"beats_best_single_{lab}"] = [wins, runs]
            mix = error_mix(scores, label=lab)
            print(
                f"3 people, 3 radars, {lab} poses, % of person-frames: "
                + ", ".join(f"{k} {v:.1f}" for k, v in mix.items())
            )
            report[f"error_mix_{lab}"] = mix
    if not a.no_sweep:
        sweep = summarize_sweep(run_slot_sweep(scen, a.workers))
        print("slot length sweep (radars r1, r2, r3, true poses):")
        print(format_sweep(sweep))
        report["sweep"] = {str(k): v for k, v in sweep.items()}
    _write_json(a.json, report)
    return 0


def _int_list(text: str, option: str) -> tuple[int, ...]:
    try:
        return tuple(int(x) for x in text.split(","))
    except ValueError:
        raise CliError(f"{option}: not a comma-separated list of numbers: {text!r}") from None


def cmd_bench_split(a: argparse.Namespace) -> int:
    """`oracle bench accuracy --split NAME`: the held-out campaign on one split."""
    from oracle_radar.bench.protocol import run_split, write_split_report
    from oracle_radar.bench.splits import split_scenarios

    baselines = () if a.no_stonesoup else ("stonesoup", "stonesoup-chernoff")
    if baselines:
        _need_stonesoup()
    try:
        scen = split_scenarios(
            a.split,
            trackers=tuple(a.trackers.split(",")),
            people=_int_list(a.people, "--people"),
            setups=_int_list(a.setups, "--setups"),
            variants=tuple(a.variants.split(",")),
        )
    except ValueError as exc:
        raise CliError(str(exc)) from None
    bad = {s.tracker_kind for s in scen} - {"ours", "plain", "firmware"}
    if not scen or bad:
        raise CliError("--trackers / --people / --setups / --variants select no sequence")
    fusion = {**(_consistency(a) or {}), **_fusion_settings(a.fusion_set)}
    res = run_split(a.split, scen, a.workers, baselines, fusion=fusion or None)
    data = write_split_report(res, a.output, shlex.join(["oracle", *a.argv]))
    print("\n".join(data["targets"]))
    print(f"wrote {Path(a.output) / 'report.md'} and results.json")
    return 0


def _need_stonesoup() -> None:
    try:
        import stonesoup  # noqa: F401
    except ImportError:
        raise CliError(
            "the Stone Soup baseline needs Stone Soup: "
            "pip install '.[bench]' in the oracle-radar folder (or pass --no-stonesoup)"
        ) from None


def cmd_bench_accuracy(a: argparse.Namespace) -> int:
    from oracle_radar.bench.accuracy import paper_dataset, quick_dataset, run_accuracy
    from oracle_radar.bench.report import write_report

    if a.split is not None:
        return cmd_bench_split(a)
    baselines = ("naive",) if a.no_stonesoup else ("naive", "stonesoup")
    if "stonesoup" in baselines:
        try:
            import stonesoup  # noqa: F401
        except ImportError:
            print(
                "error: the Stone Soup baseline needs Stone Soup: "
                "pip install '.[bench]' in the oracle-radar folder (or pass --no-stonesoup)",
                file=sys.stderr,
            )
            return 2
    if a.duration is not None and not a.duration > 0:
        print(f"error: --duration must be > 0 s, not {a.duration:g}", file=sys.stderr)
        return 2
    if a.quick:
        scen = quick_dataset(a.duration or 20.0)
    else:
        scen = paper_dataset(a.sequences, a.duration or 40.0)
    if a.refine_eps is not None:
        import dataclasses

        try:
            scen = [
                dataclasses.replace(
                    s,
                    tracker=dataclasses.replace(s.tracker, refine_eps_m=_refine_eps(a.refine_eps)),
                )
                for s in scen
            ]
        except ValueError as exc:
            print(f"error: --refine-eps: {exc}", file=sys.stderr)
            return 2
    fusion = {**(_consistency(a) or {}), **_fusion_settings(a.fusion_set)}
    res = run_accuracy(scen, a.workers, baselines, fusion=fusion or None)
    data = write_report(res, a.output, shlex.join(["oracle", *a.argv]))
    print("\n".join(data["targets"]))
    print(f"wrote {Path(a.output) / 'report.md'} and results.json, figures beside it")
    return 0


def cmd_bench_tune_baselines(a: argparse.Namespace) -> int:
    from oracle_radar.bench.baselines import tune_baselines

    rows = tune_baselines(a.workers, split=a.split)
    print("| baseline | settings | MOTA % | MOTP m | IDF1 % | runs |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        kw = ", ".join(f"{k}={v:g}" for k, v in r["settings"].items())
        print(
            f"| {r['baseline']} | {kw} | {r['mota']:.1f} | {r['motp_m']:.3f} | "
            f"{r['idf1']:.1f} | {r['runs']} |"
        )
    _write_json(a.json, rows)
    return 0


def cmd_bench_tune_fusion(a: argparse.Namespace) -> int:
    from oracle_radar.bench.fusion import tune_fusion

    try:
        people = tuple(int(n) for n in a.people.split(","))
    except ValueError:
        raise CliError(f"--people: not a comma-separated list of numbers: {a.people!r}") from None
    try:
        rows = tune_fusion(a.workers, a.slot_ratio, people, a.seeds)
    except ValueError as exc:
        raise CliError(f"--slot-ratio / --people / --seeds: {exc}") from None
    print("| fusion center | MOTA % | MOTP m | IDF1 % | reported ids | started | runs |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['variant']} | {r['mota']:.1f} | {r['motp_m']:.3f} | {r['idf1']:.1f} | "
            f"{r['ids']:.1f} | {r['started']:.1f} | {r['runs']} |"
        )
    _write_json(a.json, rows)
    return 0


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
    import dataclasses

    from oracle_radar.bench.speed import (
        HALL_GRID,
        calibration_speed,
        format_fusion_speed,
        format_peer,
        fusion_speed,
        hall_scenario,
        lab_scenario,
        peer_speed,
        plot_speed,
        tracker_speed,
    )
    from oracle_radar.fusion import kernels

    # the compiled kernels load (or, in a fresh environment, compile) once per process,
    # when the first fusion center is made: timed here, never inside a fusion run
    t = time.perf_counter()
    kernels.warm_up()
    warm_s = time.perf_counter() - t
    lab = lab_scenario()
    rows = [fusion_speed(lab, a.repeats)]
    for n_radars, n_people in () if a.quick else HALL_GRID:
        rows.append(fusion_speed(hall_scenario(n_radars, n_people, a.hall_duration), a.repeats))
    trk = tracker_speed(lab, repeats=a.repeats)
    cal = calibration_speed(lab, a.repeats)
    peer = None
    if not a.no_stonesoup:
        peer = peer_speed(lab, data_s=10.0 if a.quick else None, repeats=a.repeats)
    lines = [
        "## Fusion center",
        "",
        format_fusion_speed(rows),
        "",
        f"Compiled kernels ({kernels.__name__}) made ready in {warm_s:.2f} s, once per "
        "process, before any run is timed (compiled on the first run in an environment, "
        "loaded from its disk cache after that).",
        "",
        "## Per-radar tracker and calibration (the lab: 4 radars, 3 people, 40 s)",
        "",
        f"- per-radar tracker (DBSCAN + Kalman + m/n), radar r1: {trk.frames} frames, "
        f"{trk.points} points in {trk.total_s:.3f} s: {trk.frames_per_s:.0f} frames/s "
        f"({trk.frames_per_s / lab.radar.frame_rate_hz:.0f}x the radar's "
        f"{lab.radar.frame_rate_hz:g} Hz)",
        f"- calibration of 4 radars from 40 s of 3-person tracks: {cal:.3f} s "
        f"(median of {a.repeats}; target <= 0.2 s)",
    ]
    if peer is not None:
        lines += ["", "## The same fusion work in Stone Soup", "", format_peer(peer)]
    text = "\n".join(lines)
    print(text)
    if a.output:
        out = Path(a.output)
        out.mkdir(parents=True, exist_ok=True)
        command = shlex.join(["oracle", *a.argv])
        (out / "speed.md").write_text(
            f"# oracle-radar speed\n\nCommand: `{command}`\n\n{text}\n\n![speed](speed.png)\n"
        )
        plot_speed(rows, out / "speed.png")
        from oracle_radar.bench.report import _clean, machine

        data = {
            "command": command,
            "machine": machine(),
            "fusion": [dataclasses.asdict(r) for r in rows],
            "tracker": dataclasses.asdict(trk),
            "calibration_s": cal,
            "stonesoup": dataclasses.asdict(peer) if peer else None,
        }
        (out / "speed.json").write_text(json.dumps(_clean(data), indent=1))
        print(f"wrote {out / 'speed.md'}, speed.json and speed.png", file=sys.stderr)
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


def cmd_demo(a: argparse.Namespace) -> int:
    from oracle_radar.demo import run_demo

    res = run_demo(a.output, seed=a.seed, duration_s=a.duration)
    print(res.table)
    print(f"\nwrote {res.out_dir / 'scene.png'} and {res.out_dir / 'summary.json'}")
    return 0


def cmd_bench_digest(a: argparse.Namespace) -> int:
    from oracle_radar.bench.digest import digest_scenarios, format_digest, run_digest

    d = run_digest(workers=a.workers, duration_s=a.duration)
    print(format_digest(d, len(digest_scenarios(a.duration))))
    if a.json:
        _write_json(a.json, d)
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


def cmd_bench_zones(a: argparse.Namespace) -> int:
    import dataclasses

    from oracle_radar.bench.zones import format_zones, run_zones

    scores = run_zones(a.split, workers=a.workers)
    print(f"{len({s.seed for s in scores})} sequences of the {a.split} split")
    print(format_zones(scores))
    _write_json(a.json, [dataclasses.asdict(s) for s in scores])
    return 0


def cmd_bench_realism(a: argparse.Namespace) -> int:
    import dataclasses

    from oracle_radar.bench.realism import (
        format_by_kind,
        format_table,
        realism_scenarios,
        run_realism,
        summarize,
    )
    from oracle_radar.bench.splits import variant

    base = dataclasses.replace(variant(a.variant), tracker_kind=a.tracker)
    scen = realism_scenarios(seeds=range(a.seeds), duration_s=a.duration, base=base)
    scores = run_realism(scen, workers=a.workers)
    summary = summarize(scores)
    print(format_table(summary))
    print()
    print(format_by_kind(scores))
    _write_json(a.json, summary)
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


# --------------------------------------------------------------------------- parser


def _add_consistency_check(s: argparse.ArgumentParser, help: str) -> None:
    """The ``--consistency-check`` / ``--no-consistency-check`` switch (off by default) of
    the commands that fuse; :func:`_consistency` reads it."""
    s.add_argument(
        "--consistency-check", action=argparse.BooleanOptionalAction, default=False, help=help
    )


def _add_max_latency(s: argparse.ArgumentParser) -> None:
    """``--max-latency S`` (FusionConfig.max_latency_s) of ``oracle fuse`` and ``oracle serve``:
    the one is the other's replay only with the same value."""
    s.add_argument(
        "--max-latency",
        type=float,
        default=0.1,
        metavar="S",
        help="a slot is fused this long after its end on the fusion center's clock (default "
        "0.1); a track set that arrives later is late and not fused. Raise it for radars "
        "whose messages take longer to arrive (Wi-Fi, a loaded machine); every slot comes "
        "out that much later",
    )


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="oracle",
        description="People tracking with self-calibrating networks of mmWave radars.",
    )
    p.add_argument("--version", action="version", version=f"oracle-radar {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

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

    s = sub.add_parser(
        "serve",
        help="the fusion service: radar messages from an MQTT broker, fused tracks back",
        description="Subscribe to oracle/radar/# on the broker, fuse with the fusion center "
        "(slots of --slot s on this machine's clock), publish every slot on oracle/fused, "
        "and optionally record what arrived (with rx) and serve a live web view.",
    )
    s.add_argument("--poses", help="poses file of the radars (or --calibrate)")
    s.add_argument(
        "--calibrate",
        type=float,
        metavar="S",
        help="no poses: calibrate from the first S seconds of messages (again every S s until "
        "a radar is placed), then fuse them and what follows",
    )
    s.add_argument(
        "--keep",
        type=float,
        default=600.0,
        metavar="S",
        help="with --calibrate: keep the last S seconds of messages while waiting for a "
        "calibration (default 600); older ones are let go and not fused",
    )
    s.add_argument("--reference", help="with --calibrate: the reference radar")
    s.add_argument("--radars", help="with --calibrate: only these radars")
    s.add_argument("--poses-out", help="with --calibrate: write the poses found here")
    s.add_argument(
        "--watch-poses",
        type=float,
        metavar="S",
        help="every S seconds, calibrate the last S seconds of messages and warn of a radar "
        "that looks moved from its pose (--poses, or those --calibrate found) twice in a "
        "row; the poses in use stay (unless --adopt-poses)",
    )
    s.add_argument(
        "--adopt-poses",
        metavar="CHANGES.jsonl",
        help="use the pose --watch-poses finds for a moved radar from the next slot on, and "
        "log each change here (oracle fuse --pose-changes replays them)",
    )
    s.add_argument("--slot", required=True, type=float, help="slot length T_c (s)")
    _add_max_latency(s)
    s.add_argument("--broker", default="127.0.0.1:1883", help="MQTT broker host[:port]")
    _add_bus_options(s, session="oracle-serve")
    s.add_argument(
        "--site",
        metavar="SITE.json",
        help="a site file (formats.md): fuse on its floor plan (the poses carried onto it by "
        "its anchor), nobody reported outside its floor, each zone's count and presence on "
        "oracle/SITE/zones/ZONE and in Home Assistant (MQTT discovery)",
    )
    s.add_argument(
        "--max-ahead",
        type=float,
        default=1.0,
        metavar="S",
        help="drop a track set stamped more than S seconds ahead of the service's clock (1.0; "
        "radar nodes keep their clocks on NTP)",
    )
    s.add_argument(
        "--zone-hold",
        type=float,
        default=2.0,
        metavar="S",
        help="with --site: a zone's presence turns off S seconds after its last track (2)",
    )
    s.add_argument("--record", help="write every message received, with rx (.jsonl[.gz])")
    s.add_argument(
        "-o",
        "--output",
        help="fused tracks CSV, written as the slots are fused (flushed each second)",
    )
    s.add_argument("--web", type=int, metavar="PORT", help="serve the live view on PORT (0: any)")
    s.add_argument("--web-host", default="127.0.0.1", help="address of the live view")
    s.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    s.add_argument(
        "--idle-exit", type=float, metavar="S", help="stop S seconds after the last message"
    )
    s.set_defaults(func=cmd_serve)

    s = sub.add_parser(
        "broker-setup",
        help="write a mosquitto setup for a site: an account per radar node, an ACL, TLS",
        description="Write mosquitto.conf, a hashed password file, an ACL that lets each "
        "radar node publish only on its own topic (oracle/radar/NAME) and the fusion service "
        "read them all and publish oracle/fused, and each account's password in "
        "accounts/NAME.password (for --username NAME --password-file on that machine). "
        "Anonymous clients are refused. docs/security.md walks through it.",
    )
    s.add_argument("--radars", required=True, help="comma-separated radar names (one account each)")
    s.add_argument("-o", "--output", required=True, help="folder to write the setup to")
    s.add_argument("--port", type=int, help="the listener's port (8883 with TLS, else 1883)")
    s.add_argument("--bind", default="0.0.0.0", help="the listener's address (default all)")
    s.add_argument("--tls-cert", metavar="CERT.pem", help="the broker's certificate (TLS on)")
    s.add_argument("--tls-key", metavar="KEY.pem", help="the broker's key")
    s.add_argument("--tls-ca", metavar="CA.pem", help="the CA that signs clients' certificates")
    s.add_argument(
        "--require-certificate",
        action="store_true",
        help="clients must also show a certificate signed by --tls-ca",
    )
    s.add_argument(
        "--run-as",
        metavar="USER",
        help="the user mosquitto runs as (started as root it becomes 'mosquitto', which must "
        "read passwd and acl)",
    )
    s.set_defaults(func=cmd_broker_setup)

    s = sub.add_parser(
        "node",
        help="a radar node: publish a radar's track sets on an MQTT broker",
        description="Publish radar messages on oracle/radar/NAME: a recording replayed at "
        "its pace (timestamps moved to now), a TI or HLK-LD2450 capture replayed likewise, or "
        "a TI radar's data port or an HLK-LD2450's UART read live. Points are tracked first "
        "(oracle's per-radar tracker).",
    )
    s.add_argument("--broker", default="127.0.0.1:1883", help="MQTT broker host[:port]")
    _add_bus_options(s)
    s.add_argument("--replay", metavar="RECORDING", help="replay a recording in real time")
    s.add_argument("--radars", help="with --replay: only these radars")
    s.add_argument("--ti-capture", metavar="BIN", help="replay a TI data-port capture")
    s.add_argument("--ti-serial", metavar="DEVICE", help="read a TI radar's data port")
    s.add_argument(
        "--ti-cli",
        metavar="DEVICE",
        help="with --ti-serial: the TI radar's CLI port; the node sends it --cfg (and "
        "sensorStop when it ends) before reading the data port",
    )
    s.add_argument("--cli-baud", type=int, default=115200, help="CLI port baud rate")
    s.add_argument(
        "--save-bytes",
        metavar="FILE",
        help="with a serial source: also write every byte read to FILE (a capture for "
        "oracle import-ti / import-ld2450)",
    )
    s.add_argument("--ld2450-capture", metavar="BIN", help="replay an HLK-LD2450 UART capture")
    s.add_argument("--ld2450-serial", metavar="DEVICE", help="read an HLK-LD2450's UART")
    s.add_argument(
        "--baud", type=int, help="serial baud rate (default: TI 921600, HLK-LD2450 256000)"
    )
    s.add_argument(
        "--reopen",
        type=float,
        metavar="S",
        help="a serial device that goes away (unplugged, the radar rebooting) is waited for up "
        "to S seconds and read again when it is back (a TI radar configured again with "
        "--ti-cli); default: the node ends",
    )
    s.add_argument(
        "--eof-idle",
        type=float,
        metavar="S",
        help="with a serial source: stop once bytes have come and then none for S seconds",
    )
    _add_mirror_option(s)
    _add_ti_options(s, radar_required=False)
    _add_tracker_options(s)
    s.set_defaults(func=cmd_node)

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

    s = sub.add_parser("calibrate", help="self-calibrate radar poses from people's trajectories")
    s.add_argument("recording", help="recording with tracks or points (.jsonl[.gz])")
    s.add_argument(
        "--strict",
        action="store_true",
        help="stop at the first bad line of the recording (default: skip it, named in a warning)",
    )
    s.add_argument("-o", "--output", required=True, help="poses file to write")
    s.add_argument("--reference", help="reference radar (default: the first in the recording)")
    s.add_argument("--radars", help="comma-separated radars to calibrate (default: all)")
    s.add_argument(
        "--method",
        choices=("consensus", "paper"),
        default="consensus",
        help="trajectory association: consensus (default) or the paper's",
    )
    s.add_argument(
        "--no-masking",
        action="store_true",
        help="with --method paper: skip masking (the paper's 'old', mmSCALE)",
    )
    s.add_argument(
        "--estimate-clock",
        action="store_true",
        help="estimate each radar's clock offset and apply it (reported always)",
    )
    s.add_argument(
        "--slot",
        type=float,
        help="time-alignment tolerance T_c in s (default: the radars' median frame period)",
    )
    s.add_argument(
        "--no-mirror-check",
        action="store_true",
        help="skip the check for radars whose x axis is mirrored (it calibrates every radar "
        "a second time with x flipped)",
    )
    _add_tracker_options(s)
    s.set_defaults(func=cmd_calibrate)

    s = sub.add_parser("fuse", help="fuse the radars' tracks into central tracks")
    s.add_argument("recording", help="recording with tracks or points (.jsonl[.gz])")
    s.add_argument(
        "--strict",
        action="store_true",
        help="stop at the first bad line of the recording (default: skip it, named in a warning)",
    )
    s.add_argument("--poses", required=True, help="poses file (true or from oracle calibrate)")
    s.add_argument("-o", "--output", required=True, help="fused tracks CSV to write")
    s.add_argument("--radars", help="comma-separated radars to fuse (default: all)")
    s.add_argument(
        "--t0",
        type=float,
        metavar="S",
        help="origin of the slot grid, tau_0 (default: one slot before the first timestamp; "
        "give the one oracle serve printed to reproduce its output from its recording)",
    )
    s.add_argument(
        "--until",
        type=float,
        metavar="S",
        help="after the last message, process the slots due by this fusion-center clock "
        "(as oracle serve does until it stops; it prints its own)",
    )
    s.add_argument(
        "--pose-changes",
        metavar="CHANGES.jsonl",
        help="radars' poses changed from a slot on, as oracle serve --adopt-poses logged "
        "them (in the frame of --poses)",
    )
    s.add_argument(
        "--since-rx",
        type=float,
        metavar="S",
        help="leave out the messages that arrived before this fusion-center clock (those "
        "oracle serve --calibrate let go while it waited; it prints the value)",
    )
    s.add_argument(
        "--slot", type=float, help="slot length T_c in s (default: the radars' median frame period)"
    )
    _add_max_latency(s)
    s.add_argument(
        "--fusion",
        choices=("decorrelation", "ci"),
        default="decorrelation",
        help="fusion rule: information decorrelation (default) or covariance intersection",
    )
    s.add_argument(
        "--association",
        choices=("gnn", "paper"),
        default="gnn",
        help="sensor-to-center association: association filters and a global nearest "
        "neighbour every slot (default), or the paper's (previous pairs kept, decorrelated "
        "costs, A_th = 18, duplicates merged)",
    )
    s.add_argument(
        "--ridge",
        choices=("correlation", "raw"),
        default="correlation",
        help="condition-number regularisation on the correlation matrix (default) "
        "or on the raw covariance (the paper's Eq. 17-18)",
    )
    s.add_argument(
        "--frame",
        help="express the output in this radar's frame (default: the frame of the poses file)",
    )
    s.add_argument(
        "--boundary",
        metavar="'X,Y X,Y X,Y ...'",
        help="report only central tracks inside this polygon (m, in the output frame), e.g. "
        "the room's walls: drops the ghosts that wall reflections make behind them",
    )
    s.add_argument(
        "--site",
        metavar="SITE.json",
        help="a site file (formats.md): fused tracks in floor-plan coordinates (the poses "
        "carried onto the plan by its anchor), nobody reported outside its floor",
    )
    s.add_argument(
        "--zones-out",
        metavar="ZONES.csv",
        help="with --site: the count of every zone in every slot (t,zone,count)",
    )
    _add_consistency_check(
        s,
        "take a radar's track off its central track when another radar's track on it "
        "disagrees for several slots (the one further from the prediction; it may start a "
        "track of its own): for radars whose trackers blur two people into one track. "
        "Default: off (FusionConfig.consistency_gate)",
    )
    s.add_argument(
        "--no-shared-area",
        action="store_true",
        help="also report tracks only one radar has ever fed far outside the area where "
        "two or more radars fed one track (by default they are not reported: "
        "FusionConfig.shared_margin_m)",
    )
    s.add_argument(
        "--report-unfed",
        action="store_true",
        help="also report central tracks no radar has fed for over 0.3 s (their bare "
        "predictions; by default they are kept but not reported: FusionConfig.unfed_report_s)",
    )
    s.add_argument(
        "--fixed-gates",
        action="store_true",
        help="keep A_th and the absorb gate at every slot length (by default they shrink in "
        "slots longer than 0.1 s: FusionConfig.gate_slot_s)",
    )
    _add_tracker_options(s)
    s.set_defaults(func=cmd_fuse)

    s = sub.add_parser("demo", help="simulate the lab and run the pipeline (a few seconds)")
    s.add_argument("-o", "--output", default="oracle-demo", help="output folder (oracle-demo)")
    s.add_argument("--seed", type=int, default=7)
    s.add_argument("--duration", type=float, default=40.0)
    s.set_defaults(func=cmd_demo)

    b = sub.add_parser("bench", help="benchmarks").add_subparsers(
        dest="bench", required=True, metavar="BENCH"
    )
    s = b.add_parser(
        "watch", help="the live service's pose watch on the simulator: false alarms, a moved radar"
    )
    s.add_argument("--seeds", type=int, default=1, help="seeds per setup x walk x people")
    s.add_argument("--turn", type=float, default=10.0, metavar="DEG", help="r3's turn")
    s.add_argument("--shift", type=float, default=0.2, metavar="M", help="r3's shift")
    s.add_argument("--workers", type=int, default=2)
    s.add_argument("--json", help="also write every sequence's result as JSON to this file")
    s.set_defaults(func=cmd_bench_watch)
    s = b.add_parser(
        "mirror",
        help="self-calibration's check for a radar whose x axis is mirrored, on the simulator",
    )
    s.add_argument("--seeds", type=int, default=1, help="seeds per setup x walk x people")
    s.add_argument("--workers", type=int, default=2)
    s.add_argument("--json", help="also write every calibration's result as JSON to this file")
    s.set_defaults(func=cmd_bench_mirror)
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
    s = b.add_parser(
        "digest",
        help="fingerprints (SHA-256) of the fusion center's outputs under many settings: "
        "a change that prints the same lines computed the same thing bit for bit",
    )
    s.add_argument("--duration", type=float, default=20.0, help="seconds per sequence (20)")
    s.add_argument("--workers", type=int, default=2)
    s.add_argument("--json", help="also write the digests as JSON to this file")
    s.set_defaults(func=cmd_bench_digest)
    s = b.add_parser(
        "view", help="the live view left open in headless Chromium: keeping up, memory"
    )
    s.add_argument("--minutes", type=float, default=10.0, help="how long (10)")
    s.add_argument("--rate", type=float, default=15.0, help="slots per second (15)")
    s.add_argument("--every", type=float, default=60.0, metavar="S", help="probe every S s")
    s.set_defaults(func=cmd_bench_view)
    s = b.add_parser(
        "soak", help="the live service's memory over hours of simulated messages (RSS)"
    )
    s.add_argument("--hours", type=float, default=2.0, help="simulated hours (2)")
    s.add_argument("--every", type=float, default=10.0, metavar="MIN", help="read RSS every MIN")
    s.set_defaults(func=cmd_bench_soak)
    s = b.add_parser(
        "zones",
        help="zone counts and presence against the truth (3 people, radars r1-r3 "
        "self-calibrated, on the floor plan by r1's place)",
    )
    s.add_argument("--split", choices=("tune", "validate", "test"), default="test")
    s.add_argument("--workers", type=int, default=2)
    s.add_argument("--json", help="also write every zone's scores as JSON to this file")
    s.set_defaults(func=cmd_bench_zones)
    s = b.add_parser("realism", help="per-radar tracker on the simulator vs the paper's 1R column")
    s.add_argument("--seeds", type=int, default=1, help="seeds per setup x trajectory x people")
    s.add_argument("--duration", type=float, default=40.0)
    s.add_argument(
        "--variant",
        choices=("classic", "real", "ghosts"),
        default="classic",
        help="the simulator's variant (oracle_radar.bench.splits.VARIANTS; default classic: the "
        "model the earlier defaults were chosen on; real: the evaluation protocol's)",
    )
    s.add_argument(
        "--tracker",
        choices=("ours", "plain", "firmware"),
        default="ours",
        help="the per-radar tracker (plain: CV Kalman, GNN, 3-of-5; firmware: TI-like tracks)",
    )
    s.add_argument("--workers", type=int, default=2)
    s.add_argument("--json", help="also write the summary as JSON to this file")
    s.set_defaults(func=cmd_bench_realism)
    s = b.add_parser("calibration", help="the paper's Tab. 1 on the simulator (old/new/ours)")
    s.add_argument("--seeds", type=int, default=1, help="seeds per setup x trajectory x people")
    s.add_argument(
        "--first-seed", type=int, default=0, help="repetition index of the first seed (default 0)"
    )
    s.add_argument("--duration", type=float, default=40.0)
    s.add_argument("--workers", type=int, default=2)
    s.add_argument("--json", help="also write the summary as JSON to this file")
    s.set_defaults(func=cmd_bench_calibration)
    s = b.add_parser("fusion", help="the paper's Tab. 2 / Fig. 8 and Fig. 10 on the simulator")
    s.add_argument("--seeds", type=int, default=1, help="seeds per setup x trajectory x people")
    s.add_argument("--duration", type=float, default=40.0)
    s.add_argument("--workers", type=int, default=2)
    s.add_argument("--no-sweep", action="store_true", help="skip the T_c / T_s sweep")
    s.add_argument("--sweep-only", action="store_true", help="only the T_c / T_s sweep")
    s.add_argument("--json", help="also write the results as JSON to this file")
    s.set_defaults(func=cmd_bench_fusion)
    s = b.add_parser(
        "accuracy",
        help="the paper's campaign (Tab. 1, 2, Fig. 8, 10, 11) and peer baselines: a report",
    )
    s.add_argument("-o", "--output", default="oracle-report", help="report folder (oracle-report)")
    s.add_argument(
        "--split",
        choices=("tune", "validate", "test"),
        help="the held-out campaign on one split of the evaluation protocol (docs/methodology.md): "
        "four layouts, six walks, 1-3 people, the simulator's real and ghost-heavy variants, "
        "each per-radar tracker; every headline figure comes from --split test. Without it: "
        "the paper's campaign on the simulated lab",
    )
    s.add_argument(
        "--trackers",
        default="ours,plain,firmware",
        help="with --split: the per-radar trackers (ours, plain, firmware; default all)",
    )
    s.add_argument("--people", default="1,2,3", help="with --split: numbers of people")
    s.add_argument("--setups", default="1,2,3,4", help="with --split: radar layouts")
    s.add_argument("--variants", default="real,ghosts", help="with --split: simulator variants")
    s.add_argument("--quick", action="store_true", help="two 20 s sequences (about a minute)")
    s.add_argument("--sequences", type=int, default=55, help="sequences (default: the paper's 55)")
    s.add_argument("--duration", type=float, help="seconds per sequence (40; with --quick 20)")
    s.add_argument("--workers", type=int, default=2)
    s.add_argument(
        "--no-stonesoup", action="store_true", help="skip the Stone Soup baseline (an extra)"
    )
    s.add_argument(
        "--refine-eps",
        type=float,
        metavar="M",
        help="the simulated radars' tracker clusters again with this radius every cluster "
        "wider than one person (TrackerConfig.refine_eps_m; default 0.25; 0: off)",
    )
    _add_consistency_check(
        s,
        "fuse with the check that takes a sensor track off a central track another "
        "radar disagrees with (as oracle fuse --consistency-check; default: off; the "
        "paper's association never has it)",
    )
    s.add_argument(
        "--fusion-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a FusionConfig setting for our association's methods (repeatable; none for "
        "None), e.g. --fusion-set gate=50 --fusion-set gate_slot_s=none: a study of a "
        "setting on the whole campaign (the paper's association keeps its own)",
    )
    s.set_defaults(func=cmd_bench_accuracy)
    for name, func, text in (
        (
            "tune-baselines",
            cmd_bench_tune_baselines,
            "choose the baselines' settings on tuning sequences (not the benchmark's)",
        ),
        (
            "tune-fusion",
            cmd_bench_tune_fusion,
            "the fusion center's association variants on the baselines' tuning sequences",
        ),
    ):
        s = b.add_parser(name, help=text)
        s.add_argument("--workers", type=int, default=2)
        s.add_argument("--json", help="also write the table as JSON to this file")
        if name == "tune-baselines":
            s.add_argument(
                "--split",
                choices=("tune", "validate"),
                help="the protocol's split to tune on (3 people, the real variant, setups 1 "
                "and 2); default: the older tuning sequences of the simulator's classic model",
            )
        if name == "tune-fusion":
            s.add_argument(
                "--slot-ratio",
                type=float,
                default=1.0,
                help="slot length T_c in radar frame periods (default 1)",
            )
            s.add_argument(
                "--people",
                default="3",
                help="numbers of people, comma-separated: 12 sequences each (default 3)",
            )
            s.add_argument(
                "--seeds",
                type=int,
                default=1,
                help="seeds of each: 5000+, 6000+, ... (default 1; the benchmark's are 0-1999)",
            )
        s.set_defaults(func=func)
    s = b.add_parser("realdata", help="fuse a real recording (no truth): track counts, picture")
    s.add_argument("recording")
    s.add_argument("--poses", required=True, help="poses of the recording's radars")
    s.add_argument("--picture", help="write a PNG of per-radar and fused tracks")
    _add_tracker_options(s)
    s.set_defaults(func=cmd_bench_realdata)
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
        help="only the lab (4 radars, 3 people); Stone Soup on its first 10 s",
    )
    s.add_argument("--no-stonesoup", action="store_true", help="skip the Stone Soup comparison")
    s.add_argument("-o", "--output", help="also write speed.md, speed.json, speed.png here")
    s.set_defaults(func=cmd_bench_speed)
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
    return p


def reference_markdown(width: int = 100) -> str:
    """The CLI reference of the README: every command's ``--help``, at a fixed width."""
    import os

    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(width)
    try:
        parser = build_parser()
        parts = [("oracle", parser)]
        stack = [("oracle", parser)]
        while stack:
            prefix, p = stack.pop(0)
            for action in p._actions:
                if isinstance(action, argparse._SubParsersAction):
                    for name, sp in action.choices.items():
                        parts.append((f"{prefix} {name}", sp))
                        stack.append((f"{prefix} {name}", sp))
        out = []
        for name, p in parts:
            out.append(f"### `{name}`\n\n```\n{p.format_help().rstrip()}\n```\n")
        return "\n".join(out)
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    a = parser.parse_args(argv)
    a.argv = argv
    try:
        return int(a.func(a) or 0)
    except (FormatError, CliError) as exc:
        print(f"oracle: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
