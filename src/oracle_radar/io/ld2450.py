"""HLK-LD2450 UART frames (a cheap 24 GHz module that tracks up to three people) as radar
messages.

The module reports, ten times a second on its UART (256000 baud, 8N1), a 30-byte frame::

    AA FF 03 00 | target 1 | target 2 | target 3 | 55 CC

and per target, little-endian, 8 bytes: x and y (mm) and speed (cm/s, along the line of
sight, positive moving away) in sign-magnitude with the sign bit *set* for a positive
value (the manual: "highest bit 1 corresponds to positive"; so ``0x030E`` is -782 mm and
``0x86B1`` is +1713 mm), then the size of a distance gate (uint16, mm). A target slot of
all zeros holds nobody. ``y`` runs along the boresight and ``x`` across it; the module's
``x`` is taken as pointing to the right when looking along the boresight, the project's
radar frame. (ESPHome's documentation of the module says x is negative on the sensor's
left and positive on its right, without saying from which side one looks.) ``mirror_x``
flips it for a module that reports it the other way: self-calibration fits rotations, not
reflections, and names a radar whose trajectories look mirrored against the others'
(``Calibrator(check_mirror=True)``).

The module's targets are one per person (it clusters and tracks on its own), but they carry
no velocity and no covariance, so they are the *measurements* of the project's per-radar
Kalman tracker: each target is a point ``[x, y, 0, speed, 0]`` (no height, no SNR), and
:data:`TRACKER` is the tracker's setting for one point per person.

:class:`LD2450Parser` is fed bytes as they come, from a file or a serial port, and never
raises on data: it resynchronises on the header, and drops and counts a frame whose footer
is wrong (bytes lost or garbled inside it), a target that cannot be one (behind the module,
beyond :data:`MAX_RANGE_M`, faster than :data:`MAX_SPEED_MPS`), and bytes outside frames
(command acknowledgements ``FD FC FB FA ... 04 03 02 01`` among them).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oracle_radar.io.recording import RadarMessage
from oracle_radar.sensor.tracker import TrackerConfig

HEADER = bytes.fromhex("AAFF0300")
FOOTER = bytes.fromhex("55CC")
#: A command's acknowledgement: header, uint16 length, that many bytes, footer.
ACK_HEADER = bytes.fromhex("FDFCFBFA")
ACK_FOOTER = bytes.fromhex("04030201")
FRAME_LEN = 30
N_TARGETS = 3
#: The module reports ten frames a second.
FRAME_PERIOD_S = 0.1
BAUD = 256000
#: Beyond these a decoded target is garbled bytes (the module's range is about 6 m).
MAX_RANGE_M = 10.0
MAX_SPEED_MPS = 10.0

#: The per-radar tracker for the module's targets: every target is its own cluster of one
#: point (no clustering of a person's points, no split), measured about as well as the
#: module's 0.32-0.36 m distance gates and two receive antennas allow (settings, not
#: measurements: no module's accuracy has been measured here).
TRACKER = TrackerConfig(
    eps_m=0.01,
    min_samples=1,
    min_cluster_points=1,
    split_clusters=False,
    refine_eps_m=None,
    sigma_r_m=0.10,
    sigma_az_deg=3.0,
    sigma_body_m=0.10,
)


def decode_sign_magnitude(raw: np.ndarray) -> np.ndarray:
    """The module's 16-bit values: the low 15 bits are the magnitude, the top bit set for a
    positive value and clear for a negative one."""
    raw = np.asarray(raw, dtype=np.int64)
    mag = raw & 0x7FFF
    return np.where(raw & 0x8000, mag, -mag)


def encode_sign_magnitude(v: np.ndarray) -> np.ndarray:
    """The inverse of :func:`decode_sign_magnitude` for integers of magnitude < 2^15."""
    v = np.asarray(v, dtype=np.int64)
    if (np.abs(v) > 0x7FFF).any():
        raise ValueError("magnitude beyond 15 bits")
    return np.where(v >= 0, v | 0x8000, -v).astype(np.uint16)


def encode_frame(targets: np.ndarray, slots: np.ndarray | None = None) -> bytes:
    """A 30-byte frame of up to three targets ``(n, 4)`` x, y (m), speed (m/s), distance gate
    (m), in slots ``slots`` (default 0..n-1); the other slots are empty. (The module's own
    frames, for a simulated module and for tests.)"""
    targets = np.asarray(targets, dtype=float).reshape(-1, 4)
    slots = np.arange(len(targets)) if slots is None else np.asarray(slots)
    if len(targets) > N_TARGETS or len(slots) != len(targets):
        raise ValueError(f"at most {N_TARGETS} targets, one slot each")
    raw = np.zeros((N_TARGETS, 4), dtype="<u2")
    if len(targets):
        mm = np.rint(targets[:, :2] * 1000)
        raw[slots, 0] = encode_sign_magnitude(mm[:, 0])
        raw[slots, 1] = encode_sign_magnitude(mm[:, 1])
        raw[slots, 2] = encode_sign_magnitude(np.rint(targets[:, 2] * 100))
        raw[slots, 3] = np.rint(targets[:, 3] * 1000).astype(np.uint16)
    return HEADER + raw.tobytes() + FOOTER


@dataclass
class LD2450Stats:
    """What a :class:`LD2450Parser` saw."""

    frames: int = 0  # whole 30-byte frames found (kept or dropped)
    kept: int = 0
    bad_footer: int = 0  # a header whose frame does not end in 55 CC
    lost: int = 0  # frames whose header was lost, counted from the bytes between frames
    bad_targets: int = 0  # decoded targets that cannot be one (dropped from their frame)
    skipped_bytes: int = 0  # bytes outside frames
    acks: int = 0  # command acknowledgements among them

    def summary(self) -> str:
        parts = [f"{self.kept} of {self.frames} frames kept"]
        for name in ("bad_footer", "lost", "bad_targets", "acks"):
            if getattr(self, name):
                parts.append(f"{name.replace('_', ' ')} {getattr(self, name)}")
        if self.skipped_bytes:
            parts.append(f"{self.skipped_bytes} bytes outside frames")
        return ", ".join(parts)


@dataclass(frozen=True, eq=False)
class LD2450Frame:
    """One frame: ``index`` counts the frames since the first one found (kept, dropped or
    lost: see :class:`LD2450Parser`); ``slots`` (n,) the target slots 0-2 that hold a
    target; ``targets`` (n, 4) x, y (m, module frame), speed (m/s), distance gate (m)."""

    index: int
    slots: np.ndarray
    targets: np.ndarray


def parse_frame(
    frame: bytes, index: int = 0, stats: LD2450Stats | None = None
) -> LD2450Frame | None:
    """A 30-byte frame (header and footer included), or None when its footer is wrong."""
    if len(frame) != FRAME_LEN or frame[:4] != HEADER or frame[-2:] != FOOTER:
        if stats is not None:
            stats.bad_footer += 1
        return None
    raw = np.frombuffer(frame, dtype="<u2", count=4 * N_TARGETS, offset=4).reshape(N_TARGETS, 4)
    x, y, v = (decode_sign_magnitude(raw[:, k]) for k in range(3))
    present = (x != 0) | (y != 0)
    ok = (
        present
        & (y > 0)
        & (np.hypot(x, y) <= MAX_RANGE_M * 1000)
        & (np.abs(v) <= MAX_SPEED_MPS * 100)
    )
    if stats is not None:
        stats.bad_targets += int((present & ~ok).sum())
    slots = np.flatnonzero(ok)
    targets = np.column_stack([x[ok] / 1000.0, y[ok] / 1000.0, v[ok] / 100.0, raw[ok, 3] / 1000.0])
    return LD2450Frame(index, slots, targets)


#: The longest command acknowledgement kept whole across chunks (the module's are < 40 bytes).
MAX_ACK = 256


def _unfinished(buf: bytearray) -> int:
    """How many bytes at the end of ``buf`` may begin a frame or an acknowledgement that the
    next chunk completes: kept, so that the acknowledgement's bytes are told from lost
    frames' however the stream is cut."""
    keep = 0
    for mark in (HEADER, ACK_HEADER):  # the marker's first bytes may end the chunk
        for n in range(len(mark) - 1, 0, -1):
            if buf.endswith(mark[:n]):
                keep = max(keep, n)
                break
    i = buf.rfind(ACK_HEADER, max(0, len(buf) - MAX_ACK))
    if i >= 0:
        whole = i + 6 <= len(buf) and (
            i + 6 + int.from_bytes(buf[i + 4 : i + 6], "little") + len(ACK_FOOTER) <= len(buf)
        )
        if not whole:
            keep = max(keep, len(buf) - i)
    return keep


@dataclass
class LD2450Parser:
    """Frames from a byte stream, fed in chunks of any size (:meth:`feed`).

    The module sends its 30-byte frames back to back, so a frame's index is counted from
    its place in the stream: a stretch of bytes between two frames long enough to hold
    frames (a header garbled or cut off) counts as that many frames lost, and the indices,
    hence a capture's times, stay right after it."""

    stats: LD2450Stats | None = None

    def __post_init__(self) -> None:
        if self.stats is None:
            self.stats = LD2450Stats()
        self._buf = bytearray()
        self._offset = 0  # position of _buf[0] in the stream
        self._last: tuple[int, int] | None = None  # (index, offset) of the last frame
        self._acked = 0  # bytes of acknowledgements since the last frame

    def _drop(self, n: int) -> None:
        del self._buf[:n]
        self._offset += n

    def _skip(self, n: int) -> None:
        """Drop ``n`` bytes outside frames, counting the acknowledgements among them (their
        bytes are no frames' in the frame count)."""
        junk = bytes(self._buf[:n])
        i = junk.find(ACK_HEADER)
        while i >= 0 and i + 6 <= n:
            end = i + 6 + int.from_bytes(junk[i + 4 : i + 6], "little") + len(ACK_FOOTER)
            if end <= n and junk[end - len(ACK_FOOTER) : end] == ACK_FOOTER:
                self.stats.acks += 1
                self._acked += end - i
                i = junk.find(ACK_HEADER, end)
            else:
                i = junk.find(ACK_HEADER, i + 1)
        self.stats.skipped_bytes += n
        self._drop(n)

    def feed(self, data: bytes) -> list[LD2450Frame]:
        buf = self._buf
        buf += data
        out: list[LD2450Frame] = []
        st = self.stats
        while True:
            k = buf.find(HEADER)
            if k < 0:
                self._skip(len(buf) - _unfinished(buf))
                return out
            if k:
                self._skip(k)
            if len(buf) < FRAME_LEN:
                return out
            st.frames += 1
            if self._last is None:
                index = 0
            else:
                gap = self._offset - self._last[1] - self._acked
                step = max(1, round(gap / FRAME_LEN))
                st.lost += step - 1
                index = self._last[0] + step
            self._acked = 0
            f = parse_frame(bytes(buf[:FRAME_LEN]), index, st)
            if f is None:  # resynchronise after the header: a frame may start inside
                st.skipped_bytes += len(HEADER)
                self._last = (index, self._offset)
                self._drop(len(HEADER))
                continue
            st.kept += 1
            out.append(f)
            self._last = (index, self._offset)
            self._drop(FRAME_LEN)

    def close(self) -> list[LD2450Frame]:
        """The end of the stream: what is left cannot be a whole frame."""
        self._skip(len(self._buf))
        return []


def read_ld2450(
    path: str | Path, stats: LD2450Stats | None = None, chunk: int = 1 << 16
) -> Iterator[LD2450Frame]:
    """The frames of a capture of the module's UART (the bytes as they came)."""
    parser = LD2450Parser(stats=stats)
    with open(path, "rb") as fh:
        while data := fh.read(chunk):
            yield from parser.feed(data)
    yield from parser.close()


def ld2450_messages(
    frames: Iterable[LD2450Frame],
    radar: str,
    *,
    frame_period_s: float | None = FRAME_PERIOD_S,
    clock: Callable[[], float] | None = None,
    t0: float = 0.0,
    mirror_x: bool = False,
) -> Iterator[RadarMessage]:
    """A message of points per frame (one point ``[x, y, 0, speed, 0]`` per target):
    ``t = t0 + index * frame_period_s``, or with ``clock`` (live) ``t = clock()`` as each
    frame completes (a capture's times come from the frame index, which counts lost frames
    from the bytes between frames, so they hold as long as no byte was dropped)."""
    if clock is None and not (
        frame_period_s is not None and math.isfinite(frame_period_s) and frame_period_s > 0
    ):
        raise ValueError("frame_period_s must be a positive number of seconds (or give clock)")
    sx = -1.0 if mirror_x else 1.0
    for f in frames:
        t = clock() if clock is not None else t0 + f.index * frame_period_s
        g = f.targets
        pts = np.zeros((len(g), 5))
        pts[:, 0], pts[:, 1], pts[:, 3] = sx * g[:, 0], g[:, 1], g[:, 2]
        yield RadarMessage(radar, t, frame=f.index, points=pts)
