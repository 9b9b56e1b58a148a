"""CSV tables of positions over time: ground truth (``t,person,x,y``) and fused tracks
(``t,track_id,x,y,vx,vy``)."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oracle_radar.io.errors import FormatError

TRUTH_HEADER = ("t", "person", "x", "y")
FUSED_HEADER = ("t", "track_id", "x", "y", "vx", "vy")


@dataclass(frozen=True, eq=False)
class TrackTable:
    """Rows of (time, id, position[, velocity]), sorted by time.

    Attributes
    ----------
    t : (n,) times (s).  ids : (n,) integer ids.  xy : (n, 2) positions (m).
    v : (n, 2) velocities (m/s), or None for truth.
    """

    t: np.ndarray
    ids: np.ndarray
    xy: np.ndarray
    v: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.t)

    @classmethod
    def empty(cls, with_velocity: bool = False) -> TrackTable:
        return cls(
            np.zeros(0),
            np.zeros(0, dtype=np.int64),
            np.zeros((0, 2)),
            np.zeros((0, 2)) if with_velocity else None,
        )

    def sorted(self) -> TrackTable:
        o = np.lexsort((self.ids, self.t))
        return TrackTable(self.t[o], self.ids[o], self.xy[o], None if self.v is None else self.v[o])

    def frames(self) -> list[tuple[float, np.ndarray, np.ndarray]]:
        """Group rows by time: a list of ``(t, ids, xy)``."""
        if len(self) == 0:
            return []
        s = self.sorted()
        cut = np.flatnonzero(np.diff(s.t) != 0) + 1
        starts = np.r_[0, cut]
        ends = np.r_[cut, len(s)]
        return [(float(s.t[a]), s.ids[a:b], s.xy[a:b]) for a, b in zip(starts, ends, strict=True)]


def _read_csv(path: Path, header: tuple[str, ...], int_col: str) -> list[list[float]]:
    src = str(path)
    try:
        fh = open(path, newline="", encoding="utf-8")
    except OSError as exc:
        raise FormatError(f"cannot open: {exc.strerror or exc}", source=src) from None
    rows: list[list[float]] = []
    with fh:
        reader = csv.reader(fh)
        try:
            head = next(reader)
        except StopIteration:
            raise FormatError(
                "empty file, expected header " + ",".join(header), source=src, line=1
            ) from None
        head = [h.strip() for h in head]
        missing = [h for h in header if h not in head]
        if missing:
            raise FormatError(
                f"header lacks column(s) {', '.join(missing)}; expected " + ",".join(header),
                source=src,
                line=1,
            )
        idx = [head.index(h) for h in header]
        for lineno, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            vals: list[float] = []
            for name, i in zip(header, idx, strict=True):
                if i >= len(row):
                    raise FormatError("missing value", source=src, line=lineno, field=name)
                cell = row[i].strip()
                try:
                    v = float(cell)
                except ValueError:
                    raise FormatError(
                        f"not a number: {cell!r}", source=src, line=lineno, field=name
                    ) from None
                if not math.isfinite(v):
                    raise FormatError(
                        f"not a finite number: {cell!r}", source=src, line=lineno, field=name
                    )
                if name == int_col and v != int(v):
                    raise FormatError(
                        f"not an integer: {cell!r}", source=src, line=lineno, field=name
                    )
                vals.append(v)
            rows.append(vals)
    return rows


def read_truth(path: str | Path) -> TrackTable:
    """Read a ground-truth CSV (``t,person,x,y``)."""
    rows = _read_csv(Path(path), TRUTH_HEADER, "person")
    if not rows:
        return TrackTable.empty()
    a = np.array(rows)
    return TrackTable(a[:, 0], a[:, 1].astype(np.int64), a[:, 2:4]).sorted()


def read_fused(path: str | Path) -> TrackTable:
    """Read a fused-tracks CSV (``t,track_id,x,y,vx,vy``)."""
    rows = _read_csv(Path(path), FUSED_HEADER, "track_id")
    if not rows:
        return TrackTable.empty(with_velocity=True)
    a = np.array(rows)
    return TrackTable(a[:, 0], a[:, 1].astype(np.int64), a[:, 2:4], a[:, 4:6]).sorted()


def _write(path: Path, header: tuple[str, ...], table: TrackTable, decimals: int) -> None:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for i in range(len(table)):
            row = [f"{table.t[i]:.6f}", str(int(table.ids[i]))]
            row += [f"{v:.{decimals}f}" for v in table.xy[i]]
            if len(header) == 6:
                vel = table.v[i] if table.v is not None else (0.0, 0.0)
                row += [f"{v:.{decimals}f}" for v in vel]
            w.writerow(row)


def write_truth(path: str | Path, table: TrackTable, decimals: int = 4) -> None:
    _write(Path(path), TRUTH_HEADER, table, decimals)


def write_fused(path: str | Path, table: TrackTable, decimals: int = 4) -> None:
    _write(Path(path), FUSED_HEADER, table, decimals)


ZONES_HEADER = ("t", "zone", "count")


def zone_count_rows(site, slots):
    """``(t, zone, count)`` for every zone in every slot: the reported tracks inside it."""
    for s in slots:
        counts = site.counts(s.states[:, :2])
        for zone in site.zones:
            yield s.t, zone, counts[zone]


def write_zone_counts(path: str | Path, site, slots) -> int:
    """The zone-counts CSV (formats.md: ``t,zone,count``, one row per zone per slot, 0
    included); returns the number of rows."""
    n = 0
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(ZONES_HEADER)
        for t, zone, count in zone_count_rows(site, slots):
            w.writerow([f"{t:.6f}", zone, count])
            n += 1
    return n
