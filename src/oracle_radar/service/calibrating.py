"""The self-calibrating fusion service (:class:`CalibratingService`): it keeps what
arrives, calibrates the radars from the people walking by, then fuses as
:class:`~oracle_radar.service.fusion.FusionService` does (``oracle serve`` without
``--poses``)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

from oracle_radar.fusion import FusionConfig, SlotOutput
from oracle_radar.fusion.slot import FusionStats
from oracle_radar.io.durable import LineWriter
from oracle_radar.io.poses import PoseChange
from oracle_radar.io.recording import RadarMessage
from oracle_radar.models.pose import Pose2D
from oracle_radar.service.fusion import MAX_RATE_HZ, Admission, FusionService, RadarStatus, _arrive


class CalibratingService:
    """A fusion service that first calibrates itself from the people walking by: it keeps
    the messages that arrive, tries :class:`~oracle_radar.calibration.Calibrator` on them
    after ``every_s`` seconds of arrivals (and again every ``every_s`` until a radar is
    placed), then fuses with the poses found: the kept messages first, in arrival order,
    then the live ones. Radars not placed are left out (counted as unknown radars).
    ``on_poses(poses, calibrator)`` hears of the poses. Same interface as
    :class:`FusionService` (``receive``, ``tick``, ``close``, ``slots``, ``t0``).

    While it waits (nobody walks by, one radar alone), it keeps only the last ``keep_s``
    seconds of arrivals, so that a service left running in an empty room does not grow
    without bound; ``dropped`` counts those let go, and ``since_rx`` is the arrival time
    from which it kept every message (``oracle fuse --since-rx``: the offline replay of its
    recording leaves out what it let go)."""

    def __init__(
        self,
        config: FusionConfig,
        *,
        reference: str | None = None,
        radars: list[str] | None = None,
        every_s: float = 20.0,
        keep_s: float = 600.0,
        clock: Callable[[], float] = time.time,
        record: str | Path | None = None,
        on_slot: Callable[[SlotOutput], None] | None = None,
        on_poses: Callable | None = None,
        pose_log: str | Path | None = None,
        max_rate_hz: float = MAX_RATE_HZ,
        output: str | Path | None = None,
        keep_slots: bool = True,
        frame: Callable | None = None,
    ) -> None:
        from oracle_radar.fusion import kernels

        kernels.warm_up()  # now: its fusion center is made later, while messages arrive

        if not every_s > 0:
            raise ValueError("every_s must be positive")
        if not keep_s >= every_s:
            raise ValueError("keep_s must be at least every_s")
        self.config, self.reference, self.radars = config, reference, radars
        self.admission = Admission(radars, 1 / max_rate_hz)
        self.every_s, self.clock, self.on_slot, self.on_poses = every_s, clock, on_slot, on_poses
        self.fusion: FusionService | None = None
        self.poses_ = None  # the poses found (a PoseSet), once calibrated
        self.kept: list[RadarMessage] = []
        self.keep_s = keep_s
        self.dropped = 0  # messages let go while waiting (older than keep_s)
        self.since_rx: float | None = None  # every message from this arrival on is kept
        self.tries = 0
        self.received = 0
        self.last_rx: float | None = None
        self.radar_status = RadarStatus()
        self.on_message = None
        self._stats = FusionStats()  # malformed messages before the fusion center exists
        self._next: float | None = None
        self._busy: threading.Thread | None = None  # a calibration running
        self._lock = threading.Lock()
        self._record = LineWriter(record) if record else None
        self.output, self.keep_slots = output, keep_slots
        self.frame = frame  # poses found -> the frame to fuse in (e.g. the floor plan's)
        self.pose_log = pose_log
        self._adopt: list[tuple[str, Pose2D]] = []  # poses to adopt once fusing

    def receive(self, payload: bytes, source: str = "mqtt") -> bool:
        with self._lock:
            msg = _arrive(self, payload, source, self.stats)
            if msg is None:
                return False
            if self.fusion is not None:
                with self.fusion._lock:
                    return self.fusion._feed(msg)
            self.kept.append(msg)
            if self._next is None:
                self._next = msg.rx + self.every_s
            idle = not (self._busy and self._busy.is_alive())
            if idle and self.kept[0].rx < msg.rx - self.keep_s:
                # (never while a calibration runs: its catch-up indexes the kept list)
                k = next(i for i, m in enumerate(self.kept) if m.rx >= msg.rx - self.keep_s)
                del self.kept[:k]
                self.dropped += k
                self.since_rx = self.kept[0].rx
            if msg.rx >= self._next and idle:
                self._calibrate()
            return True

    def post(self, payload: bytes, source: str = "mqtt") -> None:
        """:meth:`FusionService.post`'s counterpart: here, :meth:`receive` at once."""
        self.receive(payload, source)

    def _calibrate(self) -> None:
        """Start a calibration of the messages kept so far, on a thread of its own: messages
        go on being kept (stamped as they arrive) while it runs."""
        self.tries += 1
        self._next += self.every_s
        self._busy = threading.Thread(target=self._fit, args=(list(self.kept),), daemon=True)
        self._busy.start()

    def _fit(self, msgs: list[RadarMessage]) -> None:
        from oracle_radar.calibration import CalibrationError, Calibrator
        from oracle_radar.io.poses import poses_from_dict, poses_to_dict

        try:
            cal = Calibrator(reference=self.reference, radars=self.radars, check_mirror=True)
            cal = cal.fit(msgs)
        except CalibrationError:
            return
        if len(cal.poses_.names) < 2:
            return  # nobody placed yet: keep waiting
        found = cal.poses_
        if self.frame is not None:
            try:
                found = self.frame(found)
            except KeyError:
                return  # (e.g. the site's anchor radar not placed yet): keep waiting
        # the poses as a poses file holds them, so that the file reproduces the fusion
        poses = poses_from_dict(poses_to_dict(found))
        self.calibrator_, self.poses_ = cal, poses
        if self.on_poses is not None:
            self.on_poses(poses, cal)
        fusion = FusionService(
            poses.poses, self.config, clock=self.clock, on_slot=self.on_slot,
            pose_log=self.pose_log, output=self.output, keep_slots=self.keep_slots,
        )  # fmt: skip
        fused = 0
        while True:  # catch up with the kept messages, new ones still being kept meanwhile
            with self._lock:
                batch = self.kept[fused:]
                last = len(batch) <= 8
                if last:  # the few left, then live
                    for what in ("messages", "malformed", "wrong_topic", "unknown_radar",
                                 "too_frequent", "too_large"):  # fmt: skip
                        setattr(fusion.center.stats, what, getattr(fusion.center.stats, what)
                                + getattr(self._stats, what))  # fmt: skip
                    with fusion._lock:
                        for msg in batch:
                            fusion._feed(msg)
                    self.kept = []
                    self.fusion = fusion
                    for radar, pose in self._adopt:  # found moved during the catch-up
                        fusion.adopt_pose(radar, pose)
                    self._adopt = []
                    return
            with fusion._lock:
                for msg in batch:
                    fusion._feed(msg)
            fused += len(batch)

    def adopt_pose(self, radar: str, pose: Pose2D) -> None:
        """:meth:`FusionService.adopt_pose` once fusing (until then, when the catch-up with
        the kept messages ends: a change found now is of now, not of those messages)."""
        with self._lock:
            if self.fusion is None:
                self._adopt.append((radar, pose))
                return
        self.fusion.adopt_pose(radar, pose)

    @property
    def pose_changes(self) -> list[PoseChange]:
        return self.fusion.pose_changes if self.fusion is not None else []

    def tick(self) -> None:
        if self.fusion is not None:
            self.fusion.tick()
        with self._lock:
            if self._record is not None:
                self._record.tick()

    def close(self) -> None:
        if self._busy is not None:
            self._busy.join()  # a calibration still running gets to finish
        with self._lock:
            if self.fusion is not None:
                self.fusion.close()
            if self._record is not None:
                self._record.close()
                self._record = None

    @property
    def slots(self) -> list[SlotOutput]:
        return self.fusion.slots if self.fusion is not None else []

    @property
    def n_slots(self) -> int:
        return self.fusion.n_slots if self.fusion is not None else 0

    @property
    def t0(self) -> float | None:
        return self.fusion.t0 if self.fusion is not None else None

    @property
    def next_due(self) -> float | None:
        return self.fusion.next_due if self.fusion is not None else None

    @property
    def stats(self):
        return self.fusion.center.stats if self.fusion is not None else self._stats

    @property
    def until(self) -> float | None:
        return self.fusion.until if self.fusion is not None else None

    @property
    def waits(self) -> dict[str, float]:
        return self.fusion.waits if self.fusion is not None else {}
