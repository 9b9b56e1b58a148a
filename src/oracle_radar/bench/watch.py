"""The live service's pose watch (:class:`~oracle_radar.service.watch.PoseWatch`) on the
simulator: false alarms on walks where no radar moves, and how soon it reports a radar
turned and shifted 20 s into the walk.

Each sequence (80 s) is fed to the watch in arrival order, checking every 20 s of arrivals
(the window is the last 20 s): once as simulated, and once with r3 turned by ``turn_deg``
and shifted ``shift_m`` sideways from 20 s on (its tracks mapped the other way).

When r3 is reported, the walk is also fused three ways and scored from the report on: with
r3's old pose (the watch only reports), with the pose the watch found from the slot after
the report (``oracle serve --adopt-poses``), and with r3's true new pose from the move on.
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass

import numpy as np

from oracle_radar.bench.parallel import by_walk, flat_map
from oracle_radar.bench.remount import remounted
from oracle_radar.fusion import FusionCenter, FusionConfig, fuse_messages, slots_to_table
from oracle_radar.io.poses import PoseChange
from oracle_radar.io.recording import RadarMessage
from oracle_radar.metrics.evaluate import evaluate_in_world
from oracle_radar.models.pose import Pose2D
from oracle_radar.service.watch import PoseWatch
from oracle_radar.sim.cache import cached_simulate
from oracle_radar.sim.people import TRAJECTORY_KINDS
from oracle_radar.sim.simulate import Scenario

MOVE_AT_S = 20.0
EVERY_S = 20.0


def moved_after(messages, radar: str, move: Pose2D, t_s: float) -> list[RadarMessage]:
    """The messages as if ``radar`` had moved to ``pose.compose(move)`` at ``t_s``."""
    inv = move.inverse()
    return remounted(messages, radar, inv.R, inv.t, from_t=t_s)


@dataclass(frozen=True)
class WatchScore:
    setup: int
    trajectory: str
    n_people: int
    seed: int
    moved: bool  # r3 moved at MOVE_AT_S
    checks: int
    reported: tuple[str, ...]
    reported_after_s: float  # time from the move to the report of r3 (nan: not reported)
    # fused MOTA from the report of r3 on (nan: not reported): r3's old pose, the pose
    # found adopted from the next slot, its true new pose from the move on
    mota_old: float = float("nan")
    mota_adopted: float = float("nan")
    mota_true: float = float("nan")


def score_sequence(scenario: Scenario, turn_deg: float = 10.0, shift_m: float = 0.2):
    sim = cached_simulate(scenario)
    poses = sim.poses.relative_to(sim.sites[0].name)
    out = []
    move = Pose2D(shift_m, 0.0, np.radians(turn_deg))
    for moved in (False, True):
        msgs = sim.messages
        if moved:
            msgs = moved_after(msgs, "r3", move, MOVE_AT_S)
        when: dict[str, float] = {}
        heard: dict = {}
        watch = PoseWatch(poses, every_s=EVERY_S, on_drift=functools.partial(_first, heard))
        for m in msgs:
            watch.saw(m)
            if watch.poll(m.rx):
                watch.join()
                for r in watch.moved:
                    when.setdefault(r, m.rx)
        after = when["r3"] - MOVE_AT_S if moved and "r3" in when else float("nan")
        motas = ()
        if moved and "r3" in when:
            found = poses.poses[watch.reference].compose(heard["r3"].pose)
            true = poses.poses["r3"].compose(move)
            motas = fused_after(sim, msgs, poses, when["r3"], found, true)
        k = scenario
        out.append(
            WatchScore(
                k.setup, k.trajectory, k.n_people, k.seed, moved, watch.checks,
                tuple(sorted(watch.moved)), after, *motas,
            )
        )  # fmt: skip
    return out


def _first(heard: dict, drift) -> None:
    heard.setdefault(drift.radar, drift)


def fused_after(sim, msgs, poses, report_rx: float, found: Pose2D, true: Pose2D):
    """Fused MOTA from ``report_rx`` on, with r3's old pose, with ``found`` from the slot
    a live service would process next at that clock, and with ``true`` from the move on."""
    cfg = FusionConfig(slot_s=1.0 / sim.scenario.radar.frame_rate_hz)
    t0 = min(m.t for m in msgs) - cfg.slot_s
    grid = FusionCenter(poses, cfg, t0=t0)  # (its slot arithmetic)
    nxt, at_move = grid.first_slot_not_due(report_rx), grid.slot_of(MOVE_AT_S)
    runs = ((), (PoseChange(nxt, "r3", found),), (PoseChange(at_move, "r3", true),))
    ref = sim.sites[0].name
    scores = []
    for changes in runs:
        slots, _ = fuse_messages(msgs, poses, cfg, t0=t0, pose_changes=changes)
        kw = {"t_range": (report_rx, float(sim.truth.t[-1]))}
        scores.append(
            evaluate_in_world(sim.truth, sim.poses.poses[ref], slots_to_table(slots), **kw).mota
        )
    return tuple(scores)


def watch_scenarios(seeds=(0,), people=(2, 3), duration_s: float = 80.0) -> list[Scenario]:
    return [
        Scenario(
            setup=s, trajectory=k, n_people=n, duration_s=duration_s,
            seed=5000 + 1000 * seed + 100 * s + 10 * n + TRAJECTORY_KINDS.index(k),
        )
        for seed, s, k, n in itertools.product(seeds, (1, 2), TRAJECTORY_KINDS, people)
    ]  # fmt: skip


def run_watch(scenarios: list[Scenario], workers: int = 1, **kw) -> list[WatchScore]:
    return flat_map(functools.partial(score_sequence, **kw), scenarios, workers, "sequences")


def format_watch(scores: list[WatchScore]) -> str:
    lines = [
        "| walk | no radar moved: a radar reported | r3 moved: r3 reported (others too) "
        "| reported after the move, s (median) | fused MOTA % from the report on: old pose "
        "/ pose found, adopted / true new pose |",
        "|---|---|---|---|---|",
    ]
    for kind, sel in by_walk(scores):
        still = [s for s in sel if not s.moved]
        moved = [s for s in sel if s.moved]
        hit = [s for s in moved if "r3" in s.reported]
        extra = sum(bool(set(s.reported) - {"r3"}) for s in moved)
        after = [s.reported_after_s for s in hit]
        motas = " / ".join(
            f"{100 * np.mean([getattr(s, f) for s in hit]) if hit else float('nan'):.1f}"
            for f in ("mota_old", "mota_adopted", "mota_true")
        )
        lines.append(
            f"| {kind} | {sum(bool(s.reported) for s in still)}/{len(still)} | "
            f"{len(hit)}/{len(moved)} ({extra}) | "
            f"{np.median(after) if after else float('nan'):.0f} | {motas} |"
        )
    return "\n".join(lines)
