"""Speed of the fusion center and of self-calibration (a benchmark, not a test).

Inputs are simulated once (cached); then the same work is timed several times in this
process and the median is reported, with per-slot latency percentiles from timing every
slot, and the real-time factor (seconds of data per second of compute) on one core.
"""

from __future__ import annotations

import time
import tracemalloc
from dataclasses import dataclass

import numpy as np

from oracle_radar.calibration import Calibrator
from oracle_radar.fusion import FusionCenter, FusionConfig
from oracle_radar.sim.cache import cached_simulate
from oracle_radar.sim.scenario import grid_hall
from oracle_radar.sim.simulate import Scenario


@dataclass(frozen=True)
class FusionSpeed:
    radars: int
    people: int
    duration_s: float
    track_sets: int
    total_s: float  # median over repeats
    realtime_factor: float
    slot_p50_ms: float
    slot_p99_ms: float
    peak_mib: float


def _timed_fusion(msgs, poses, slot_s: float) -> tuple[float, np.ndarray]:
    cfg = FusionConfig(slot_s=slot_s)
    order = sorted(msgs, key=lambda m: m.rx)
    center = FusionCenter(poses, cfg, t0=min(m.t for m in msgs) - slot_s)
    per_slot = []
    orig = center._process_slot

    def timed(m):
        t = time.perf_counter()
        out = orig(m)
        per_slot.append(time.perf_counter() - t)
        return out

    center._process_slot = timed
    t0 = time.perf_counter()
    for m in order:
        center.step(m.rx)
        center.push(m)
    center.flush()
    return time.perf_counter() - t0, np.array(per_slot)


def fusion_speed(scenario: Scenario, repeats: int = 5) -> FusionSpeed:
    sim = cached_simulate(scenario)
    ref = sim.sites[0].name
    poses = sim.poses.relative_to(ref).poses
    msgs = [m for m in sim.messages if m.has_tracks]
    T = 1.0 / scenario.radar.frame_rate_hz
    totals, slots = [], []
    for _ in range(repeats):
        tot, ps = _timed_fusion(msgs, poses, T)
        totals.append(tot)
        slots.append(ps)
    tracemalloc.start()
    _timed_fusion(msgs, poses, T)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    ps = np.concatenate(slots)
    total = float(np.median(totals))
    return FusionSpeed(
        len(sim.sites),
        scenario.n_people,
        scenario.duration_s,
        len(msgs),
        total,
        scenario.duration_s / total,
        float(np.percentile(ps, 50) * 1e3),
        float(np.percentile(ps, 99) * 1e3),
        peak / 2**20,
    )


def hall_scenario(n_radars: int, n_people: int, duration_s: float, seed: int = 0) -> Scenario:
    room, sites = grid_hall(n_radars)
    return Scenario(
        trajectory="free",
        n_people=n_people,
        duration_s=duration_s,
        seed=seed,
        room=room,
        sites=tuple(sites),
    )


def calibration_speed(scenario: Scenario, repeats: int = 5) -> float:
    sim = cached_simulate(scenario)
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        Calibrator(reference=sim.sites[0].name).fit(sim.messages)
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def format_fusion_speed(rows: list[FusionSpeed]) -> str:
    lines = [
        "| radars | people | data s | track sets | fusion s | x real time | slot p50 ms "
        "| slot p99 ms | peak MiB |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r.radars} | {r.people} | {r.duration_s:g} | {r.track_sets} | "
            f"{r.total_s:.3f} | {r.realtime_factor:.0f} | {r.slot_p50_ms:.2f} | "
            f"{r.slot_p99_ms:.2f} | {r.peak_mib:.1f} |"
        )
    return "\n".join(lines)
