"""``oracle serve`` wired together: a fusion service (poses given, or calibrated from the
first messages) on an MQTT bus, with its zones and their Home Assistant topics, the pose
watch, and what it says when it stops. The command line checks the options and makes the
bus client and the live view; :class:`Serve` does the rest."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

from oracle_radar.fusion import FusionConfig
from oracle_radar.fusion.offline import lateness_line
from oracle_radar.io.poses import PoseSet, poses_to_dict, write_poses
from oracle_radar.service import bus
from oracle_radar.service.calibrating import CalibratingService
from oracle_radar.service.fusion import FusionService, run_service, slot_json


@dataclass
class ServeSettings:
    """What ``oracle serve`` was asked for besides the fusion settings: files (``record``,
    ``output``, ``poses_out``, ``pose_log``), the pose watch (``watch_s``, and whether to
    adopt what it finds: ``pose_log`` set), self-calibration (``calibrate_s``, ``reference``,
    ``radars``, ``keep_s``)."""

    record: str | None = None
    output: str | None = None
    poses_out: str | None = None
    pose_log: str | None = None
    watch_s: float | None = None
    calibrate_s: float | None = None
    reference: str | None = None
    radars: list[str] | None = None
    keep_s: float = 600.0


def _warn(text: str) -> None:
    print(f"oracle: warning: {text}", file=sys.stderr, flush=True)


class Serve:
    """A fusion service on ``client`` (an :class:`~oracle_radar.service.bus.MqttBus`):
    with ``poses`` it fuses at once, without it calibrates first (raises ValueError on
    settings the calibration refuses). ``site``/``zones``: a site file and its
    :class:`~oracle_radar.service.zones.ZoneWatch`, published on the bus; ``view``: a live
    view that hears every slot (:meth:`attach_view`). ``say`` and ``warn`` print."""

    def __init__(
        self,
        client,
        cfg: FusionConfig,
        poses: PoseSet | None,
        settings: ServeSettings,
        *,
        site=None,
        zones=None,
        area=None,
        say: Callable[[str], None] = lambda text: print(text, flush=True),
        warn: Callable[[str], None] = _warn,
    ) -> None:
        self.client, self.cfg, self.poses, self.settings = client, cfg, poses, settings
        self.site, self.zones, self.say, self.warn = site, zones, say, warn
        self.area = area  # an Area of the site: this service fuses it for the building map
        if area is not None:
            from oracle_radar.fusion.building import area_config

            cfg = self.cfg = area_config(cfg, len(site.areas))  # (an area is a site's)
        self.view = None
        self.watching: list = []  # the pose watch, once there are poses to watch
        s = settings
        if s.watch_s is not None and poses is not None:
            self._start_watch(poses)
        if poses is not None:
            self.service = FusionService(
                poses.poses,
                cfg,
                record=s.record,
                on_slot=self._on_slot,
                on_message=self.watching[0].saw if self.watching else None,
                pose_log=s.pose_log,
                output=s.output,
                keep_slots=False,
                aligned=area is not None,  # (the map joins the areas' slots one by one)
            )
            self.what = f"fusing radars {', '.join(poses.names)}"
        else:
            self.service = CalibratingService(
                cfg,
                reference=s.reference,
                radars=s.radars,
                every_s=s.calibrate_s,
                keep_s=s.keep_s,
                record=s.record,
                on_slot=self._on_slot,
                on_poses=self._on_poses,
                pose_log=s.pose_log,
                output=s.output,
                keep_slots=False,
                frame=None if site is None else site.floor_poses,
            )
            self.what = f"calibrating from the first {s.calibrate_s:g} s of messages, then fusing"

    # ------------------------------------------------------------------ what the view reads
    def known_poses(self) -> dict:
        ps = self.poses if self.poses is not None else self.service.poses_
        return {} if ps is None else poses_to_dict(ps)["radars"]

    def attach_view(self, view) -> None:
        self.view = view

    # ------------------------------------------------------------------ running
    def start(self) -> None:
        """Publish the zones (Home Assistant finds them; every zone starts empty) and the
        site's availability, and subscribe to the radars."""
        from oracle_radar.service import zones as zm

        if self.area is not None:  # one area of a building: the map publishes the zones
            for r in self.area.radars:
                self.client.subscribe(
                    bus.RADAR_TOPIC + r, lambda topic, payload: self.service.post(payload, topic)
                )
            return
        if self.site is not None:
            for topic, body in zm.discovery_messages(self.site):
                self.client.publish(topic, body, retain=True)
            for zone in self.site.zones:
                body = self.zones.payload(zone, time.time())
                self.client.publish(zm.zone_topic(self.site.name, zone), body, retain=True)
            self.client.publish(zm.status_topic(self.site.name), b"online", retain=True)
        self.client.subscribe(
            bus.RADAR_TOPIC + "#", lambda topic, payload: self.service.post(payload, topic)
        )

    def run(self, *, tick_s: float, duration_s=None, idle_exit_s=None, stop=lambda: False):
        """Until ``stop()``, ``duration_s`` or ``idle_exit_s`` after the last message
        (:func:`~oracle_radar.service.fusion.run_service`)."""
        run_service(
            self.service, tick_s=tick_s, duration_s=duration_s, idle_exit_s=idle_exit_s,
            stop=stop, on_tick=lambda now: self.watching and self.watching[0].poll(now),
        )  # fmt: skip

    def close(self) -> None:
        """Stop the watch and the service, mark the site offline, leave the bus, stop the
        view."""
        from oracle_radar.service import zones as zm

        if self.watching:
            self.watching[0].join()
        self.service.close()
        if self.site is not None and self.area is None:
            self.client.publish(zm.status_topic(self.site.name), b"offline", retain=True)
        self.client.close()
        if self.view is not None:
            self.view.close()

    # ------------------------------------------------------------------ callbacks
    def _on_slot(self, slot) -> None:
        if self.area is not None:
            from oracle_radar.service.building import area_slot_json, area_topic

            self.client.publish(area_topic(self.site.name, self.area.name), area_slot_json(slot))
            if self.view is not None:
                self.view.publish(slot_json(slot))
            return
        body = slot_json(slot)
        self.client.publish(bus.FUSED_TOPIC, body)
        if self.view is not None:
            self.view.publish(body)
        if self.zones is not None:
            from oracle_radar.service import zones as zm

            for zone in self.zones.update(slot.t, slot.ids, slot.states[:, :2]):
                body = self.zones.payload(zone, slot.t)
                self.client.publish(zm.zone_topic(self.site.name, zone), body, retain=True)

    def _on_poses(self, found, cal) -> None:
        from oracle_radar.calibration.calibrator import mirror_warnings

        if self.settings.poses_out:
            write_poses(self.settings.poses_out, found)
        lost = "; ".join(f"{r} not placed: {why}" for r, why in cal.unreachable_.items())
        self.say(
            f"calibrated: radars {', '.join(found.names)} in the frame of {found.reference}"
            + (f"; {lost}" if lost else "")
        )
        for line in mirror_warnings(cal):
            self.warn(line)
        if self.settings.watch_s is not None:  # from now on, watch the poses found
            self._start_watch(found)
            self.service.on_message = self.watching[0].saw

    def _start_watch(self, p: PoseSet) -> None:
        from oracle_radar.service.watch import PoseWatch

        adopt = self.settings.pose_log is not None

        def said(drift) -> None:
            then = "using it from the next slot" if adopt else "recalibrate to use it"
            self.warn(f"{drift}; {then}")
            if not adopt:
                return
            # the pose found is in the watch's reference radar's frame: into the service's
            ref = p.poses[self.watching[0].reference]
            self.service.adopt_pose(drift.radar, ref.compose(drift.pose))
            self.watching[0].adopt(drift)

        self.watching.append(
            PoseWatch(p, every_s=self.settings.watch_s, on_drift=said, in_process=False)
        )

    # ------------------------------------------------------------------ the summary
    def summary(self, *, slot_s: float, max_latency_s: float, poses_file: str | None) -> None:
        """What the run did, said (and warned) when it stops; ``poses_file``: the poses
        given or written, for the ``oracle fuse`` command that reproduces the run."""
        service, st, s = self.service, self.service.stats, self.settings
        self.say(
            f"received {service.received} messages, accepted {st.accepted}; late {st.late}, "
            f"duplicate {st.duplicate}, malformed {st.malformed}, unknown radar "
            f"{st.unknown_radar}, on another radar's topic {st.wrong_topic}, too frequent "
            f"{st.too_frequent}, too large {st.too_large}; "
            f"{service.n_slots} slots" + (f" -> {s.output}" if s.output else "")
        )
        waits = lateness_line(service.waits, self.cfg.max_latency_s)
        if waits:
            self.say(waits)
        if self.watching:
            w = self.watching[0]
            moved = ", ".join(sorted(w.moved)) or "none"
            self.say(
                f"poses watched: {w.checks} checks; radars that look moved: {moved}"
                + "".join(
                    f"; {c.radar}'s new pose used from slot {c.slot}" for c in service.pose_changes
                )
            )
        if self.client.errors:
            self.warn(
                f"{self.client.errors} messages failed in the service "
                f"(last: {self.client.last_error})"
            )
        if self.poses is None and service.fusion is None:
            self.warn(f"no radar could be calibrated in {service.tries} tries")
        dropped = service.dropped if self.poses is None else 0
        if dropped:
            self.say(
                f"kept the last {service.keep_s:g} s of messages while waiting for a "
                f"calibration: {dropped} older ones not fused"
            )
        if s.record and poses_file and service.t0 is not None:
            radars = "" if self.poses is not None else f" --radars {','.join(service.poses_.names)}"
            since = f" --since-rx {service.since_rx!r}" if dropped else ""
            changes = f" --pose-changes {s.pose_log}" if service.pose_changes else ""
            self.say(
                f"oracle fuse {s.record} --poses {poses_file}{radars} --slot {slot_s!r} "
                f"--t0 {service.t0!r} --until {service.until!r}{since}{changes} "
                f"--max-latency {max_latency_s!r} -o FUSED.csv gives the same fused tracks"
            )
