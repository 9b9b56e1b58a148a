"""``oracle serve``, ``node``, ``broker-setup``: the live deployment's commands."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from oracle_radar.cli.common import (
    CliError,
    _add_max_latency,
    _add_mirror_option,
    _add_ti_options,
    _add_tracker_options,
    _floor,
    _keep_static,
    _live,
    _max_latency,
    _radars,
    _ti_settings,
    _tracker_config,
)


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
    from oracle_radar.service.broker import FUSION_ACCOUNT, VIEWER_ACCOUNT, write_broker_setup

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
    if a.bridge:
        from oracle_radar.service.broker import BRIDGE_ACCOUNT, bridge_lines
        from oracle_radar.service.bus import BusError, read_password

        try:
            password = read_password(a.bridge_password_file) if a.bridge_password_file else None
            lines = bridge_lines(
                a.bridge_name or out.resolve().name, a.bridge,
                username=BRIDGE_ACCOUNT if password is not None else None,
                password=password, tls_ca=a.tls_ca if a.tls_cert else None,
            )  # fmt: skip
        except (ValueError, OSError, BusError) as exc:
            raise CliError(f"--bridge: {exc}") from None
        with open(out / "mosquitto.conf", "a") as fh:
            fh.write("\n".join(lines) + "\n")
        if password is not None:  # (the central broker's password is in it now)
            os.chmod(out / "mosquitto.conf", 0o600)
        print(f"bridged to {a.bridge}: radars both ways, the areas' slots out")
    tls = " --tls-ca CA.pem" if a.tls_cert else ""
    print(f"wrote {out / 'mosquitto.conf'}, passwd, acl and {len(files)} accounts")
    print(f"run the broker: mosquitto -c {out / 'mosquitto.conf'}")
    print(
        f"the service (and oracle serve --area, oracle map): oracle serve ... --username "
        f"{FUSION_ACCOUNT} --password-file {files[FUSION_ACCOUNT]}{tls}"
    )
    print(
        f"Home Assistant's MQTT integration: user {VIEWER_ACCOUNT}, the password in "
        f"{files[VIEWER_ACCOUNT]}"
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
    from oracle_radar.io.poses import PoseSet, read_poses
    from oracle_radar.service.fusion import TICK_S
    from oracle_radar.service.serve import Serve, ServeSettings

    if (a.poses is None) == (a.calibrate is None):
        raise CliError("give --poses POSES.json, or --calibrate SECONDS to calibrate live")
    if not a.slot > 0:
        raise CliError("--slot must be a positive number of seconds")
    if not a.max_ahead > 0:
        raise CliError("--max-ahead must be a positive number of seconds")
    if a.watch_poses is not None and not a.watch_poses > 0:
        raise CliError("--watch-poses must be a positive number of seconds")
    if a.adopt_poses and a.watch_poses is None:
        raise CliError("--adopt-poses needs --watch-poses SECONDS (what finds the new pose)")
    poses = read_poses(a.poses) if a.poses else None
    site = zones = area = None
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
        if a.area:
            try:
                area = site.area(a.area)
            except KeyError as exc:
                raise CliError(f"{a.site}: {exc.args[0]}") from None
            zones = None  # the building map publishes the zones
            if poses is not None:
                missing = [r for r in area.radars if r not in poses.poses]
                if missing:
                    raise CliError(
                        f"{a.poses}: no pose for radar(s) {', '.join(missing)} of area {area.name}"
                    )
                mine = {r: poses.poses[r] for r in area.radars}
                poses = PoseSet(mine, reference=poses.reference, info=poses.info, meta=poses.meta)
            else:
                a.radars = ",".join(area.radars)
    elif a.area:
        raise CliError("--area needs --site (the areas are in the site file)")
    for option, path in (
        ("-o", a.output),
        ("--record", a.record),
        ("--adopt-poses", a.adopt_poses),
    ):
        if path and not Path(path).parent.is_dir():
            raise CliError(f"{option} {path}: the folder {Path(path).parent} does not exist")
    cfg = FusionConfig(
        slot_s=a.slot,
        max_latency_s=_max_latency(a),
        boundary=None if site is None else _floor(site),
        max_ahead_s=a.max_ahead,
    )
    host, port = bus.parse_address(a.broker)
    try:
        client = bus.MqttBus(
            host, port, auth=_bus_auth(a, bus), session=a.session, transport=a.transport,
            will=None if site is None or area else (zones_mod.status_topic(site.name), b"offline"),
        )  # fmt: skip
    except bus.BusError as exc:
        raise CliError(str(exc)) from None
    served: list[Serve] = []  # (the view may be asked before the service exists)
    view = None
    if a.web is not None:
        from oracle_radar.service.web import LiveView

        try:
            view = LiveView(
                a.web_host,
                a.web,
                lambda: served[0].service.stats.as_dict() if served else {},
                lambda: served[0].known_poses() if served else {},
                lambda: served[0].service.radar_status.as_dict(time.time()) if served else {},
                site=(lambda: {}) if site is None else (lambda: zones_mod.site_json(site)),
                zones=(lambda: {}) if zones is None else zones.as_dict,
            )
        except OSError as exc:
            client.close()
            raise CliError(f"--web {a.web}: cannot serve on {a.web_host}:{a.web}: {exc}") from None
        print(f"live view on http://{a.web_host}:{view.port}/", flush=True)
    settings = ServeSettings(
        record=a.record,
        output=a.output,
        poses_out=a.poses_out,
        pose_log=a.adopt_poses,
        watch_s=a.watch_poses,
        calibrate_s=a.calibrate,
        reference=a.reference,
        radars=_radars(a.radars),
        keep_s=a.keep,
    )
    try:
        serve = Serve(client, cfg, poses, settings, site=site, zones=zones, area=area)
    except ValueError as exc:  # (settings the calibration refuses)
        client.close()
        if view is not None:
            view.close()
        if poses is not None:
            raise
        raise CliError(f"--calibrate: {exc}") from None
    served.append(serve)
    serve.attach_view(view)
    serve.start()
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    print(f"{serve.what} from {host}:{port}, slots of {a.slot:g} s", flush=True)
    serve.run(
        tick_s=TICK_S,
        duration_s=a.duration,
        idle_exit_s=a.idle_exit,
        stop=lambda: bool(stop),
    )
    serve.close()
    serve.summary(slot_s=a.slot, max_latency_s=a.max_latency, poses_file=a.poses or a.poses_out)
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


def add_serve(sub) -> None:
    """``oracle serve``."""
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
        "--area",
        metavar="NAME",
        help="with a site that lists areas: fuse this area's radars alone and publish its "
        "slots (with covariances) on oracle/SITE/areas/NAME/fused for the building map "
        "(oracle map), which publishes the zones",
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


def cmd_map(a: argparse.Namespace) -> int:
    import signal

    bus = _live()
    from oracle_radar.io.site import read_site
    from oracle_radar.service import zones as zm
    from oracle_radar.service.building import MapService, area_topic, tracks_topic
    from oracle_radar.service.fusion import slot_json

    site = read_site(a.site)
    if not site.areas:
        raise CliError(f"{a.site}: lists no areas (oracle serve --site fuses a site of one area)")
    if not a.slot > 0:
        raise CliError("--slot must be a positive number of seconds")
    zones = zm.ZoneWatch(site, hold_s=a.zone_hold)
    host, port = bus.parse_address(a.broker)
    try:
        client = bus.MqttBus(
            host, port, auth=_bus_auth(a, bus), session=a.session, transport=a.transport,
            will=(zm.status_topic(site.name), b"offline"),
        )  # fmt: skip
    except bus.BusError as exc:
        raise CliError(str(exc)) from None

    def on_slot(slot) -> None:
        client.publish(tracks_topic(site.name), slot_json(slot))
        for zone in zones.update(slot.t, slot.ids, slot.states[:, :2]):
            client.publish(zm.zone_topic(site.name, zone), zones.payload(zone, slot.t), retain=True)

    svc = MapService(site, a.slot, max_latency_s=_max_latency(a), on_slot=on_slot)
    for topic, body in zm.discovery_messages(site):
        client.publish(topic, body, retain=True)
    for zone in site.zones:
        body = zones.payload(zone, time.time())
        client.publish(zm.zone_topic(site.name, zone), body, retain=True)
    client.publish(zm.status_topic(site.name), b"online", retain=True)
    for name in site.areas:
        client.subscribe(area_topic(site.name, name), lambda topic, p: svc.receive(p, topic))
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    print(
        f"building map of {site.name}: areas {', '.join(site.areas)}, slots of {a.slot:g} s "
        f"-> {tracks_topic(site.name)}",
        flush=True,
    )
    start = time.time()
    while not stop:
        time.sleep(min(a.slot / 2, 0.05))
        svc.tick()
        now = time.time()
        if a.duration is not None and now - start >= a.duration:
            break
        if a.idle_exit is not None and svc.last_rx is not None and now - svc.last_rx >= a.idle_exit:
            break
    client.publish(zm.status_topic(site.name), b"offline", retain=True)
    client.close()
    st, ms = svc.stats, svc.map.stats
    print(
        f"received {st.received} area slots, accepted {st.accepted}; late {st.late}, "
        f"malformed {st.malformed}, unknown area {st.unknown_area}; {st.slots} building slots "
        f"({st.waited} stepped without an area that had spoken lately): "
        f"hand-overs {ms.handovers}, across gaps {ms.gap_links}, ids started {ms.started}, "
        f"merged {ms.merged}, split {ms.split}"
    )
    return 0


def add_map(sub) -> None:
    """``oracle map``."""
    s = sub.add_parser(
        "map",
        help="the building map: join the areas' fused tracks (oracle serve --area) into one "
        "id per person",
        description="Subscribe to oracle/SITE/areas/AREA/fused of every area of the site, "
        "keep one id per person across the areas (hand-over where they meet), publish the "
        "building's tracks on oracle/SITE/tracks and the site's zones (and their Home "
        "Assistant discovery) as oracle serve --site does for one area.",
    )
    s.add_argument("--site", required=True, metavar="SITE.json", help="a site file with areas")
    s.add_argument("--slot", required=True, type=float, help="the areas' slot length T_c (s)")
    s.add_argument(
        "--max-latency",
        type=float,
        default=0.2,
        metavar="S",
        help="step a slot S seconds after its first area's slot arrived, even if an area "
        "has not sent it (0.2); one every area that spoke lately has sent goes at once",
    )
    s.add_argument("--broker", default="127.0.0.1:1883", help="MQTT broker host[:port]")
    _add_bus_options(s, session="oracle-map")
    s.add_argument(
        "--zone-hold",
        type=float,
        default=2.0,
        metavar="S",
        help="a zone's presence turns off S seconds after its last track (2)",
    )
    s.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    s.add_argument(
        "--idle-exit", type=float, metavar="S", help="stop S seconds after the last area slot"
    )
    s.set_defaults(func=cmd_map)


def add_broker_setup(sub) -> None:
    """``oracle broker-setup``."""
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
    s.add_argument(
        "--bridge",
        metavar="HOST:PORT",
        help="this is an area's broker: bridge it to the site's central broker at HOST:PORT "
        "(every radar's messages both ways, the areas' slots out), as the central broker's "
        "'bridge' account with --bridge-password-file",
    )
    s.add_argument("--bridge-name", help="the bridge's connection name (default: the folder's)")
    s.add_argument(
        "--bridge-password-file",
        metavar="FILE",
        help="the central broker's bridge account's password (its accounts/bridge.password)",
    )
    s.set_defaults(func=cmd_broker_setup)


def add_node(sub) -> None:
    """``oracle node``."""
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
