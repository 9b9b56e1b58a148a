"""TI mmWave UART frames (the People Tracking demos' data port) as radar messages.

A radar running TI's 3D People Tracking firmware sends, per frame, on its data UART
(little-endian)::

    magic 02 01 04 03 06 05 08 07
    uint32 version, totalPacketLen, platform, frameNumber, timeCpuCycles,
           numDetectedObj, numTLVs, subFrameNumber            (40 bytes with the magic)
    numTLVs x (uint32 type, uint32 payload length, payload)

``totalPacketLen`` counts the whole frame, header included (padded to 32 bytes). The TLVs
read here:

- 1020, compressed spherical point cloud: five float32 units (elevation, azimuth, doppler,
  range, snr), then per point int8 elevation, int8 azimuth, int16 doppler, uint16 range,
  uint16 snr, each times its unit (rad, rad, m/s, m, linear);
- 1010, target list: per target uint32 tid, float32 position, velocity, acceleration (x, y,
  z each), ``ec[16]``, gating gain, confidence (112 bytes). ``ec`` is the tracker's *inverse*
  gating covariance in (range, azimuth, elevation, doppler), not a state covariance, so
  the messages carry a covariance of their own (``pos_std_m``, ``vel_std_mps``);
- 1011 (target index), 1012 (target height), 1021 (presence) are recognised and skipped,
  other types with a length inside the frame too (counted);
- the mmWave SDK's out-of-box demo (the same frame header): TLV 1, detected points
  (float32 x, y, z, radial velocity), with TLV 7's snr (int16, 0.1 dB); no targets.

Real captures are damaged (bytes lost on the UART, zeroed or garbled runs). The parser
(:class:`TIParser`, fed bytes as they come, from a file or a serial port) resynchronises on
the magic word and never raises on data:

- a frame cut short by the next magic word or by the end of the data is dropped
  (``truncated``); so is a header that cannot be a frame (``bad_header``);
- inside a frame, the TLVs are read until the first one that is zeroed, of impossible
  length or runs past the frame (``damaged``); those before it are kept. A point cloud
  whose tail is a zeroed run (points of zero range and SNR, which no detection has) keeps
  the points before it (``points_cut``); a target list with a zeroed or garbled record is
  lost as a whole. The target list is
  *unknown* in a damaged frame unless it was read, or the bytes left after the damage are too
  few to hold one target: a frame with no target list is a frame in which nobody is
  tracked, but only if the list cannot have been lost;
- frame numbers must increase; a frame whose number is not above the last kept one, or
  jumps more than ``max_skip`` frames ahead (a garbled header), is dropped
  (``bad_number``) unless three frames in a row agree on the new numbering (a restart of
  the radar, or a long gap), which is then followed.

TI's tracker reuses a target id once its target is gone; :func:`ti_messages` gives each
target a fresh id whenever its TI id reappears after a frame without it, so ids are unique
over the recording as the recording format requires.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from oracle_radar.io.errors import FormatError
from oracle_radar.io.recording import RadarMessage

MAGIC = bytes.fromhex("0201040306050807")
_HEADER = struct.Struct("<8I")  # after the magic
HEADER_LEN = len(MAGIC) + _HEADER.size  # 40
_TLV = struct.Struct("<2I")
#: A frame longer than this is a garbled header (the demo's largest frames are a few kB).
MAX_PACKET = 1 << 16
MAX_TLVS = 64

TLV_POINTS = 1020
TLV_TARGETS = 1010
TLV_TARGET_INDEX = 1011
TLV_TARGET_HEIGHT = 1012
TLV_PRESENCE = 1021
#: The mmWave SDK's out-of-box demo (IWR1843, IWR6843 without tracking firmware): detected
#: points as float32 x, y, z, radial velocity, and their side info, int16 snr and noise in
#: 0.1 dB. Its other TLVs (profiles, heat maps, statistics: types 2-6, 8, 9) are skipped.
TLV_SDK_POINTS = 1
TLV_SDK_SIDE_INFO = 7
_KNOWN = (
    TLV_POINTS,
    TLV_TARGETS,
    TLV_TARGET_INDEX,
    TLV_TARGET_HEIGHT,
    TLV_PRESENCE,
    TLV_SDK_POINTS,
    TLV_SDK_SIDE_INFO,
    *range(2, 7),
    8,
    9,
)

_POINT_UNITS = struct.Struct("<5f")
_POINT = np.dtype(
    [("el", "i1"), ("az", "i1"), ("doppler", "<i2"), ("range", "<u2"), ("snr", "<u2")]
)
TARGET_BYTES = 112
MAX_TARGET_ID = 250  # TI's tracker numbers its targets 0-249
_TARGET = np.dtype([("tid", "<u4"), ("f", "<f4", (27,))])


@dataclass
class TIStats:
    """What a :class:`TIParser` saw: frames read and kept, and what it dropped or cut."""

    frames: int = 0  # frames whose packet was whole (kept, or dropped for their number)
    kept: int = 0
    truncated: int = 0  # cut by the next magic word or the end of the data
    bad_header: int = 0  # a header that cannot be a frame
    bad_number: int = 0  # a frame number out of order or far ahead
    damaged: int = 0  # kept frames with a zeroed or garbled TLV (read up to it)
    targets_unknown: int = 0  # ... of which the target list may have been lost
    points_unknown: int = 0  # ... of which the point cloud was lost
    points_cut: int = 0  # ... of which the point cloud ends in a zeroed run (kept before it)
    unknown_tlvs: int = 0  # TLVs of other types, skipped
    skipped_bytes: int = 0  # bytes outside any frame
    restarts: int = 0  # new numberings followed
    untracked: int = 0  # frames of the out-of-box demo (points, no tracker)

    def summary(self) -> str:
        parts = [f"{self.kept} of {self.frames} frames kept"]
        for name in ("truncated", "bad_header", "bad_number", "damaged", "unknown_tlvs"):
            if getattr(self, name):
                parts.append(f"{name.replace('_', ' ')} {getattr(self, name)}")
        if self.damaged:
            parts.append(
                f"target list lost in {self.targets_unknown}, points lost in "
                f"{self.points_unknown} and cut short in {self.points_cut}"
            )
        if self.skipped_bytes:
            parts.append(f"{self.skipped_bytes} bytes outside frames")
        if self.restarts:
            parts.append(f"restarts {self.restarts}")
        if self.untracked:
            parts.append(f"{self.untracked} frames without a tracker (out-of-box demo)")
        return ", ".join(parts)


@dataclass(frozen=True, eq=False)
class TIFrame:
    """One frame off the data port, in the radar's antenna frame (TI's: y along boresight).

    points : (k, 5) ``[x, y, z, doppler, snr]`` (m, m/s, linear), or None when lost.
    target_ids : (n,) TI's target ids, or None when the target list may have been lost.
    targets : (n, 9) position, velocity, acceleration (x, y, z each).
    ec : (n, 4, 4) TI's inverse gating covariance (range, azimuth, elevation, doppler).
    confidence : (n,) TI's confidence level.
    damaged : a TLV of the frame was zeroed or garbled.
    """

    frame: int
    n_detected: int
    points: np.ndarray | None
    target_ids: np.ndarray | None
    targets: np.ndarray | None
    ec: np.ndarray | None
    confidence: np.ndarray | None
    damaged: bool = False


#: No TI radar reports a point further than this, or this fast: a cloud whose units put its
#: points there is garbled (a 1020 TLV with a range unit of 1e20 puts them 1e24 m away).
MAX_POINT_RANGE_M = 300.0
MAX_POINT_SPEED_MPS = 100.0


def _points(payload: bytes, n_detected: int) -> tuple[np.ndarray | None, bool]:
    """The point cloud of a 1020 TLV (None when it cannot be one), and whether it is whole.
    A detection has a range and an SNR above zero; from the first point without them on,
    the cloud is a zeroed run (the points before it are kept)."""
    n, rest = divmod(len(payload) - _POINT_UNITS.size, _POINT.itemsize)
    if n < 0 or rest or n != n_detected:
        return None, False
    units = np.array(_POINT_UNITS.unpack_from(payload), dtype=float)
    if not (np.isfinite(units).all() and (units > 0).all()):
        return None, False
    p = np.frombuffer(payload, dtype=_POINT, offset=_POINT_UNITS.size)
    bad = np.flatnonzero((p["range"] == 0) | (p["snr"] == 0))
    whole = len(bad) == 0
    if not whole:
        p = p[: bad[0]]
    el, az = p["el"] * units[0], p["az"] * units[1]
    r = p["range"] * units[3]
    dop = p["doppler"] * units[2]
    if len(p) and not (
        (np.abs(el) <= np.pi).all()
        and (np.abs(az) <= np.pi).all()
        and (r <= MAX_POINT_RANGE_M).all()
        and (np.abs(dop) <= MAX_POINT_SPEED_MPS).all()
    ):
        return None, False  # garbled units: angles past a half turn, points out of reach
    out = np.empty((len(p), 5))
    out[:, 0] = r * np.cos(el) * np.sin(az)
    out[:, 1] = r * np.cos(el) * np.cos(az)
    out[:, 2] = r * np.sin(el)
    out[:, 3] = dop
    out[:, 4] = p["snr"] * units[4]
    return out, whole


def _sdk_points(
    payload: bytes, side: bytes | None, n_detected: int
) -> tuple[np.ndarray | None, bool]:
    """The out-of-box demo's points (TLV 1, with the snr of TLV 7 in dB when it came, else
    0), and whether the cloud is whole: a point at the antenna (0, 0, 0) starts a zeroed run."""
    n, rest = divmod(len(payload), 16)
    if rest or n != n_detected:
        return None, False
    p = np.frombuffer(payload, dtype="<f4").reshape(n, 4).astype(float)
    snr = np.zeros(n)
    if side is not None and len(side) == 4 * n:
        snr = np.frombuffer(side, dtype="<i2").reshape(n, 2)[:, 0] * 0.1
    bad = np.flatnonzero(~np.isfinite(p).all(axis=1) | ~p[:, :3].any(axis=1))
    whole = len(bad) == 0
    k = n if whole else int(bad[0])
    return np.column_stack([p[:k], snr[:k]]), whole


def _targets(payload: bytes):
    """``(tid, targets (n, 9), ec (n, 4, 4), confidence)`` of a 1010 TLV, or None."""
    if len(payload) % TARGET_BYTES:
        return None
    t = np.frombuffer(payload, dtype=_TARGET)
    with np.errstate(invalid="ignore"):  # garbled bytes may be signalling NaNs
        f = t["f"].astype(float)
    tid = t["tid"].astype(np.int64)
    ec = f[:, 9:25].reshape(-1, 4, 4)
    # a zeroed or garbled record: the gating gain is configured (never 0), a person is not
    # 100 m away or as fast, ids are 0-249 and unique. (A new target's ec may still be 0.)
    ok = np.isfinite(f).all() and (f[:, 25] > 0).all() and (np.abs(f[:, :9]) <= 100).all()
    if not ok or (tid >= MAX_TARGET_ID).any() or len(np.unique(tid)) < len(tid):
        return None
    return tid, f[:, :9], ec, f[:, 26]


def parse_frame(packet: bytes, stats: TIStats | None = None) -> TIFrame | None:
    """One whole packet (magic to ``totalPacketLen``) as a :class:`TIFrame`; None when its
    header cannot be a frame. Damaged TLVs are handled as the module says."""
    stats = stats if stats is not None else TIStats()
    if len(packet) < HEADER_LEN or not packet.startswith(MAGIC):
        stats.bad_header += 1
        return None
    _, total, _, number, _, n_det, n_tlv, _ = _HEADER.unpack_from(packet, len(MAGIC))
    if total != len(packet) or n_tlv > MAX_TLVS:
        stats.bad_header += 1
        return None
    tlvs: dict[int, bytes] = {}
    o, damaged = HEADER_LEN, False
    for _ in range(n_tlv):
        if o + _TLV.size > total:
            damaged = True
            break
        kind, length = _TLV.unpack_from(packet, o)
        if kind == 0 or o + _TLV.size + length > total or kind in tlvs:
            damaged = True  # zeroed, runs past the frame, or a second copy
            break
        payload = packet[o + _TLV.size : o + _TLV.size + length]
        if kind in _KNOWN:
            tlvs[kind] = payload
        else:
            stats.unknown_tlvs += 1
        o += _TLV.size + length
    left = total - o  # bytes after the last TLV read (padding, or the damaged rest)

    points = None
    if TLV_POINTS in tlvs or TLV_SDK_POINTS in tlvs:
        if TLV_POINTS in tlvs:
            points, whole = _points(tlvs[TLV_POINTS], n_det)
        else:
            points, whole = _sdk_points(tlvs[TLV_SDK_POINTS], tlvs.get(TLV_SDK_SIDE_INFO), n_det)
        damaged |= not whole
        stats.points_cut += points is not None and not whole
    elif n_det == 0:
        points = np.zeros((0, 5))
    else:
        damaged = True  # the header counts points that no point cloud carries
    tgt = None
    untracked = TLV_SDK_POINTS in tlvs and TLV_TARGETS not in tlvs
    if untracked:
        stats.untracked += 1  # firmware without a tracker: no target list to speak of
    elif TLV_TARGETS in tlvs:
        tgt = _targets(tlvs[TLV_TARGETS])
        damaged |= tgt is None
    elif not damaged or left < _TLV.size + TARGET_BYTES:
        # no target list in a whole frame (or no room left for one): nobody is tracked
        tgt = (np.zeros(0, dtype=np.int64), np.zeros((0, 9)), np.zeros((0, 4, 4)), np.zeros(0))
    if damaged:
        stats.damaged += 1
        stats.targets_unknown += tgt is None and not untracked
        stats.points_unknown += points is None
    ids, targets, ec, conf = tgt if tgt is not None else (None, None, None, None)
    return TIFrame(number, n_det, points, ids, targets, ec, conf, damaged)


@dataclass
class TIParser:
    """An incremental parser of the data port's byte stream: :meth:`feed` bytes as they
    arrive (any chunking gives the same frames), :meth:`close` at the end."""

    max_skip: int = 1000
    stats: TIStats = field(default_factory=TIStats)

    def __post_init__(self) -> None:
        self._buf = bytearray()
        self._last: int | None = None
        self._run: tuple[int, int] = (-1, 0)  # (last number, length) of an out-of-order run

    def feed(self, data: bytes) -> list[TIFrame]:
        self._buf += data
        out: list[TIFrame] = []
        buf, st = self._buf, self.stats
        while True:
            i = buf.find(MAGIC)
            if i < 0:
                keep = min(len(buf), len(MAGIC) - 1)  # a magic word may straddle chunks
                st.skipped_bytes += len(buf) - keep
                del buf[: len(buf) - keep]
                break
            if i:
                st.skipped_bytes += i
                del buf[:i]
            if len(buf) < HEADER_LEN:
                break
            total = _HEADER.unpack_from(buf, len(MAGIC))[1]
            if not HEADER_LEN <= total <= MAX_PACKET:
                st.bad_header += 1
                del buf[: len(MAGIC)]
                continue
            cut = buf.find(MAGIC, len(MAGIC), total)
            if cut >= 0:  # the next frame starts inside this one: bytes were lost
                st.truncated += 1
                del buf[:cut]
                continue
            if len(buf) < total:
                break
            frame = parse_frame(bytes(buf[:total]), st)
            del buf[:total]
            if frame is not None and self._in_order(frame.frame):
                st.kept += 1
                out.append(frame)
        return out

    def _in_order(self, number: int) -> bool:
        self.stats.frames += 1
        last = self._last
        if last is None or last < number <= last + self.max_skip:
            self._last, self._run = number, (-1, 0)
            return True
        prev, n = self._run
        self._run = (number, n + 1 if number == prev + 1 else 1)
        if self._run[1] >= 3:  # three in a row agree: a restart or a long gap
            self.stats.restarts += 1
            self._last, self._run = number, (-1, 0)
            return True
        self.stats.bad_number += 1
        return False

    def close(self) -> list[TIFrame]:
        """The end of the data: a frame still incomplete is truncated."""
        if self._buf.startswith(MAGIC):
            self.stats.truncated += 1
        else:
            self.stats.skipped_bytes += len(self._buf)
        self._buf.clear()
        return []


def read_ti(
    path: str | Path, *, chunk: int = 1 << 16, stats: TIStats | None = None
) -> Iterator[TIFrame]:
    """The frames of a capture of the data port, streamed; ``stats`` collects the counts.
    A file that cannot be opened is a :class:`FormatError` here, before any frame."""
    parser = TIParser(stats=stats if stats is not None else TIStats())
    try:
        fh = open(path, "rb")
    except OSError as exc:
        raise FormatError(f"cannot open: {exc.strerror or exc}", source=str(path)) from None
    return _stream(fh, parser, chunk)


def _stream(fh, parser: TIParser, chunk: int) -> Iterator[TIFrame]:
    with fh:
        while data := fh.read(chunk):
            yield from parser.feed(data)
    yield from parser.close()


@dataclass(frozen=True)
class TIConfig:
    """What a TI chirp configuration says about timing and mounting."""

    frame_period_s: float | None = None  # frameCfg's periodicity
    height_m: float | None = None  # sensorPosition
    elevation_tilt_deg: float | None = None  # sensorPosition (positive: tilted down)


def read_ti_config(path: str | Path) -> TIConfig:
    """``frameCfg`` and ``sensorPosition`` of a TI ``.cfg`` file (CLI commands, one a line;
    ``%`` starts a comment). ``sensorPosition`` is ``height azimuthTilt elevationTilt``
    (older demos) or ``x y height azimuthTilt elevationTilt`` (newer)."""
    period = height = tilt = None
    try:
        lines = Path(path).read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError as exc:
        raise FormatError(f"cannot open: {exc.strerror or exc}", source=str(path)) from None
    for k, line in enumerate(lines, 1):
        words = line.split("%", 1)[0].split()
        if not words or words[0] not in ("frameCfg", "sensorPosition"):
            continue
        try:
            vals = [float(w) for w in words[1:]]
        except ValueError:
            raise FormatError(
                f"not numbers: {line.strip()!r}", source=str(path), line=k, field=words[0]
            ) from None
        if words[0] == "frameCfg":
            if len(vals) < 5 or not vals[4] > 0:
                raise FormatError(
                    "no positive periodicity (5th value)", source=str(path), line=k, field=words[0]
                )
            period = vals[4] / 1000.0
        elif len(vals) in (3, 5):
            height, tilt = (vals[0], vals[2]) if len(vals) == 3 else (vals[2], vals[4])
        else:
            raise FormatError("expected 3 or 5 values", source=str(path), line=k, field=words[0])
    return TIConfig(period, height, tilt)


def ti_messages(
    frames: Iterable[TIFrame],
    radar: str,
    *,
    frame_period_s: float | None = None,
    clock: Callable[[], float] | None = None,
    t0: float = 0.0,
    elevation_tilt_deg: float = 0.0,
    tracks: bool = True,
    points: bool = True,
    pos_std_m: float = 0.1,
    vel_std_mps: float = 0.5,
    skipped: list[int] | None = None,
) -> Iterator[RadarMessage]:
    """Radar messages of TI frames: ``t = t0 + (frame - first frame) * frame_period_s``, or
    with ``clock`` (live, frames taken as they complete) ``t = clock()`` for each frame.

    With ``tracks``, a message per frame whose target list is known, with the targets as
    tracks (state ``[x, y, vx, vy]``, covariance ``diag(pos_std_m^2, pos_std_m^2,
    vel_std_mps^2, vel_std_mps^2)``) and, with ``points``, the frame's points when known.
    Without ``tracks``, a message of points per frame whose points are known (for the
    project's own tracker). Coordinates are levelled by ``elevation_tilt_deg`` (a radar
    tilted down by that much): y along the boresight's ground projection, z up, origin at
    the antenna. Frames left out are counted in ``skipped[0]``.
    """
    if clock is None and not (
        frame_period_s is not None and math.isfinite(frame_period_s) and frame_period_s > 0
    ):
        raise ValueError("frame_period_s must be a positive number of seconds (or give clock)")
    if not (tracks or points):
        raise ValueError("nothing to write: neither tracks nor points")
    a = math.radians(elevation_tilt_deg)
    ca, sa = math.cos(a), math.sin(a)
    var = np.array([pos_std_m**2, pos_std_m**2, vel_std_mps**2, vel_std_mps**2])
    first: int | None = None
    live: dict[int, int] = {}  # TI id -> our id, for the targets of the last known list
    next_id = 0
    for f in frames:
        if first is None:
            first = f.frame
        t = clock() if clock is not None else t0 + (f.frame - first) * frame_period_s
        pts = None
        if points and f.points is not None:
            p = f.points.copy()
            p[:, 1], p[:, 2] = (
                f.points[:, 1] * ca + f.points[:, 2] * sa,
                (f.points[:, 2] * ca - f.points[:, 1] * sa),
            )
            pts = p
        if not tracks:
            if pts is None:
                if skipped is not None:
                    skipped[0] += 1
                continue
            yield RadarMessage(radar, t, frame=f.frame, points=pts)
            continue
        if f.target_ids is None:
            if skipped is not None:
                skipped[0] += 1
            continue
        ids = []
        for tid in f.target_ids.tolist():
            if tid not in live:
                live[tid] = next_id
                next_id += 1
            ids.append(live[tid])
        live = {tid: live[tid] for tid in f.target_ids.tolist()}
        g = f.targets
        state = np.column_stack(
            [g[:, 0], g[:, 1] * ca + g[:, 2] * sa, g[:, 3], g[:, 4] * ca + g[:, 5] * sa]
        )
        covs = np.broadcast_to(np.diag(var), (len(ids), 4, 4)).copy()
        yield RadarMessage.with_tracks(radar, t, ids, state, covs, frame=f.frame, points=pts)
