"""Watching the radars' poses while the service fuses: a radar that is bumped, turned or
moved keeps sending tracks, and fusing them with its old pose degrades every track it
feeds without any error. :class:`PoseWatch` calibrates the last ``window_s`` seconds of
messages every ``every_s`` seconds (as the people walk by, like the first calibration) and
reports a radar whose pose differs from the one in use by more than ``position_m`` /
``orientation_deg`` and by more than ``k_sigma`` of the new calibration's own standard
deviation, in ``consecutive`` checks in a row (one wrong calibration from an ambiguous walk
raises no alarm). By itself it only reports; ``oracle serve --adopt-poses`` also has the
service use the pose found from the next slot on (:meth:`PoseWatch.adopt`), and logs the
change so that ``oracle fuse --pose-changes`` reproduces the run from its recording.

With ``in_process=False`` (the service's choice) each calibration runs in a worker process:
a calibration on a thread of the service's own interpreter holds it for a few hundred
milliseconds, long enough to delay messages past their slot's deadline (late, and lost to
the fusion); the window's tracks go to the worker as a few arrays.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from oracle_radar.io.poses import PoseSet, poses_from_dict, poses_to_dict
from oracle_radar.io.recording import RadarMessage
from oracle_radar.models.pose import Pose2D, wrap_angle


def pack_tracks(msgs: list[RadarMessage]) -> dict:
    """Messages' tracks as a few arrays (cheap to send to another process)."""
    names = sorted({m.radar for m in msgs})
    index = {r: k for k, r in enumerate(names)}
    counts = np.array([len(m.track_ids) for m in msgs], dtype=np.int64)

    def cat(xs, shape):
        return np.concatenate(xs) if xs else np.zeros(shape)

    return {
        "names": names,
        "radar": np.array([index[m.radar] for m in msgs], dtype=np.int64),
        "t": np.array([m.t for m in msgs]),
        "rx": np.array([m.rx for m in msgs]),
        "counts": counts,
        "ids": cat([m.track_ids for m in msgs], (0,)).astype(np.int64),
        "states": cat([m.states for m in msgs], (0, 4)),
        "covs": cat([m.covs for m in msgs], (0, 4, 4)),
    }


def unpack_tracks(p: dict) -> list[RadarMessage]:
    """The inverse of :func:`pack_tracks`."""
    out, a = [], 0
    for r, t, rx, n in zip(p["radar"], p["t"], p["rx"], p["counts"], strict=True):
        sl = slice(a, a + int(n))
        out.append(
            RadarMessage.with_tracks(
                p["names"][r], float(t), p["ids"][sl], p["states"][sl], p["covs"][sl], rx=float(rx)
            )
        )
        a += int(n)
    return out


def calibrate_packed(packed: dict, reference: str, radars: list[str]) -> dict | None:
    """A calibration of packed tracks (in a worker process): the poses as a poses file
    holds them, or None when the tracks cannot support one."""
    from oracle_radar.calibration import CalibrationError, Calibrator

    try:
        cal = Calibrator(reference=reference, radars=radars).fit(unpack_tracks(packed))
    except CalibrationError:
        return None
    return poses_to_dict(cal.poses_)


def _ready_worker() -> None:
    """In the worker: import what a calibration needs and load the compiled kernels."""
    import oracle_radar.calibration  # noqa: F401
    from oracle_radar.fusion import kernels

    kernels.warm_up()


@dataclass(frozen=True)
class PoseDrift:
    """A radar whose calibration from recent walks disagrees with its pose in use."""

    radar: str
    position_m: float
    orientation_deg: float
    x_m: float  # the pose found, in the reference radar's frame
    y_m: float
    theta_deg: float
    checks: int  # checks in a row that found it moved

    @property
    def pose(self) -> Pose2D:
        """The pose found, in the reference radar's frame."""
        return Pose2D.from_deg(self.x_m, self.y_m, self.theta_deg)

    def __str__(self) -> str:
        return (
            f"{self.radar} looks moved: {self.position_m:.2f} m and {self.orientation_deg:.1f} "
            f"deg from its pose in use, in {self.checks} calibrations in a row from the people "
            f"walking by (now x {self.x_m:+.2f} m, y {self.y_m:+.2f} m, theta "
            f"{self.theta_deg:+.1f} deg)"
        )


class PoseWatch:
    """See the module docstring. :meth:`saw` each message (with ``rx``); :meth:`poll`
    starts a check on a thread of its own when one is due (``on_drift`` hears of each
    radar found moved, once per move); :meth:`check` runs one now (tests, offline)."""

    def __init__(
        self,
        poses: PoseSet,
        *,
        every_s: float = 30.0,
        window_s: float | None = None,
        position_m: float = 0.25,
        orientation_deg: float = 3.0,
        k_sigma: float = 4.0,
        consecutive: int = 2,
        on_drift: Callable[[PoseDrift], None] | None = None,
        in_process: bool = True,
    ) -> None:
        if not every_s > 0:
            raise ValueError("every_s must be positive")
        # calibrations place the radars in the reference radar's frame: the poses in use too
        # (a poses file in a world frame names no radar as its reference)
        self.reference = poses.reference if poses.reference in poses.poses else poses.names[0]
        self.poses = poses.relative_to(self.reference)
        self.every_s, self.window_s = every_s, window_s or every_s
        self.position_m, self.orientation_deg = position_m, orientation_deg
        self.k_sigma, self.consecutive = k_sigma, consecutive
        self.on_drift = on_drift
        self.in_process = in_process
        self._pool = None  # the worker process (in_process=False), started here
        self.checks = 0
        self.moved: dict[str, PoseDrift] = {}  # reported, not adopted (the latest of each)
        self.adopted: list[PoseDrift] = []  # reported, then adopted (:meth:`adopt`)
        self._streak: dict[str, int] = {}
        self._msgs: deque[RadarMessage] = deque()
        self._next: float | None = None
        self._lock = threading.Lock()
        self._busy: threading.Thread | None = None
        if not in_process:
            self._start_worker()

    def _start_worker(self) -> None:
        """Start the worker now, before messages arrive, and have it import the calibration
        and load the compiled kernels: done at the first check, that start-up took CPU
        from the service while it was fusing (a message late in 1 of 5 live runs)."""
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        # spawn: the service's threads (network, timer) are not forked
        ctx = multiprocessing.get_context("spawn")
        self._pool = ProcessPoolExecutor(max_workers=1, mp_context=ctx)
        self._pool.submit(_ready_worker).result()

    def saw(self, msg: RadarMessage) -> None:
        if not msg.has_tracks or msg.rx is None or msg.radar not in self.poses.poses:
            return
        with self._lock:
            self._msgs.append(msg)
            while self._msgs and self._msgs[0].rx < msg.rx - self.window_s:
                self._msgs.popleft()
            if self._next is None:
                self._next = msg.rx + self.every_s

    def poll(self, now: float) -> bool:
        """Start a check if one is due and none is running; whether one started."""
        with self._lock:
            if self._next is None or now < self._next:
                return False
            if self._busy is not None and self._busy.is_alive():
                return False
            self._next = now + self.every_s
            msgs = list(self._msgs)
        self._busy = threading.Thread(target=self._check, args=(msgs,), daemon=True)
        self._busy.start()
        return True

    def adopt(self, drift: PoseDrift) -> None:
        """The service now uses the pose ``drift`` found: watch the radar against it from
        now on (a later move is reported again)."""
        with self._lock:
            poses = {**self.poses.poses, drift.radar: drift.pose}
            self.poses = PoseSet(poses, self.reference, self.poses.info, self.poses.meta)
            self._streak[drift.radar] = 0
            self.moved.pop(drift.radar, None)
            self.adopted.append(drift)

    def check(self) -> list[PoseDrift]:
        """Check the messages of the last window now; the radars found moved."""
        with self._lock:
            msgs = list(self._msgs)
        return self._check(msgs)

    def join(self) -> None:
        """Wait for a check still running; stop the worker process."""
        if self._busy is not None:
            self._busy.join()
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def _calibrate(self, msgs: list[RadarMessage]) -> PoseSet | None:
        packed = pack_tracks(msgs)
        args = (packed, self.reference, self.poses.names)
        if self.in_process:
            d = calibrate_packed(*args)
        else:
            if self._pool is None:  # (stopped by join)
                self._start_worker()
            d = self._pool.submit(calibrate_packed, *args).result()
        return None if d is None else poses_from_dict(d)

    def _check(self, msgs: list[RadarMessage]) -> list[PoseDrift]:
        self.checks += 1
        found = self._calibrate(msgs)
        if found is None:
            return []  # too few people in the window: no evidence either way
        out = []
        for r, p in found.poses.items():
            if r == self.reference or r not in self.poses.poses:
                continue
            q = self.poses.poses[r]
            d = float(math.hypot(p.x_m - q.x_m, p.y_m - q.y_m))
            a = float(abs(np.degrees(wrap_angle(p.theta_rad - q.theta_rad))))
            info = found.info.get(r, {})
            sd = math.hypot(info.get("std_x_m", 0.0), info.get("std_y_m", 0.0))
            sa = info.get("std_theta_deg", 0.0)
            far = (d > max(self.position_m, self.k_sigma * sd)) or (
                a > max(self.orientation_deg, self.k_sigma * sa)
            )
            self._streak[r] = self._streak.get(r, 0) + 1 if far else 0
            if far and self._streak[r] >= self.consecutive:
                drift = PoseDrift(r, d, a, p.x_m, p.y_m, p.theta_deg, self._streak[r])
                first = r not in self.moved
                self.moved[r] = drift
                out.append(drift)
                if first and self.on_drift is not None:
                    self.on_drift(drift)
        return out
