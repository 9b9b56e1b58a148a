"""Speed of the per-radar tracker, self-calibration and the fusion center (a benchmark).

Inputs are simulated once (cached); then the same work is timed several times in this
process and the median is reported, with per-slot latency percentiles from timing every
slot, and the real-time factor (seconds of data per second of compute) on one core. The
same fusion work is also given to Stone Soup (:mod:`oracle_radar.bench.baselines`) in this
process, and both outputs are scored against the truth, so the speed ratio comes with the
accuracy it buys.
"""

from __future__ import annotations

import time
import tracemalloc
from dataclasses import dataclass

import numpy as np

from oracle_radar.calibration import Calibrator
from oracle_radar.fusion import FusionCenter, FusionConfig, SlotOutput, slots_to_table
from oracle_radar.io.tables import TrackTable
from oracle_radar.metrics.evaluate import evaluate_in_world
from oracle_radar.sensor.tracker import track_messages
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
    mota: float = float("nan")  # of the timed run's output against the truth
    motp_m: float = float("nan")


def _timed_fusion(msgs, poses, slot_s: float) -> tuple[float, np.ndarray, list[SlotOutput]]:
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
    out: list[SlotOutput] = []
    t0 = time.perf_counter()
    for m in order:
        out += center.step(m.rx)
        center.push(m)
    out += center.flush()
    return time.perf_counter() - t0, np.array(per_slot), out


def score_in_world(sim, tab: TrackTable, ref: str, until_t: float | None = None):
    """CLEAR-MOT of a table in ``ref``'s frame against the truth (up to ``until_t``)."""
    kw = {} if until_t is None else {"t_range": (float(sim.truth.t[0]), until_t)}
    return evaluate_in_world(sim.truth, sim.poses.poses[ref], tab, **kw)


def fusion_speed(scenario: Scenario, repeats: int = 5) -> FusionSpeed:
    sim = cached_simulate(scenario)
    ref = sim.sites[0].name
    poses = sim.poses.relative_to(ref).poses
    msgs = [m for m in sim.messages if m.has_tracks]
    T = 1.0 / scenario.radar.frame_rate_hz
    totals, slots = [], []
    for _ in range(repeats):
        tot, ps, out = _timed_fusion(msgs, poses, T)
        totals.append(tot)
        slots.append(ps)
    score = score_in_world(sim, slots_to_table(out), ref)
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
        score.mota,
        score.motp_m,
    )


def lab_scenario(duration_s: float = 40.0) -> Scenario:
    """The lab of `oracle bench speed` and `bench live`: setup 1, three people walking
    freely, seed 2 (`oracle simulate --setup 1 --people 3 --seed 2`)."""
    return Scenario(setup=1, trajectory="free", n_people=3, duration_s=duration_s, seed=2)


#: (radars, people) of the large-hall rows of `oracle bench speed`.
HALL_GRID = ((1, 1), (4, 10), (16, 1), (16, 25), (16, 100), (64, 10), (64, 100))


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
        "| slot p99 ms | peak MiB | MOTA % |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r.radars} | {r.people} | {r.duration_s:g} | {r.track_sets} | "
            f"{r.total_s:.3f} | {r.realtime_factor:.0f} | {r.slot_p50_ms:.2f} | "
            f"{r.slot_p99_ms:.2f} | {r.peak_mib:.1f} | {100 * r.mota:.1f} |"
        )
    return "\n".join(lines)


@dataclass(frozen=True)
class TrackerSpeed:
    frames: int
    points: int
    total_s: float
    frames_per_s: float


def tracker_speed(scenario: Scenario, radar: str = "r1", repeats: int = 5) -> TrackerSpeed:
    """The per-radar tracker (clustering + Kalman tracks + m/n) over one radar's clouds."""
    sim = cached_simulate(scenario)
    frames = [
        m.replace(track_ids=None, states=None, covs=None) for m in sim.messages if m.radar == radar
    ]
    frames = [m for m in frames if m.points is not None]
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in track_messages(frames):
            pass
        ts.append(time.perf_counter() - t)
    total = float(np.median(ts))
    return TrackerSpeed(
        len(frames), int(sum(len(m.points) for m in frames)), total, len(frames) / total
    )


@dataclass(frozen=True)
class PeerSpeed:
    """The same fusion work (same messages, poses, slot grid) by us and by Stone Soup."""

    data_s: float
    track_sets: int
    ours_s: float
    stonesoup_s: float
    ratio: float  # Stone Soup time / our time
    ours_mota: float
    stonesoup_mota: float
    ours_motp_m: float
    stonesoup_motp_m: float


def peer_speed(scenario: Scenario, data_s: float | None = None, repeats: int = 3) -> PeerSpeed:
    """Fuse the first ``data_s`` seconds of a sequence (all of it by default) with our
    fusion center and with Stone Soup, timing both in this process (median of repeats for
    ours; Stone Soup once when it takes over a second)."""
    from oracle_radar.bench.baselines import fuse_stonesoup

    sim = cached_simulate(scenario)
    ref = sim.sites[0].name
    poses = sim.poses.relative_to(ref).poses
    t_first = min(m.t for m in sim.messages)
    span = data_s if data_s is not None else scenario.duration_s
    msgs = [m for m in sim.messages if m.has_tracks and m.t <= t_first + span]
    T = 1.0 / scenario.radar.frame_rate_hz
    ours = []
    for _ in range(repeats):
        tot, _, out = _timed_fusion(msgs, poses, T)
        ours.append(tot)
    until = t_first + span if data_s is not None else None
    s_ours = score_in_world(sim, slots_to_table(out), ref, until)
    theirs = []
    for _ in range(repeats):
        t = time.perf_counter()
        tab = fuse_stonesoup(msgs, poses, T)
        theirs.append(time.perf_counter() - t)
        if theirs[-1] > 1.0:
            break
    s_theirs = score_in_world(sim, tab, ref, until)
    a, b = float(np.median(ours)), float(np.median(theirs))
    return PeerSpeed(
        span, len(msgs), a, b, b / a, s_ours.mota, s_theirs.mota, s_ours.motp_m, s_theirs.motp_m
    )


def format_peer(p: PeerSpeed) -> str:
    return "\n".join(
        [
            "| pipeline | fusion s | MOTA % | MOTP m |",
            "|---|---|---|---|",
            f"| oracle-radar | {p.ours_s:.3f} | {100 * p.ours_mota:.1f} | {p.ours_motp_m:.3f} |",
            f"| Stone Soup | {p.stonesoup_s:.3f} | {100 * p.stonesoup_mota:.1f} | "
            f"{p.stonesoup_motp_m:.3f} |",
            "",
            f"Same {p.track_sets} track sets ({p.data_s:g} s of 4 radars): oracle-radar is "
            f"{p.ratio:.1f}x faster than Stone Soup (target >= 20x: "
            f"{'met' if p.ratio >= 20 else 'NOT met'}).",
        ]
    )


def plot_speed(rows: list[FusionSpeed], path) -> None:
    """Log-log: fusion compute per second of data against radars x people."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    load = np.array([r.radars * r.people for r in rows], dtype=float)
    per_s = np.array([r.total_s / r.duration_s for r in rows])
    axes[0].loglog(load, per_s, "o-")
    for r, x, y in zip(rows, load, per_s, strict=True):
        axes[0].annotate(f"{r.radars}r x {r.people}p", (x, y), fontsize=7)
    axes[0].axhline(1.0, color="red", ls="--", lw=1)
    axes[0].set_xlabel("radars x people")
    axes[0].set_ylabel("compute s per s of data (< 1: real time)")
    axes[1].loglog(load, [r.slot_p50_ms for r in rows], "o-", label="p50")
    axes[1].loglog(load, [r.slot_p99_ms for r in rows], "s--", label="p99")
    axes[1].set_xlabel("radars x people")
    axes[1].set_ylabel("slot latency ms")
    axes[1].legend()
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
    fig.suptitle("Fusion center speed, one core")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def speed_report(
    *,
    repeats: int,
    quick: bool,
    hall_duration_s: float,
    stonesoup: bool,
    output: str | None,
    command: str,
    commands: bool = True,
) -> str:
    """``oracle bench speed``: the fusion center on the lab and (unless ``quick``) the
    halls of :data:`HALL_GRID`, the per-radar tracker, the calibration and (with
    ``stonesoup``) the same fusion work in Stone Soup, and (with ``commands``) whole
    commands (:mod:`~oracle_radar.bench.command`: 300 and 600 s, or 20 and 40 s when
    ``quick``). Returns the report (Markdown);
    with ``output``, also writes speed.md, speed.json and speed.png there."""
    import dataclasses
    import json
    from pathlib import Path

    from oracle_radar.fusion import kernels

    # the compiled kernels load (or, in a fresh environment, compile) once per process,
    # when the first fusion center is made: timed here, never inside a fusion run
    t = time.perf_counter()
    kernels.warm_up()
    warm_s = time.perf_counter() - t
    lab = lab_scenario()
    rows = [fusion_speed(lab, repeats)]
    for n_radars, n_people in () if quick else HALL_GRID:
        rows.append(fusion_speed(hall_scenario(n_radars, n_people, hall_duration_s), repeats))
    trk = tracker_speed(lab, repeats=repeats)
    cal = calibration_speed(lab, repeats)
    peer = peer_speed(lab, data_s=10.0 if quick else None, repeats=repeats) if stonesoup else None
    whole = None
    if commands:
        from oracle_radar.bench.command import command_speed, format_command_speed

        whole = command_speed((20.0, 40.0) if quick else (300.0, 600.0), repeats)
    lines = [
        "## Fusion center",
        "",
        format_fusion_speed(rows),
        "",
        f"Compiled kernels made ready in {warm_s:.2f} s, once per process, before any run is "
        "timed (compiled on the first run in an environment, loaded from its disk cache "
        "after that).",
        "",
        "## Per-radar tracker and calibration (the lab: 4 radars, 3 people, 40 s)",
        "",
        f"- per-radar tracker (DBSCAN + Kalman + m/n), radar r1: {trk.frames} frames, "
        f"{trk.points} points in {trk.total_s:.3f} s: {trk.frames_per_s:.0f} frames/s "
        f"({trk.frames_per_s / lab.radar.frame_rate_hz:.0f}x the radar's "
        f"{lab.radar.frame_rate_hz:g} Hz)",
        f"- calibration of 4 radars from 40 s of 3-person tracks: {cal:.3f} s "
        f"(median of {repeats}; target <= 0.2 s)",
    ]
    if peer is not None:
        lines += ["", "## The same fusion work in Stone Soup", "", format_peer(peer)]
    if whole is not None:
        lines += ["", "## Whole commands", "", format_command_speed(whole)]
    text = "\n".join(lines)
    if output:
        from oracle_radar.bench.report import _clean, machine

        out = Path(output)
        out.mkdir(parents=True, exist_ok=True)
        (out / "speed.md").write_text(
            f"# oracle-radar speed\n\nCommand: `{command}`\n\n{text}\n\n![speed](speed.png)\n"
        )
        plot_speed(rows, out / "speed.png")
        data = {
            "command": command,
            "machine": machine(),
            "fusion": [dataclasses.asdict(r) for r in rows],
            "tracker": dataclasses.asdict(trk),
            "calibration_s": cal,
            "stonesoup": dataclasses.asdict(peer) if peer else None,
            "commands": None if whole is None else whole.to_dict(),
        }
        (out / "speed.json").write_text(json.dumps(_clean(data), indent=1))
    return text
