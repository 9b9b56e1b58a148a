"""Fast decoding of radar messages: the messages of :func:`~.recording.parse_message`, sooner.

msgspec's typed JSON decoder reads a message into its fields with their types and the JSON
grammar checked in C, and keeps each track's state and covariance as their raw text. The
numbers of a batch of messages are then read at once: the raw texts joined, their shape
checked in one comparison (what is left of ``[1.0, 2.5, ...]`` without its digits must be
``[,,,]``, and ``[[,,,],[,,,],[,,,],[,,,]]`` for a covariance), and one typed decode of
every number into an array. What :func:`parse_message` checks per track (finite numbers,
ids in the 64-bit range and unique in their message, a symmetric positive semi-definite
covariance) is checked once per batch.

A message the fast path cannot take as it is (a field it does not know, a wrong type or
shape, NaN or Infinity, a covariance that is not PSD, ...) goes to :func:`parse_message`,
which either names what is wrong and where, exactly as without this module, or takes it
(e.g. keeps its extra fields for round trips): the fast path only skips work for messages
the full check passes unchanged, and the tests hold the two to the same messages, bit for
bit.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence

import msgspec
import numpy as np

from oracle_radar.filters import linalg
from oracle_radar.io.errors import FormatError
from oracle_radar.io.recording import RadarMessage, parse_message, point_rows


class _Track(msgspec.Struct, forbid_unknown_fields=True):
    id: int
    state: msgspec.Raw
    cov: msgspec.Raw


class _Message(msgspec.Struct, forbid_unknown_fields=True):
    radar: str
    t: float
    frame: int | None = None
    tracks: list[_Track] | msgspec.UnsetType = msgspec.UNSET
    points: list[list[float]] | msgspec.UnsetType = msgspec.UNSET
    rx: float | None = None


_DECODER = msgspec.json.Decoder(_Message)
_NUMBERS = msgspec.json.Decoder(list[float])
_FAST_ERRORS = (msgspec.ValidationError, msgspec.DecodeError)
#: what is left of a track's state and covariance without their numbers and blanks
_NUMBER_CHARS = b"0123456789.eE+- \t\r\n"
_SHAPE = b"[,,,]|[[,,,],[,,,],[,,,],[,,,]]"
#: the raw texts joined with "|" become one JSON list of numbers
_TO_LIST = bytes.maketrans(b"[]|", b"  ,")
#: what parse_message checks with is_psd (its default tolerance)
_PSD_TOL = 1e-9
_INT64 = 2**63
_UNSET = msgspec.UNSET


def _numbers(tracks: list[_Track]) -> np.ndarray | None:
    """(n, 20): each track's state and covariance, or None where one is not 4 numbers and
    4 rows of 4 numbers (the raw texts joined once: their shape checked by what is left
    without the numbers, then every number read by one typed decode)."""
    joined = b"|".join([part for tr in tracks for part in (tr.state, tr.cov)])
    if joined.translate(None, _NUMBER_CHARS) != b"|".join([_SHAPE] * len(tracks)):
        return None
    try:
        a = np.array(_NUMBERS.decode(b"[" + joined.translate(_TO_LIST) + b"]"), dtype=float)
    except _FAST_ERRORS:  # e.g. a number beyond the float range
        return None
    return a.reshape(len(tracks), 20)


def _track_arrays(
    tracks: list[_Track],
) -> tuple[list, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The ids (a list and an array), states, covariances of a batch's tracks and which
    tracks passed the checks (an id in the 64-bit range, shape, numbers, finite, PSD)."""
    n = len(tracks)
    id_list = [tr.id for tr in tracks]
    good = np.ones(n, dtype=bool)
    try:
        ids = np.array(id_list, dtype=np.int64)
    except OverflowError:  # an id beyond the 64-bit range: the full check names it
        good = np.array([-_INT64 <= i < _INT64 for i in id_list])
        ids = np.array([i if g else 0 for i, g in zip(id_list, good, strict=True)], np.int64)
    flat = _numbers(tracks)
    if flat is None:  # find the tracks that spoil the batch (the rare path)
        flat = np.zeros((n, 20))
        for i, tr in enumerate(tracks):
            one = _numbers([tr])
            if one is None:
                good[i] = False
            else:
                flat[i] = one[0]
    states = np.ascontiguousarray(flat[:, :4])
    covs = np.ascontiguousarray(flat[:, 4:]).reshape(n, 4, 4)
    good &= np.isfinite(flat).all(axis=1) & linalg.psd_mask(covs, _PSD_TOL)
    for a in (ids, states, covs):
        a.setflags(write=False)
    return id_list, ids, states, covs, good


_NO_IDS = np.zeros(0, dtype=np.int64)
_NO_STATES = np.zeros((0, 4))
_NO_COVS = np.zeros((0, 4, 4))
for _a in (_NO_IDS, _NO_STATES, _NO_COVS):
    _a.setflags(write=False)


def _slow(
    raw: bytes | str, source: str, line: int | None, drop_bad_tracks: bool = False
) -> RadarMessage | FormatError:
    """The full check of one message: its message, or the error naming what and where."""
    where = {"source": source, "line": line}
    try:
        if isinstance(raw, bytes):
            try:
                raw = raw.decode("utf-8")
            except UnicodeDecodeError as exc:
                return FormatError(f"not UTF-8 text ({exc.reason} at byte {exc.start})", **where)
        try:
            obj = json.loads(raw)
        except json.JSONDecodeError as exc:
            return FormatError(f"invalid JSON ({exc.msg} at column {exc.colno})", **where)
        except RecursionError:
            return FormatError("invalid JSON (nested too deep)", **where)
        except ValueError as exc:  # e.g. an integer of thousands of digits
            return FormatError(f"invalid JSON ({exc})", **where)
        return parse_message(obj, source=source, line=line, drop_bad_tracks=drop_bad_tracks)
    except FormatError as err:
        return err


def _points(pts: list[list[float]]) -> np.ndarray | None:
    """The (k, 5) rows as parse_message makes them, or None where it names an error."""
    try:
        return point_rows(pts, {})
    except FormatError:
        return None


def decode_batch(
    raws: Sequence[bytes | str],
    *,
    source: str = "<message>",
    lines: Sequence[int | None] | None = None,
    drop_bad_tracks: bool = False,
) -> list[RadarMessage | FormatError]:
    """Each raw JSON message decoded: its :class:`RadarMessage`, or the :class:`FormatError`
    that :func:`parse_message` (after ``json.loads``) gives it, in the order given.
    ``lines``: each one's line number for the error messages; ``drop_bad_tracks`` as
    :func:`parse_message`'s."""
    n = len(raws)
    lines = [None] * n if lines is None else lines
    out: list[RadarMessage | FormatError | None] = [None] * n
    fast: list[tuple[int, _Message]] = []
    for i, raw in enumerate(raws):
        try:
            fast.append((i, _DECODER.decode(raw)))
        except _FAST_ERRORS:
            out[i] = _slow(raw, source, lines[i], drop_bad_tracks)
    tracks = [tr for _, m in fast if m.tracks is not _UNSET for tr in m.tracks]
    bad_before = None  # (None: every track passed)
    if tracks:
        id_list, ids, states, covs, good = _track_arrays(tracks)
        if not good.all():
            bad_before = np.concatenate([[0], np.cumsum(~good)]).tolist()
    k = 0
    for i, m in fast:
        ok = bool(m.radar) and math.isfinite(m.t) and (m.rx is None or math.isfinite(m.rx))
        track_ids = st = cv = pts = None
        if m.tracks is not _UNSET:
            j = k + len(m.tracks)
            if j > k:
                ok = (
                    ok
                    and (bad_before is None or bad_before[j] == bad_before[k])
                    and (j - k == 1 or len(set(id_list[k:j])) == j - k)
                )
                if ok:
                    track_ids, st, cv = ids[k:j], states[k:j], covs[k:j]
            else:
                track_ids, st, cv = _NO_IDS, _NO_STATES, _NO_COVS
            k = j
        elif m.points is _UNSET:
            ok = False  # neither tracks nor points: the full check says so
        if ok and m.points is not _UNSET:
            pts = _points(m.points)
            ok = pts is not None
        if not ok:
            out[i] = _slow(raws[i], source, lines[i], drop_bad_tracks)
            continue
        out[i] = RadarMessage._checked_by_decoder(
            m.radar, m.t, m.frame, track_ids, st, cv, pts, m.rx
        )
    return out  # type: ignore[return-value]


def decode_message(
    raw: bytes | str, *, source: str = "<message>", drop_bad_tracks: bool = False
) -> RadarMessage:
    """One message (e.g. an MQTT payload); raises its :class:`FormatError`."""
    got = decode_batch([raw], source=source, drop_bad_tracks=drop_bad_tracks)[0]
    if isinstance(got, FormatError):
        raise got
    return got
