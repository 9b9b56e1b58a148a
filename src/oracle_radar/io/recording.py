"""Radar messages (one radar frame) and recordings (JSON Lines of messages).

A message carries the radar's own tracks (``tracks``: id, state ``[x, y, vx, vy]``, 4x4
covariance) and/or its detected points (``points``: rows ``[x, y, z, doppler, snr]``), all
in the radar's own frame, stamped with the radar's clock ``t`` and optionally the fusion
center's arrival time ``rx``.
"""

from __future__ import annotations

import gzip
import io
import json
import math
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from oracle_radar.filters.covariance import is_psd
from oracle_radar.io.errors import FormatError

_EMPTY_IDS = np.zeros(0, dtype=np.int64)
_EMPTY_STATES = np.zeros((0, 4))
_EMPTY_COVS = np.zeros((0, 4, 4))


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class RadarMessage:
    """One radar frame.

    Attributes
    ----------
    radar : the radar's name.
    t : the radar's timestamp of the frame (s, its own clock).
    frame : frame counter, or None.
    track_ids : (n,) int64 ids of the radar's tracks, or None when the message has no
        ``tracks`` field (points only).
    states : (n, 4) track states ``[x, y, vx, vy]`` in the radar frame.
    covs : (n, 4, 4) track covariances.
    points : (k, 5) points ``[x, y, z, doppler, snr]``, or None when absent.
    rx : arrival time at the fusion center, or None.
    extra : optional fields kept for round trips (e.g. ``"source"``).
    """

    radar: str
    t: float
    frame: int | None = None
    track_ids: np.ndarray | None = None
    states: np.ndarray | None = None
    covs: np.ndarray | None = None
    points: np.ndarray | None = None
    rx: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # the fusion center's compiled loops index these arrays by the ids' count: a shape
        # that does not match would read out of bounds
        if self.track_ids is not None:
            n = np.shape(self.track_ids)
            if len(n) != 1:
                self._bad("track_ids", "(n,)", n)
            n = n[0]
            for name, want in (("states", (n, 4)), ("covs", (n, 4, 4))):
                got = None if getattr(self, name) is None else np.shape(getattr(self, name))
                if got != want:
                    self._bad(name, str(want), got)
        elif self.states is not None or self.covs is not None:
            raise ValueError(f"RadarMessage of {self.radar!r} at t={self.t}: states or covs "
                             "without track_ids")  # fmt: skip
        if self.points is not None:
            k = np.shape(self.points)
            if len(k) != 2 or k[1] < 4:
                self._bad("points", "(k, 5)", k)

    @classmethod
    def _checked_by_decoder(cls, radar, t, frame, track_ids, states, covs, points, rx):
        """A message whose fields :mod:`~oracle_radar.io.decode` built with the shapes that
        ``__post_init__`` checks (ids (n,), states (n, 4), covs (n, 4, 4), points (k, 5)),
        without checking them again (a fifth of a recording's reading time)."""
        msg = object.__new__(cls)
        msg.__dict__.update(
            radar=radar, t=t, frame=frame, track_ids=track_ids, states=states, covs=covs,
            points=points, rx=rx, extra={},
        )  # fmt: skip
        return msg

    def _bad(self, name: str, want: str, got) -> None:
        raise ValueError(
            f"RadarMessage of {self.radar!r} at t={self.t}: {name} has shape {got}, expected "
            f"{want} (n = the number of track ids)"
        )

    @property
    def has_tracks(self) -> bool:
        return self.track_ids is not None

    @property
    def n_tracks(self) -> int:
        return 0 if self.track_ids is None else len(self.track_ids)

    @classmethod
    def with_tracks(
        cls,
        radar: str,
        t: float,
        track_ids: Iterable[int] | np.ndarray,
        states: np.ndarray,
        covs: np.ndarray,
        **kw: Any,
    ) -> RadarMessage:
        ids = np.asarray(
            list(track_ids) if not isinstance(track_ids, np.ndarray) else track_ids, dtype=np.int64
        )
        st = np.asarray(states, dtype=float).reshape(len(ids), 4)
        cv = np.asarray(covs, dtype=float).reshape(len(ids), 4, 4)
        return cls(
            radar=radar,
            t=float(t),
            track_ids=_readonly(ids.copy()),
            states=_readonly(st.copy()),
            covs=_readonly(cv.copy()),
            **kw,
        )

    def stamped(self, rx: float | None) -> RadarMessage:
        """The message with arrival time ``rx`` (the same arrays: no shape to check again,
        a tenth of :meth:`replace`'s time)."""
        msg = object.__new__(type(self))
        msg.__dict__.update(self.__dict__, rx=rx)
        return msg

    def replace(self, **changes: Any) -> RadarMessage:
        from dataclasses import replace

        return replace(self, **changes)


# --------------------------------------------------------------------------- parsing


def _number(value: Any, fld: str, where: dict[str, Any]) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise FormatError(f"expected a number, got {type(value).__name__}", field=fld, **where)
    try:
        v = float(value)
    except OverflowError:  # an integer beyond the float range
        raise FormatError(
            "not a finite number: an integer beyond the float range", field=fld, **where
        ) from None
    if not math.isfinite(v):
        raise FormatError(f"not a finite number: {value!r}", field=fld, **where)
    return v


def _matrix(value: Any, shape: tuple[int, ...], fld: str, where: dict[str, Any]) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise FormatError(f"not a numeric array ({exc})", field=fld, **where) from None
    if a.shape != shape:
        raise FormatError(f"expected shape {list(shape)}, got {list(a.shape)}", field=fld, **where)
    if not np.isfinite(a).all():
        raise FormatError("contains NaN or infinite values", field=fld, **where)
    return a


def point_rows(pts: list, where: dict[str, Any]) -> np.ndarray:
    """A message's ``points`` list as its read-only (k, 5) array: shorter rows padded with
    zeros (z, doppler, snr), longer ones cut; raises :class:`FormatError` (``where``: its
    source and line) for rows that are not numeric, of unequal length, or not finite."""
    if not pts:
        return _readonly(np.zeros((0, 5)))
    try:
        points = np.asarray(pts, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise FormatError(
            "rows must be numeric and of equal length", field="points", **where
        ) from None
    if points.ndim != 2 or points.shape[1] < 2:
        raise FormatError(
            f"expected rows [x, y, z, doppler, snr], got shape {list(points.shape)}",
            field="points",
            **where,
        )
    if points.shape[1] < 5:  # tolerate shorter rows: pad z, doppler, snr with 0
        points = np.hstack([points, np.zeros((len(points), 5 - points.shape[1]))])
    points = points[:, :5]
    if not np.isfinite(points).all():
        bad = int(np.argwhere(~np.isfinite(points))[0, 0])
        raise FormatError("contains NaN or infinite values", field=f"points[{bad}]", **where)
    return _readonly(points)


def parse_message(
    obj: Any,
    *,
    source: str = "<message>",
    line: int | None = None,
    drop_bad_tracks: bool = False,
) -> RadarMessage:
    """Validate a decoded JSON object and build a :class:`RadarMessage`.

    Parameters
    ----------
    obj : the decoded JSON value.
    source, line : where it came from, for error messages.
    drop_bad_tracks : if True, a track whose state or covariance is malformed, non-finite or
        not symmetric PSD is dropped (the count goes to ``extra["dropped_tracks"]``) instead of
        failing the whole message. Structural errors always raise.

    Raises
    ------
    FormatError
        naming source, line and field.
    """
    where: dict[str, Any] = {"source": source, "line": line}
    if not isinstance(obj, dict):
        raise FormatError(f"a message must be a JSON object, got {type(obj).__name__}", **where)
    radar = obj.get("radar")
    if not isinstance(radar, str) or not radar:
        raise FormatError("required, a non-empty string", field="radar", **where)
    if "t" not in obj:
        raise FormatError("required", field="t", **where)
    t = _number(obj["t"], "t", where)
    frame = obj.get("frame")
    if frame is not None and (isinstance(frame, bool) or not isinstance(frame, int)):
        raise FormatError("expected an integer", field="frame", **where)
    rx = obj.get("rx")
    if rx is not None:
        rx = _number(rx, "rx", where)
    if "tracks" not in obj and "points" not in obj:
        raise FormatError("at least one of 'tracks' and 'points' is required", **where)

    track_ids = states = covs = None
    dropped = 0
    if "tracks" in obj:
        tracks = obj["tracks"]
        if not isinstance(tracks, list):
            raise FormatError("expected a list", field="tracks", **where)
        ids: list[int] = []
        seen: set[int] = set()
        st: list[np.ndarray] = []
        cv: list[np.ndarray] = []
        for i, tr in enumerate(tracks):
            f = f"tracks[{i}]"
            if not isinstance(tr, dict):
                raise FormatError("expected an object", field=f, **where)
            tid = tr.get("id")
            if isinstance(tid, bool) or not isinstance(tid, int):
                raise FormatError("required, an integer", field=f"{f}.id", **where)
            if not -(2**63) <= tid < 2**63:
                raise FormatError("out of the 64-bit integer range", field=f"{f}.id", **where)
            try:
                s = _matrix(tr.get("state"), (4,), f"{f}.state", where)
                c = _matrix(tr.get("cov"), (4, 4), f"{f}.cov", where)
                if not bool(is_psd(c)):
                    raise FormatError(
                        "not symmetric positive semi-definite", field=f"{f}.cov", **where
                    )
            except FormatError:
                if drop_bad_tracks:
                    dropped += 1
                    continue
                raise
            if tid in seen:  # (a set: the check's cost is linear in the tracks)
                raise FormatError(
                    f"duplicate track id {tid} in one message", field=f"{f}.id", **where
                )
            seen.add(tid)
            ids.append(tid)
            st.append(s)
            cv.append(c)
        track_ids = np.array(ids, dtype=np.int64) if ids else _EMPTY_IDS.copy()
        states = np.array(st) if st else _EMPTY_STATES.copy()
        covs = np.array(cv) if cv else _EMPTY_COVS.copy()
        for a in (track_ids, states, covs):
            _readonly(a)

    points = None
    if "points" in obj:
        pts = obj["points"]
        if not isinstance(pts, list):
            raise FormatError("expected a list of rows", field="points", **where)
        points = point_rows(pts, where)

    known = {"radar", "t", "frame", "tracks", "points", "rx"}
    extra = {k: v for k, v in obj.items() if k not in known}
    if dropped:
        extra["dropped_tracks"] = dropped
    return RadarMessage(
        radar=radar,
        t=t,
        frame=frame,
        track_ids=track_ids,
        states=states,
        covs=covs,
        points=points,
        rx=rx,
        extra=extra,
    )


def message_to_dict(msg: RadarMessage, *, point_decimals: int | None = None) -> dict[str, Any]:
    """The JSON object of a message (inverse of :func:`parse_message`)."""
    out: dict[str, Any] = {"radar": msg.radar, "t": msg.t}
    if msg.frame is not None:
        out["frame"] = int(msg.frame)
    if msg.track_ids is not None:
        out["tracks"] = [
            {"id": int(i), "state": s.tolist(), "cov": c.tolist()}
            for i, s, c in zip(msg.track_ids, msg.states, msg.covs, strict=True)
        ]
    if msg.points is not None:
        pts = msg.points if point_decimals is None else np.round(msg.points, point_decimals)
        out["points"] = pts.tolist()
    if msg.rx is not None:
        out["rx"] = msg.rx
    for k, v in msg.extra.items():
        if k != "dropped_tracks":
            out.setdefault(k, v)
    return out


# --------------------------------------------------------------------------- files


def median_frame_period(messages: Iterable[RadarMessage]) -> float:
    """The median interval between consecutive frames of each radar (s)."""
    last: dict[str, float] = {}
    gaps: list[float] = []
    for m in messages:
        if m.radar in last and m.t > last[m.radar]:
            gaps.append(m.t - last[m.radar])
        last[m.radar] = max(m.t, last.get(m.radar, -np.inf))
    return float(np.median(gaps)) if gaps else 1.0 / 15.0


def _open_text(path: Path, mode: str) -> IO[str]:
    if path.suffix == ".gz":
        return io.TextIOWrapper(gzip.open(path, mode + "b"), encoding="utf-8")
    return open(path, mode, encoding="utf-8")


def iter_recording(
    path: str | Path,
    *,
    radars: Iterable[str] | None = None,
    on_error: str = "raise",
    errors: list[FormatError] | None = None,
    batch: int = 512,
) -> Iterator[RadarMessage]:
    """Stream the messages of a recording (``.jsonl`` or ``.jsonl.gz``), ``batch`` lines at a
    time (:mod:`~oracle_radar.io.decode`: the messages and errors of :func:`parse_message`).

    Parameters
    ----------
    path : the recording.
    radars : if given, only messages of these radars are yielded.
    on_error : ``"raise"`` (default) stops at the first malformed line with a
        :class:`FormatError`; ``"skip"`` drops it and appends the error to ``errors``.
    """
    from oracle_radar.io.decode import decode_batch

    path = Path(path)
    keep = set(radars) if radars is not None else None
    if on_error not in ("raise", "skip"):
        raise ValueError("on_error must be 'raise' or 'skip'")
    try:
        fh = gzip.open(path, "rb") if path.suffix == ".gz" else open(path, "rb")
    except OSError as exc:
        raise FormatError(f"cannot open: {exc.strerror or exc}", source=str(path)) from None

    def emit(raws: list[bytes], nums: list[int]) -> Iterator[RadarMessage]:
        for got in decode_batch(raws, source=str(path), lines=nums):
            if isinstance(got, FormatError):
                if on_error == "raise":
                    raise got
                if errors is not None:
                    errors.append(got)
            elif keep is None or got.radar in keep:
                yield got

    with fh:
        lineno = 0
        raws: list[bytes] = []
        nums: list[int] = []
        unreadable = None
        while True:
            try:
                raw = fh.readline()
            except (OSError, EOFError, zlib.error) as exc:
                # (a cut or damaged .gz cannot be read past the damage)
                unreadable = FormatError(
                    f"unreadable from here on ({type(exc).__name__}: {exc})",
                    source=str(path),
                    line=lineno + 1,
                )
                break
            if not raw:
                break
            lineno += 1
            if not raw.strip():
                continue
            raws.append(raw)
            nums.append(lineno)
            if len(raws) >= batch:
                yield from emit(raws, nums)
                raws, nums = [], []
        yield from emit(raws, nums)
        if unreadable is not None:
            if on_error == "raise":
                raise unreadable
            if errors is not None:
                errors.append(unreadable)


def read_recording(path: str | Path, **kw: Any) -> list[RadarMessage]:
    """All messages of a recording, as a list (see :func:`iter_recording`)."""
    return list(iter_recording(path, **kw))


def write_recording(
    path: str | Path, messages: Iterable[RadarMessage], *, point_decimals: int | None = None
) -> int:
    """Write messages as JSON Lines (gzip if the name ends in ``.gz``); returns the count."""
    path = Path(path)
    n = 0
    with _open_text(path, "w") as fh:
        for msg in messages:
            fh.write(
                json.dumps(
                    message_to_dict(msg, point_decimals=point_decimals), separators=(",", ":")
                )
            )
            fh.write("\n")
            n += 1
    return n
