"""Would a columnar recording (Apache Parquet through pyarrow) read faster than JSON Lines?

The study behind the choice not to add one (docs/results.md, "A columnar recording:
measured, not adopted"). It needs pyarrow, which oracle-radar does not depend on::

    pip install pyarrow
    python tools/parquet_study.py [--duration 300] [--repeats 3]

The lab's recording (4 radars, 3 people walking freely, tracks only, as ``oracle bench
speed`` makes it) is written as JSON Lines and as Parquet (one row per track, a row with
``has`` false for a message with no tracks; no compression, zstd, snappy). Each is read, in a
fresh process that has imported what it needs, into what ``oracle fuse`` takes: the list of
checked :class:`~oracle_radar.io.recording.RadarMessage` (JSON Lines by ``read_recording``;
Parquet by ``pyarrow.parquet.ParquetFile(...).read()``, the columns' buffers as arrays, every
number checked finite and every covariance PSD in one batch, then one message per track
set; not ``read_table`` nor ``to_numpy``, which import pyarrow's dataset module and pandas
first, 0.3-0.5 s each here). Printed: the median
of the processes' own timings of the reading alone, for Parquet split into the first read
of the process (with pyarrow's start-up), a second one (the columns alone), and the whole
reading after that second one.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

PARQUET_READER = r"""
import sys, time, numpy as np, pyarrow.parquet as pq
from oracle_radar.io.recording import RadarMessage
from oracle_radar.filters import linalg
linalg.psd_mask(np.eye(4)[None], 1e-9)
a = time.perf_counter(); pq.ParquetFile(sys.argv[1]).read(); first = time.perf_counter() - a
t0 = time.perf_counter()
tab = pq.ParquetFile(sys.argv[1]).read()
columns = time.perf_counter() - t0
def col(name, dtype):  # the column's buffer as an array (to_numpy would import pandas)
    a = tab.column(name).combine_chunks()
    a = a.indices if dtype == "dict" else a
    dt = np.dtype(np.int32 if dtype == "dict" else dtype)
    return np.frombuffer(a.buffers()[1], dt, len(a), a.offset * dt.itemsize)
mi, t, fr = col("msg", np.int32), col("t", float), col("frame", np.int64)
names, ri = tab.column("radar").combine_chunks().dictionary.to_pylist(), col("radar", "dict")
has, ids = col("has", np.int8).astype(bool), col("id", np.int64)
X = np.column_stack([col(f"s{j}", float) for j in range(4)])
C = np.column_stack([col(f"c{j}", float) for j in range(16)]).reshape(-1, 4, 4)
good = np.isfinite(X).all(1) & np.isfinite(C).all((1, 2))
good[has] &= linalg.psd_mask(np.ascontiguousarray(C[has]), 1e-9)
assert good.all()
starts = np.flatnonzero(np.r_[True, mi[1:] != mi[:-1]])
ends = np.r_[starts[1:], len(mi)]
new = RadarMessage._checked_by_decoder
none = (np.zeros(0, np.int64), np.zeros((0, 4)), np.zeros((0, 4, 4)))
radars = [names[i] for i in ri[starts].tolist()]
ts, frames, full = t[starts].tolist(), fr[starts].tolist(), has[starts].tolist()
out = [
    new(r, tt, f, *((ids[a:b], X[a:b], C[a:b]) if h else none), None, None)
    for r, tt, f, h, a, b in zip(radars, ts, frames, full, starts.tolist(), ends.tolist())
]
print(first, columns, time.perf_counter() - t0, len(out))
"""

JSONL_READER = r"""
import sys, time
from oracle_radar.io.recording import read_recording
from oracle_radar.filters.covariance import is_psd
is_psd([[1.0]])
t = time.perf_counter()
n = len(read_recording(sys.argv[1]))
print(time.perf_counter() - t, n)
"""


def parquet_table(msgs):
    """The messages as one pyarrow table, a row per track (see the module text)."""
    import pyarrow as pa

    k = np.maximum([m.n_tracks for m in msgs], 1)
    empty = (np.zeros(1, np.int64), np.zeros((1, 4)), np.zeros((1, 4, 4)))
    parts = [(m.track_ids, m.states, m.covs) if m.n_tracks else empty for m in msgs]
    has = np.concatenate([np.full(n, m.n_tracks > 0) for m, n in zip(msgs, k, strict=True)])
    ids = np.concatenate([p[0] for p in parts])
    X = np.concatenate([p[1] for p in parts])
    C = np.concatenate([p[2] for p in parts]).reshape(-1, 16)
    cols = {
        "msg": np.repeat(np.arange(len(msgs), dtype=np.int32), k),
        "radar": pa.array(np.repeat([m.radar for m in msgs], k)).dictionary_encode(),
        "t": np.repeat([m.t for m in msgs], k),
        "frame": np.repeat([m.frame for m in msgs], k).astype(np.int64),
        "has": has.astype(np.int8),  # (not nulls: reading those takes pyarrow.compute)
        "id": ids,
    }
    cols.update({f"s{j}": X[:, j] for j in range(4)})
    cols.update({f"c{j}": C[:, j] for j in range(16)})
    return pa.table(cols)


def main() -> int:
    import pyarrow.parquet as pq

    from oracle_radar.bench.speed import lab_scenario
    from oracle_radar.io.recording import read_recording, write_recording
    from oracle_radar.sim.cache import cached_simulate

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    sim = cached_simulate(lab_scenario(a.duration))
    msgs = [m.replace(points=None) for m in sim.messages if m.has_tracks]
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        files = {"JSON Lines": d / "lab.jsonl"}
        write_recording(files["JSON Lines"], msgs)
        table = parquet_table(read_recording(files["JSON Lines"]))
        for comp in ("none", "zstd", "snappy"):
            files[f"Parquet, {comp}"] = d / f"lab-{comp}.parquet"
            pq.write_table(table, files[f"Parquet, {comp}"], compression=comp)
        runs: dict[str, list[list[float]]] = {}
        for _ in range(a.repeats):  # one round after the other: a busy machine slows all
            for name, path in files.items():
                script = JSONL_READER if name == "JSON Lines" else PARQUET_READER
                out = subprocess.run(
                    [sys.executable, "-c", script, str(path)],
                    capture_output=True, text=True, check=True,
                ).stdout.split()  # fmt: skip
                if int(out[-1]) != len(msgs):
                    raise RuntimeError(f"{name}: read {out[-1]} messages of {len(msgs)}")
                runs.setdefault(name, []).append([float(x) for x in out[:-1]])
        json_s = statistics.median(r[0] for r in runs["JSON Lines"])
        print(
            f"The lab's recording, tracks only: {a.duration:g} s, {len(msgs)} track sets; "
            f"median of {a.repeats} fresh processes each, the reading alone.\n"
        )
        print("| file | MB | first read s | columns alone s | into messages s "
              "| against JSON Lines |")  # fmt: skip
        print("|---|---|---|---|---|---|")
        for name, path in files.items():
            mb = path.stat().st_size / 1e6
            if name == "JSON Lines":
                print(f"| {name} | {mb:.1f} | | | {json_s:.3f} | 1x |")
                continue
            first, cols, whole = (statistics.median(r[i] for r in runs[name]) for i in range(3))
            print(
                f"| {name} | {mb:.1f} | {first:.3f} | {cols:.3f} | {whole:.3f} | "
                f"columns {json_s / cols:.0f}x, into messages {json_s / whole:.1f}x, "
                f"with the first read {json_s / (first + whole - cols):.1f}x |"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
