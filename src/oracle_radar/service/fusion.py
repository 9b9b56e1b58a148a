"""The fusion service: the fusion center on the bus.

Every message that arrives is stamped with the service's clock (``rx``), written to the
recording (when asked), and pushed after the center has processed every slot whose deadline
has passed, all under one lock, exactly as :func:`~oracle_radar.fusion.fuse_messages`
replays a recording that has ``rx``. A timer calls :meth:`FusionService.tick` between
messages so that slots are output on time; it cannot change what they contain. Hence
``oracle fuse RECORDING --slot T_c --t0 TAU0 --until CLOCK`` with the service's slot, tau_0
and last clock (``oracle serve`` prints them) gives the service's output exactly
(``test_live_service_output_is_reproduced_offline``).
"""

from __future__ import annotations

import bisect
import json
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import msgspec
import numpy as np

from oracle_radar.fusion import FusionCenter, FusionConfig, SlotOutput
from oracle_radar.io.decode import decode_batch, decode_message
from oracle_radar.io.durable import FusedWriter, LineWriter
from oracle_radar.io.errors import FormatError
from oracle_radar.io.poses import PoseChange
from oracle_radar.io.recording import RadarMessage, message_to_dict
from oracle_radar.models.pose import Pose2D


def _plain(obj):
    """NumPy scalars as Python numbers, for msgspec's encoder."""
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot record {type(obj).__name__}")


_ENCODE = msgspec.json.Encoder(enc_hook=_plain).encode

if TYPE_CHECKING:
    from oracle_radar.service.calibrating import CalibratingService


def slot_json(slot: SlotOutput) -> bytes:
    """A fused slot as the bytes of one ``oracle/fused`` message."""
    tracks = [
        {"id": int(i), "x": float(x[0]), "y": float(x[1]), "vx": float(x[2]), "vy": float(x[3])}
        for i, x in zip(slot.ids, slot.states, strict=True)
    ]
    return json.dumps({"t": slot.t, "tracks": tracks}, separators=(",", ":")).encode()


#: What one message off the bus may hold (a deployment with bigger ones raises them):
#: bytes, tracks (TI's tracker numbers its targets below 250) and points.
MAX_MESSAGE_BYTES = 256 * 1024
MAX_TRACKS = 250
MAX_POINTS = 5000


def _too_large(payload: bytes, stats) -> bool:
    if len(payload) > MAX_MESSAGE_BYTES:
        stats.messages += 1
        stats.too_large += 1
        return True
    return False


def _parsed(
    payload: bytes, rx: float, source: str, stats, decoded=None
) -> tuple[RadarMessage, bool] | None:
    """A radar message stamped ``rx``, and whether the payload holds exactly that message
    but its ``rx`` (:func:`_record_line`); or None (counted in ``stats``: malformed, or too
    large, :data:`MAX_MESSAGE_BYTES`, :data:`MAX_TRACKS`, :data:`MAX_POINTS`).
    ``decoded``: what :func:`~oracle_radar.io.decode.decode_batch` made of the payload,
    where it was decoded with others."""
    if _too_large(payload, stats):
        return None
    if decoded is None:
        try:
            decoded = decode_message(payload, source=source, drop_bad_tracks=True)
        except FormatError as err:
            decoded = err
    if isinstance(decoded, FormatError):
        stats.messages += 1
        stats.malformed += 1
        return None
    msg = decoded
    tracks = msg.n_tracks + int(msg.extra.get("dropped_tracks", 0))
    if tracks > MAX_TRACKS or (msg.points is not None and len(msg.points) > MAX_POINTS):
        stats.messages += 1
        stats.too_large += 1
        return None
    # nothing dropped or kept aside, no rx of its own, one line
    whole = (
        msg.rx is None
        and not msg.extra
        and b"\n" not in payload
        and b"\r" not in payload
        and b'"rx"' not in payload
    )
    return msg.stamped(rx), whole


def _record_line(payload: bytes, msg: RadarMessage, whole: bool) -> str:
    """The recording's line of ``msg`` (stamped): where the payload holds exactly the
    message but its ``rx`` (``whole``), the payload as it came with ``rx`` added, which
    reads back as the same message (the same numbers from the same text); else the
    message encoded anew."""
    if whole:
        body = payload.strip()
        if body.endswith(b"}"):
            try:
                return (body[:-1] + b',"rx":' + _ENCODE(msg.rx) + b"}").decode("utf-8")
            except UnicodeDecodeError:
                pass
    # (msgspec's encoder: about a tenth of json.dumps's time, the same numbers to the bit)
    return _ENCODE(message_to_dict(msg)).decode()


class RadarStatus:
    """What each radar has sent (thread-safe), for the live view: its messages, how many
    arrived in the last ``window_s``, when the last one did, and its latest tracks'
    positions in its own frame. Radars the service does not fuse (no pose) are listed
    too: a radar that sends but is not placed shows up."""

    def __init__(self, window_s: float = 5.0) -> None:
        self.window_s = window_s
        self._lock = threading.Lock()
        self._radars: dict[str, dict] = {}

    def saw(self, msg: RadarMessage) -> None:
        with self._lock:
            r = self._radars.setdefault(
                msg.radar, {"messages": 0, "arrivals": deque(), "last_rx": None, "tracks": []}
            )
            r["messages"] += 1
            arr = r["arrivals"]
            arr.append(msg.rx)
            while arr[0] < msg.rx - self.window_s:  # bounded, whether or not anyone asks
                arr.popleft()
            r["last_rx"] = msg.rx
            if msg.has_tracks:
                r["tracks"] = msg.states[:, :2]  # (read-only: lists only when asked)

    def as_dict(self, now: float) -> dict[str, dict]:
        """``{radar: {"messages", "rate_hz", "age_s", "tracks"}}``: the rate over the last
        ``window_s`` (messages per second), the time since its last message."""
        out = {}
        with self._lock:
            for name, r in sorted(self._radars.items()):
                arr = r["arrivals"]
                while arr and arr[0] < now - self.window_s:
                    arr.popleft()
                out[name] = {
                    "messages": r["messages"],
                    "rate_hz": round(len(arr) / self.window_s, 2),
                    "age_s": round(max(0.0, now - r["last_rx"]), 3),
                    "tracks": np.round(r["tracks"], 3).tolist() if len(r["tracks"]) else [],
                }
        return out


#: :meth:`FusionService.post` fuses its messages at once when this many wait for a tick
MAX_INBOX = 1024

#: A radar sends at most this many track sets per second (TI radars run at up to 30 frames
#: per second, HLK-LD2450s at 10): sets closer in time than its inverse are a flood.
MAX_RATE_HZ = 40.0

#: A radar's name is at most this long (the view lists names; a topic carries one).
MAX_NAME = 64

#: A service that does not know its radars yet (calibrating, no ``--radars``) lets in at
#: most this many radar names: a stranger cannot fill the view and the recording with names.
MAX_RADARS = 64


class Admission:
    """What a service lets through to the recording, the live view and the fusion center.

    - **The topic is the identity**: a message that came on ``oracle/radar/<name>`` must be
      radar ``<name>``'s (``wrong_topic``); with a broker whose ACL lets each node publish
      on its own topic only (docs/security.md), no client can speak for another radar.
    - **Known radars only**: a radar not in ``radars`` (the poses, or ``--radars``) is
      dropped (``unknown_radar``); with ``radars=None`` the first :data:`MAX_RADARS` names
      are let in and no more.
    - **A bounded rate per radar**: a set stamped within ``min_interval_s`` (1 /
      :data:`MAX_RATE_HZ`; but not at the same time: that is a duplicate, counted by the
      fusion center) of one already let in for its radar is dropped (``too_frequent``), so
      a flooding node cannot push a set into every gap of the real radar's. A forger on
      the radar's own topic is not stopped by this: only the broker's authentication and
      ACL stop it.

    Every drop is counted in the fusion center's stats; nothing dropped is recorded, so
    the offline replay of the recording gives the service's output."""

    def __init__(self, radars, min_interval_s: float, *, keep_s: float = 2.0) -> None:
        from oracle_radar.service.bus import RADAR_TOPIC

        self.prefix = RADAR_TOPIC
        self.radars = None if radars is None else set(radars)
        self.min_interval_s, self.keep_s = min_interval_s, keep_s
        self._recent: dict[str, deque] = {}

    def reason(self, msg: RadarMessage, source: str) -> str | None:
        """Why ``msg`` (from topic ``source``) is dropped, or None (then it is let in)."""
        if source.startswith(self.prefix) and source[len(self.prefix) :] != msg.radar:
            return "wrong_topic"
        if len(msg.radar) > MAX_NAME:
            return "unknown_radar"
        if self.radars is not None and msg.radar not in self.radars:
            return "unknown_radar"
        recent = self._recent.get(msg.radar)
        if recent is None:
            if self.radars is None and len(self._recent) >= MAX_RADARS:
                return "unknown_radar"
            recent = self._recent[msg.radar] = []
        # (sorted: the sets nearest in time before and after, other than one at the same
        # time, are the only ones that can be too near)
        t, gap = msg.t, self.min_interval_s * (1 - 1e-9)
        lo, hi = bisect.bisect_left(recent, t), bisect.bisect_right(recent, t)
        if (lo and t - recent[lo - 1] < gap) or (hi < len(recent) and recent[hi] - t < gap):
            return "too_frequent"
        recent.insert(hi, t)
        old = bisect.bisect_left(recent, t - self.keep_s, hi=len(recent) - 1)
        # (bounded whatever comes)
        old = max(old, len(recent) - int(4 * self.keep_s / self.min_interval_s))
        if old > 0:
            del recent[:old]
        return None


def _arrive(
    svc, payload: bytes, source: str, stats, rx: float | None = None, decoded=None
) -> RadarMessage | None:
    """A message's arrival at a service (under its lock): stamped (now, or ``rx`` where it
    was stamped as it came and fused later), counted, let in or dropped
    (:class:`Admission`), recorded. ``decoded``: as :func:`_parsed`'s."""
    rx = svc.clock() if rx is None else rx
    got = _parsed(payload, rx, source, stats, decoded)
    msg, whole = got if got is not None else (None, False)
    svc.received += 1
    svc.last_rx = rx
    if msg is not None:
        why = svc.admission.reason(msg, source)
        if why is not None:
            stats.messages += 1
            setattr(stats, why, getattr(stats, why) + 1)
            return None
    if msg is not None:
        svc.radar_status.saw(msg)
        if svc.on_message is not None:
            svc.on_message(msg)
    if msg is not None and svc._record is not None:
        svc._record.write(_record_line(payload, msg, whole))
    return msg


class FusionService:
    """The fusion center fed from the bus (thread-safe: :meth:`receive` from the network
    thread, :meth:`tick` from a timer). ``on_slot`` gets every slot output, in order;
    ``on_message`` every message read, stamped (e.g. :meth:`PoseWatch.saw
    <oracle_radar.service.watch.PoseWatch.saw>`)."""

    def __init__(
        self,
        poses: Mapping[str, Pose2D],
        config: FusionConfig,
        *,
        clock: Callable[[], float] = time.time,
        record: str | Path | None = None,
        on_slot: Callable[[SlotOutput], None] | None = None,
        on_message: Callable[[RadarMessage], None] | None = None,
        pose_log: str | Path | None = None,
        max_rate_hz: float = MAX_RATE_HZ,
        output: str | Path | None = None,
        keep_slots: bool = True,
        aligned: bool = False,
    ) -> None:
        if config.slot_s is None:
            raise ValueError("a live service needs its slot length (config.slot_s)")
        self.center = FusionCenter(poses, config, aligned=aligned)
        self.admission = Admission(poses, 1 / max_rate_hz)
        self.clock = clock
        self.on_slot, self.on_message = on_slot, on_message
        self.slots: list[SlotOutput] = []  # (every slot, with keep_slots; else none)
        self.keep_slots = keep_slots
        self.n_slots = 0
        self.received = 0
        self.last_rx: float | None = None
        self.radar_status = RadarStatus()
        self._lock = threading.Lock()
        self._inbox: list[tuple[bytes, str, float]] = []  # posted, not yet fused
        self._inbox_lock = threading.Lock()
        self._record = LineWriter(record) if record else None
        self._output = FusedWriter(output) if output else None
        self._pose_log = None if pose_log is None else open(pose_log, "w", encoding="utf-8")
        self.pose_changes: list[PoseChange] = []

    def adopt_pose(self, radar: str, pose: Pose2D) -> PoseChange:
        """Use ``pose`` (central frame) for ``radar`` from the next slot on. The change is
        logged (``pose_log``, a pose-changes file) with the slot it takes effect in, so
        that ``oracle fuse --pose-changes`` replays the run exactly: the pose used is the
        one the file gives back."""
        change = PoseChange.from_values(0, radar, pose.x_m, pose.y_m, pose.theta_deg)
        with self._lock:
            change = replace(change, slot=self.center.set_pose(radar, change.pose))
            self.pose_changes.append(change)
            if self._pose_log is not None:
                self._pose_log.write(json.dumps(change.to_dict()) + "\n")
                self._pose_log.flush()
        return change

    def _emit(self, out: list[SlotOutput]) -> None:
        self.n_slots += len(out)
        if self.keep_slots:
            self.slots += out
        for s in out:
            if self._output is not None:
                self._output.slot(s.t, s.ids, s.states)
            if self.on_slot is not None:
                self.on_slot(s)

    def receive(self, payload: bytes, source: str = "mqtt") -> bool:
        """One message off the bus, fused now (after those :meth:`post` left for the next
        tick); whether the center accepted it (every rejection is counted in
        ``center.stats``)."""
        with self._lock:
            self._drain()
            msg = _arrive(self, payload, source, self.center.stats)
            return msg is not None and self._feed(msg)

    def post(self, payload: bytes, source: str = "mqtt") -> None:
        """One message off the bus, stamped now and fused at the next :meth:`tick` with
        the others that came since, in the order they came (decoded as one batch: a
        fraction of the time each). The fusion is the same as with :meth:`receive` one
        at a time: a slot is fused only at a tick or a message's arrival, and a tick first
        fuses every message stamped before its clock."""
        with self._inbox_lock:
            self._inbox.append((payload, source, self.clock()))
            full = len(self._inbox) >= MAX_INBOX
        if full:
            with self._lock:
                self._drain()

    def _drain(self) -> float:
        """Fuse the messages :meth:`post` left (under the service's lock), and return the
        clock read when they were taken: every message stamped before it was among them."""
        with self._inbox_lock:
            now = self.clock()
            inbox, self._inbox = self._inbox, []
        if not inbox:
            return now
        small = [k for k, (p, _, _) in enumerate(inbox) if len(p) <= MAX_MESSAGE_BYTES]
        got = decode_batch([inbox[k][0] for k in small], drop_bad_tracks=True)
        decoded = dict(zip(small, got, strict=True))
        for k, (payload, source, rx) in enumerate(inbox):
            msg = _arrive(self, payload, source, self.center.stats, rx, decoded.get(k))
            if msg is not None:
                self._feed(msg)
        return now

    def _feed(self, msg: RadarMessage) -> bool:
        """Slots due by the message's arrival first, then the message (as offline)."""
        self._emit(self.center.step(msg.rx))
        return self.center.push(msg)

    def tick(self) -> None:
        """Fuse the messages posted since the last tick, then process every slot whose
        deadline has passed on the service's clock."""
        with self._lock:
            self._emit(self.center.step(self._drain()))
            for f in (self._record, self._output):
                if f is not None:
                    f.tick()

    def close(self) -> None:
        """The end of the run: process the slots still buffered, close the recording and
        the output."""
        with self._lock:
            self._drain()
            self._emit(self.center.flush())
            for f in (self._record, self._output):
                if f is not None:
                    f.close()
            self._record = self._output = None
            if self._pose_log is not None:
                self._pose_log.close()
                self._pose_log = None

    @property
    def t0(self) -> float | None:
        """tau_0 of the slot grid (set by the first message)."""
        return self.center.t0

    @property
    def next_due(self) -> float | None:
        """When the next slot falls due on the service's clock (its end plus
        ``max_latency_s``), or None before the first message."""
        c = self.center
        return None if c.t0 is None else c.tau(c.m) + c.config.max_latency_s

    @property
    def stats(self):
        """The fusion center's counters."""
        return self.center.stats

    @property
    def until(self) -> float | None:
        """The latest clock the center was stepped to (``oracle fuse --until``)."""
        return self.center.clock

    @property
    def waits(self) -> dict[str, float]:
        """Per radar, the longest a track set arrived after its slot's end."""
        return self.center.waits


#: ``oracle serve``'s timer wakes at least this often (s): for the files' flushes, the pose
#: watch and its exits, besides each slot's deadline (:func:`next_wait`)
TICK_S = 0.25


def next_wait(service: FusionService | CalibratingService, tick_s: float) -> float:
    """How long a service's timer sleeps before its next tick: until its next slot falls
    due (:attr:`FusionService.next_due`, plus a millisecond), at most ``tick_s``: a slot
    comes out at its deadline, not up to a tick later, and the timer wakes for little
    else."""
    due = service.next_due
    if due is None:
        return tick_s
    return min(tick_s, max(due - service.clock(), 0.0) + 1e-3)


def run_service(
    service: FusionService | CalibratingService,
    *,
    tick_s: float,
    duration_s: float | None = None,
    idle_exit_s: float | None = None,
    stop: Callable[[], bool] = lambda: False,
    on_tick: Callable[[float], object] | None = None,
) -> None:
    """Tick the service when its next slot falls due, and at least every ``tick_s``
    (:func:`next_wait`), until ``stop()``, ``duration_s`` has passed, or
    (with ``idle_exit_s``) that long after the last message (once one came); ``on_tick``
    hears the clock after each tick (e.g. :meth:`PoseWatch.poll
    <oracle_radar.service.watch.PoseWatch.poll>`)."""
    start = time.time()
    while not stop():
        time.sleep(next_wait(service, tick_s))
        service.tick()
        if on_tick is not None:
            on_tick(time.time())
        now = time.time()
        if duration_s is not None and now - start >= duration_s:
            return
        if idle_exit_s is not None and service.last_rx is not None:
            if now - service.last_rx >= idle_exit_s:
                return
