"""The live service's memory over hours: ``oracle bench soak``.

A 40 s simulated walk (setup 1, 3 people, 4 radars) is repeated, each repetition's times
and frame counters moved on, for ``hours`` of simulated time, and fed as the bus's bytes to
a :class:`~oracle_radar.service.fusion.FusionService` as ``oracle serve`` runs it (slots
written out, none kept; a recording written, flushed each second, to a scratch file), on
a simulated clock: hours in minutes. The process's resident memory is read every
``every_min`` simulated minutes, beside the fusion center's own structures' sizes.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path


def rss_mb() -> float:
    """This process's resident memory (MB), from /proc (Linux)."""
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


@dataclass(frozen=True)
class SoakPoint:
    sim_min: float
    rss_mb: float
    slots: int
    buffered: int  # slots waiting in the center's buffer
    seen: int  # (radar, t) keys kept for the duplicate check
    wall_s: float


def run_soak(hours: float = 2.0, every_min: float = 10.0, seed: int = 11) -> list[SoakPoint]:
    from dataclasses import replace

    from oracle_radar.fusion import FusionConfig
    from oracle_radar.io.recording import message_to_dict
    from oracle_radar.models.pose import Pose2D
    from oracle_radar.service.fusion import FusionService
    from oracle_radar.sim.simulate import Scenario, simulate

    sim = simulate(replace(Scenario(), setup=1, n_people=3, duration_s=40.0, seed=seed))
    ref = sim.poses.poses["r1"].inverse()
    poses: dict[str, Pose2D] = {r: ref.compose(p) for r, p in sim.poses.poses.items()}
    base = sorted((m for m in sim.messages if m.has_tracks), key=lambda m: m.rx or m.t)
    dicts = [message_to_dict(m) for m in base]
    period = 40.0
    frames = max((m.frame or 0) for m in base) + 1
    clock = [0.0]
    with tempfile.TemporaryDirectory() as d:
        svc = FusionService(
            poses, FusionConfig(slot_s=1 / 15), clock=lambda: clock[0],
            record=Path(d) / "soak.jsonl", keep_slots=False,
        )  # fmt: skip
        out: list[SoakPoint] = []
        next_at, start = 0.0, time.perf_counter()
        reps = int(hours * 3600 / period)
        for k in range(reps):
            for obj, m in zip(dicts, base, strict=True):
                o = dict(obj)
                o["t"] = m.t + k * period
                if m.frame is not None:
                    o["frame"] = m.frame + k * frames
                o.pop("rx", None)
                clock[0] = (m.rx if m.rx is not None else m.t) + k * period
                svc.receive(json.dumps(o).encode(), "oracle/radar/" + m.radar)
                if clock[0] >= next_at * 60:
                    svc.tick()
                    c = svc.center
                    out.append(
                        SoakPoint(
                            next_at,
                            rss_mb(),
                            svc.n_slots,
                            len(c.buffer),
                            len(c.seen),
                            time.perf_counter() - start,
                        )
                    )
                    next_at += every_min
        svc.close()
    return out


def format_soak(points: list[SoakPoint]) -> str:
    lines = [
        "| simulated min | RSS MB | slots fused | slots buffered | duplicate keys | wall s |",
        "|---|---|---|---|---|---|",
    ]
    for p in points:
        lines.append(
            f"| {p.sim_min:.0f} | {p.rss_mb:.1f} | {p.slots} | {p.buffered} | {p.seen} | "
            f"{p.wall_s:.1f} |"
        )
    if len(points) >= 3:
        half = points[len(points) // 2]
        last = points[-1]
        per_h = (last.rss_mb - half.rss_mb) / max(1e-9, (last.sim_min - half.sim_min) / 60)
        lines.append("")
        lines.append(
            f"RSS over the second half: {half.rss_mb:.1f} -> {last.rss_mb:.1f} MB "
            f"({per_h:+.1f} MB per simulated hour)"
        )
    return "\n".join(lines)
