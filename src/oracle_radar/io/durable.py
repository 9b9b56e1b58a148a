"""Files a live process writes as it goes, readable up to the last flush after any crash.

:class:`LineWriter` collects text lines and writes them out at most every ``every_s``
seconds (and at :meth:`~LineWriter.close`). A ``.gz`` file is written as one complete gzip
member per flush (RFC 1952 allows many; :mod:`gzip`, ``zcat`` and :func:`oracle_radar.io.
iter_recording` read them as one stream), so a process killed with ``kill -9`` leaves a
file whose every flushed line is readable, instead of a gzip stream without its end.
"""

from __future__ import annotations

import gzip
import time
from collections.abc import Callable
from pathlib import Path


class LineWriter:
    """Append text lines to ``path`` (created, or truncated), flushed every ``every_s``."""

    def __init__(
        self,
        path: str | Path,
        *,
        every_s: float = 1.0,
        newline: str = "\n",
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.path = Path(path)
        self.newline = newline
        self.gz = self.path.suffix == ".gz"
        self.every_s, self.clock = every_s, clock
        self._fh = open(self.path, "wb")
        self._lines: list[str] = []
        self._last = clock()
        self.flushes = 0
        self.lines = 0

    def write(self, line: str) -> None:
        """One line (without its newline); flushed if ``every_s`` has passed."""
        self._lines.append(line)
        self.lines += 1
        if self.clock() - self._last >= self.every_s:
            self.flush()

    def flush(self) -> None:
        """Write out every line so far (one gzip member for a ``.gz``)."""
        self._last = self.clock()
        if not self._lines or self._fh is None:
            return
        data = (self.newline.join(self._lines) + self.newline).encode("utf-8")
        self._lines = []
        self._fh.write(gzip.compress(data, compresslevel=6, mtime=0) if self.gz else data)
        self._fh.flush()
        self.flushes += 1

    def tick(self) -> None:
        """Flush if ``every_s`` has passed since the last flush (call it between writes)."""
        if self.clock() - self._last >= self.every_s:
            self.flush()

    def close(self) -> None:
        if self._fh is None:
            return
        self.flush()
        self._fh.close()
        self._fh = None


class FusedWriter:
    """A fused-tracks CSV (``t,track_id,x,y,vx,vy``, formats.md) written slot by slot as a
    live service fuses, byte for byte what :func:`~oracle_radar.io.tables.write_fused`
    writes of the same slots at the end."""

    def __init__(self, path: str | Path, *, every_s: float = 1.0, decimals: int = 4) -> None:
        from oracle_radar.io.tables import FUSED_HEADER

        self.decimals = decimals
        self.out = LineWriter(path, every_s=every_s, newline="\r\n")  # (csv's line ending)
        self.out.write(",".join(FUSED_HEADER))
        self.rows = 0

    def slot(self, t: float, ids, states) -> None:
        d = self.decimals
        for i, x in zip(ids, states, strict=True):
            self.out.write(f"{t:.6f},{int(i)},{x[0]:.{d}f},{x[1]:.{d}f},{x[2]:.{d}f},{x[3]:.{d}f}")
            self.rows += 1
        self.out.tick()

    def tick(self) -> None:
        self.out.tick()

    def close(self) -> None:
        self.out.close()
