"""``oracle calibrate``, ``fuse``, ``demo``: the offline pipeline."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

from oracle_radar.cli.common import (
    CliError,
    _add_consistency_check,
    _add_max_latency,
    _add_tracker_options,
    _consistency,
    _floor,
    _keep_static,
    _max_latency,
    _note_clouds,
    _radars,
    _recording,
    _say_skipped,
    _tracker_config,
)


def cmd_calibrate(a: argparse.Namespace) -> int:
    from oracle_radar.calibration import CalibrationConfig, CalibrationError, Calibrator
    from oracle_radar.calibration.calibrator import mirror_warnings
    from oracle_radar.io.poses import write_poses
    from oracle_radar.sensor.static import count_static

    cfg = CalibrationConfig(
        method=a.method, masking=not a.no_masking, estimate_clock=a.estimate_clock, slot_s=a.slot
    )
    if a.no_lookalike_check:
        cfg = replace(cfg, max_lookalike=None)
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
    for line in mirror_warnings(cal):
        print(f"oracle: warning: {line}", file=sys.stderr)
    print(f"wrote {a.output} (frame of {cal.poses_.reference})")
    return 0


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


def cmd_fuse(a: argparse.Namespace) -> int:
    import dataclasses

    from oracle_radar.fusion import FusionConfig, fuse_messages, slots_to_table
    from oracle_radar.fusion.offline import lateness_line
    from oracle_radar.io.poses import PoseSet, read_pose_changes, read_poses
    from oracle_radar.io.tables import write_fused
    from oracle_radar.sensor.static import count_static
    from oracle_radar.sensor.tracker import track_messages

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
    site = area = None
    if a.zones_out and not a.site:
        raise CliError("--zones-out needs --site (the zones are in the site file)")
    if a.area and not a.site:
        raise CliError("--area needs --site (the areas are in the site file)")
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
        if a.area:
            try:
                area = site.area(a.area)
            except KeyError as exc:
                raise CliError(f"{a.site}: {exc.args[0]}") from None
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
    if area is not None:  # this area's radars alone, as its own fusion process fuses them
        msgs = [m for m in msgs if m.radar in area.radars]
        poses = PoseSet(
            {r: p for r, p in poses.poses.items() if r in area.radars},
            reference=poses.reference,
            info=poses.info,
            meta=poses.meta,
        )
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
        if a.stitch is not None:
            kw["stitch_s"] = None if a.stitch == 0 else a.stitch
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
    if site is not None and site.areas and area is None:
        return _fuse_building(a, site, msgs, poses, names, cfg)
    if area is not None:  # as the area's own process fuses it
        from oracle_radar.fusion.building import area_config

        cfg = area_config(cfg, len(site.areas))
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
    waits = lateness_line(center.waits, cfg.max_latency_s)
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
        + (f"; wall images not reported {st.mirrored}" if cfg.mirror_s is not None else "")
        + (f"; bounces not reported {st.bounces}" if cfg.bounce_s is not None else "")
        + (
            f"; one radar's newcomers held back {st.newcomers}"
            if cfg.newcomer_s is not None
            else ""
        )
        + (
            f"; new tracks reported under an ended track's id {st.stitched}"
            if cfg.stitch_s is not None
            else ""
        )
    )
    print(
        f"covariance repairs: PD (Eq. 16) {rep.pd_repairs}, ridge (Eq. 17-18) "
        f"{rep.ridge_repairs} of {rep.checked} checked"
    )
    return 0


def cmd_demo(a: argparse.Namespace) -> int:
    from oracle_radar.demo import run_demo

    res = run_demo(a.output, seed=a.seed, duration_s=a.duration, kernels_as=a.kernels)
    print(res.table)
    print(f"\nwrote {res.out_dir / 'scene.png'} and {res.out_dir / 'summary.json'}")
    if a.kernels == "auto" and res.summary["kernels"] == "python":
        print(
            "(the first run in this environment: the kernels ran as Python while they compile "
            "in the background, for the next runs)"
        )
    return 0


def add_calibrate(sub) -> None:
    """``oracle calibrate``."""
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
    s.add_argument(
        "--no-lookalike-check",
        action="store_true",
        help="place a radar even where the pose shifted by one person's spacing explains "
        "the walk nearly as well (people walking in file or abreast; by default such a "
        "pose places a radar only where another radar confirms it, or where the other "
        "radar sees nobody where the shifted pose puts people, and a pose that its shift "
        "explains with fewer such misses is refused)",
    )
    _add_tracker_options(s)
    s.set_defaults(func=cmd_calibrate)


def add_fuse(sub) -> None:
    """``oracle fuse``."""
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
    s.add_argument(
        "--area",
        metavar="NAME",
        help="with a site that lists areas: fuse this area's radars alone, as its own fusion "
        "process does (without --area such a site is fused area by area and joined by the "
        "building map: one id per person across the areas)",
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
        "--stitch",
        type=float,
        metavar="S",
        help="report a new track under the id of one ended at most S seconds before where "
        "that person could have walked to (default 5; 0: every track under its own id; "
        "FusionConfig.stitch_s). An area of a site reports its own ids; the building map "
        "joins them",
    )
    s.add_argument(
        "--fixed-gates",
        action="store_true",
        help="keep A_th and the absorb gate at every slot length (by default they shrink in "
        "slots longer than 0.1 s: FusionConfig.gate_slot_s)",
    )
    _add_tracker_options(s)
    s.set_defaults(func=cmd_fuse)


def add_demo(sub) -> None:
    """``oracle demo``."""
    s = sub.add_parser("demo", help="simulate the lab and run the pipeline (a few seconds)")
    s.add_argument("-o", "--output", default="oracle-demo", help="output folder (oracle-demo)")
    s.add_argument("--seed", type=int, default=7)
    s.add_argument("--duration", type=float, default=40.0)
    s.add_argument(
        "--kernels",
        choices=("auto", "compiled", "python"),
        default="auto",
        help="auto (default): the compiled kernels where they are in the disk cache, else "
        "their Python while they compile in the background for the next runs; compiled: "
        "wait for them; python: always their Python",
    )
    s.set_defaults(func=cmd_demo)


def _fuse_building(a, site, msgs, poses, names, cfg) -> int:
    """``oracle fuse --site`` of a site with areas: each area fused from its own radars,
    the building map joining them (:func:`oracle_radar.fusion.building.fuse_areas`)."""
    from oracle_radar.fusion import slots_to_table
    from oracle_radar.fusion.building import BuildingMap, fuse_areas
    from oracle_radar.io.tables import write_fused

    for opt, given in (
        ("--pose-changes", a.pose_changes),
        ("--t0", a.t0 is not None),
        ("--until", a.until is not None),
        ("--since-rx", a.since_rx is not None),
    ):
        if given:
            raise CliError(f"{opt} is for one area's fusion (--area) or a site without areas")
    areas = {}
    for name, ar in site.areas.items():
        mine = tuple(r for r in ar.radars if r in names)
        if not mine:
            print(f"oracle: warning: area {name}: no radar of it in the recording", file=sys.stderr)
            continue
        missing = [r for r in mine if r not in poses.poses]
        if missing:
            raise CliError(f"{a.poses}: no pose for radar(s) {', '.join(missing)} of area {name}")
        areas[name] = mine
    outside = sorted(set(names) - {r for ar in areas.values() for r in ar})
    if outside:
        print(
            f"oracle: warning: radar(s) {', '.join(outside)} belong to no area of {a.site}: "
            "not fused",
            file=sys.stderr,
        )
    if not areas:
        raise CliError(f"{a.site}: no area has a radar in {a.recording}")
    floors = {n: ar.floor for n, ar in site.areas.items() if n in areas and ar.floor is not None}
    bmap = BuildingMap(slot_s=cfg.slot_s or 1 / 15, floors=floors)
    slots = fuse_areas(msgs, poses, areas, cfg, building=bmap).slots
    table = slots_to_table(slots)
    write_fused(a.output, table)
    if a.zones_out:
        from oracle_radar.io.tables import write_zone_counts

        n_rows = write_zone_counts(a.zones_out, site, slots)
        print(f"wrote {n_rows} zone counts ({len(site.zones)} zones) -> {a.zones_out}")
    each = ", ".join(f"{n} ({len(r)} radars)" for n, r in areas.items())
    print(
        f"fused {len(names)} radars as {len(areas)} areas, each by its own fusion center: "
        f"{each}; {len(slots)} slots: {len(set(table.ids.tolist()))} building tracks, "
        f"{len(table)} rows -> {a.output}"
    )
    st = bmap.stats
    print(
        f"building map: hand-overs {st.handovers}, across gaps {st.gap_links}, ids started "
        f"{st.started}, merged {st.merged}, split {st.split}; person-slots two or more "
        f"areas reported (reported once) {st.reported_once}; track-slots on no owning area's "
        f"floor {st.outside_floor}"
    )
    return 0
