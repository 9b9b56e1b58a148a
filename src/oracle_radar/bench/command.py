"""Speed of whole commands, as a user runs them (a benchmark).

Each figure is the wall time of a fresh process (median of ``repeats``, the processes of
one round run one after the other so that a busy machine slows them alike), side by side
with a baseline run in the same rounds:

- a typed decode of the same recording with msgspec in a bare Python process (the floor:
  what reading the input costs without any checks or arrays), timed inside it;
- the recording read by this package (``read_recording``), and by the full check alone
  (``json.loads`` and ``parse_message`` per line, the reader before the fast decoder),
  timed inside processes that imported what they need;
- ``oracle fuse`` on a recording of ``durations[0]`` and of ``durations[1]`` seconds: the
  difference is what each further ``durations[0]`` seconds of data cost, the rest start-up;
- ``oracle --help`` and ``import oracle_radar``.

The recordings are the lab (4 radars, 3 people walking freely, tracks only), simulated once
and cached like every benchmark's sequences.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

BARE_DECODE = """
import sys, time, msgspec
class Track(msgspec.Struct):
    id: int
    state: list[float]
    cov: list[list[float]]
class Message(msgspec.Struct):
    radar: str
    t: float
    frame: int | None = None
    tracks: list[Track] = []
    rx: float | None = None
decoder = msgspec.json.Decoder(Message)
t = time.perf_counter()
with open(sys.argv[1], "rb") as fh:
    msgs = decoder.decode_lines(fh.read())
print(time.perf_counter() - t)
"""

# (the readers print the time of the reading alone, imports and the PSD kernel's loading
# done: the whole process is timed too)
READER = """
import sys, time
from oracle_radar.io.recording import read_recording
from oracle_radar.filters.covariance import is_psd
is_psd([[1.0]])
t = time.perf_counter()
read_recording(sys.argv[1])
print(time.perf_counter() - t)
"""

FULL_CHECK = """
import json, sys, time
from oracle_radar.io.recording import parse_message
from oracle_radar.filters.covariance import is_psd
is_psd([[1.0]])
t = time.perf_counter()
with open(sys.argv[1], encoding="utf-8") as fh:
    msgs = [parse_message(json.loads(s), source=sys.argv[1], line=i + 1)
            for i, s in enumerate(fh) if s.strip()]
print(time.perf_counter() - t)
"""


@dataclass(frozen=True)
class CommandSpeed:
    short_s: float  # seconds of data of the shorter recording
    long_s: float
    track_sets: int  # of the shorter recording
    megabytes: float  # of the shorter recording
    bare_decode_s: float  # on the shorter recording, the decoding alone
    reader_s: float  # the reading alone, in a process that has imported what it needs
    full_check_s: float  # the same for the full check
    fuse_short_s: float
    fuse_long_s: float
    help_s: float
    import_s: float

    @property
    def per_short_s(self) -> float:
        """What each further ``short_s`` seconds of data cost ``oracle fuse``."""
        return (self.fuse_long_s - self.fuse_short_s) * self.short_s / (self.long_s - self.short_s)

    @property
    def startup_s(self) -> float:
        return self.fuse_short_s - self.per_short_s

    def to_dict(self) -> dict:
        """The figures, the derived ones included (for the benchmarks' JSON)."""
        return {**asdict(self), "per_short_s": self.per_short_s, "startup_s": self.startup_s}


def _timed(argv: list[str], inner: bool = False) -> float:
    """The wall time of the process, or (``inner``) the time it prints."""
    t = time.perf_counter()
    p = subprocess.run(
        argv, check=True, capture_output=True, text=True, env={**os.environ, "PYTHONHASHSEED": "0"}
    )
    return float(p.stdout) if inner else time.perf_counter() - t


def command_speed(
    durations: tuple[float, float] = (300.0, 600.0), repeats: int = 3
) -> CommandSpeed:
    """The figures of the module's docstring on the lab's recordings of ``durations``."""
    from oracle_radar.bench.speed import lab_scenario
    from oracle_radar.io.poses import write_poses
    from oracle_radar.io.recording import write_recording
    from oracle_radar.sim.cache import cached_simulate

    py = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        recs, sets = [], 0
        for d in durations:
            sim = cached_simulate(lab_scenario(d))
            msgs = [m.replace(points=None) for m in sim.messages if m.has_tracks]
            rec = folder / f"lab-{d:g}s.jsonl"
            write_recording(rec, msgs)
            recs.append(rec)
            sets = sets or len(msgs)
        poses = folder / "poses.json"
        write_poses(poses, sim.poses.relative_to(sim.sites[0].name))
        short, long = recs
        runs: dict[str, list[float]] = {}
        cases = {
            "bare": [py, "-c", BARE_DECODE, str(short)],
            "reader": [py, "-c", READER, str(short)],
            "full": [py, "-c", FULL_CHECK, str(short)],
            "fuse_short": [py, "-m", "oracle_radar.cli", "fuse", str(short), "--poses",
                           str(poses), "-o", str(folder / "a.csv")],
            "fuse_long": [py, "-m", "oracle_radar.cli", "fuse", str(long), "--poses",
                          str(poses), "-o", str(folder / "b.csv")],
            "help": [py, "-m", "oracle_radar.cli", "--help"],
            "import": [py, "-c", "import oracle_radar"],
        }  # fmt: skip
        _timed(cases["fuse_short"])  # the kernels' disk cache made ready, not timed
        for _ in range(repeats):
            for name, argv in cases.items():
                runs.setdefault(name, []).append(_timed(argv, name in ("bare", "reader", "full")))
        med = {k: statistics.median(v) for k, v in runs.items()}
        mb = short.stat().st_size / 1e6
    return CommandSpeed(
        durations[0], durations[1], sets, mb, med["bare"], med["reader"], med["full"],
        med["fuse_short"], med["fuse_long"], med["help"], med["import"],
    )  # fmt: skip


def format_command_speed(c: CommandSpeed) -> str:
    per, start = c.per_short_s, c.startup_s
    rows = [
        ("typed decode in a bare process (msgspec), the decoding alone", c.bare_decode_s,
         "the floor"),
        ("`read_recording` (this package's reader), the reading alone", c.reader_s,
         f"{c.reader_s / c.bare_decode_s:.2f}x the floor"),
        ("`json.loads` + `parse_message` per line (the full check), the reading alone",
         c.full_check_s, f"the reader is {c.full_check_s / c.reader_s:.1f}x faster"),
        (f"`oracle fuse`, {c.short_s:g} s", c.fuse_short_s,
         f"{c.short_s / c.fuse_short_s:.0f}x real time"),
        (f"`oracle fuse`, {c.long_s:g} s", c.fuse_long_s,
         f"{c.long_s / c.fuse_long_s:.0f}x real time"),
        (f"`oracle fuse`: each further {c.short_s:g} s", per,
         f"{c.short_s / per:.0f}x real time, {per / c.bare_decode_s:.1f}x the floor"),
        ("`oracle fuse`: start-up (the rest)", start, ""),
        ("`oracle --help`", c.help_s, ""),
        ("`python -c 'import oracle_radar'`", c.import_s, ""),
    ]  # fmt: skip
    head = (
        f"The lab's recording, tracks only: {c.short_s:g} s, {c.track_sets} track sets, "
        f"{c.megabytes:.1f} MB of JSON Lines (and {c.long_s:g} s of the same walk). Whole "
        "processes, median wall time; the three readings alone are timed inside their "
        "processes.\n\n| what | s | against |\n|---|---|---|\n"
    )
    return head + "\n".join(f"| {w} | {s:.3f} | {x} |" for w, s, x in rows)
