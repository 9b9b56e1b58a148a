"""The live service's pose watch (:class:`~oracle_radar.service.watch.PoseWatch`) on the
simulator: false alarms on walks where no radar moves, and how soon it reports a radar
turned and shifted 20 s into the walk.

Each sequence (80 s) is fed to the watch in arrival order, checking every 20 s of arrivals
(the window is the last 20 s): once as simulated, and once with r3 turned by ``turn_deg``
and shifted ``shift_m`` sideways from 20 s on (its tracks mapped the other way).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from oracle_radar.bench.parallel import by_walk, flat_map
from oracle_radar.bench.remount import remounted
from oracle_radar.io.recording import RadarMessage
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


def score_sequence(scenario: Scenario, turn_deg: float = 10.0, shift_m: float = 0.2):
    sim = cached_simulate(scenario)
    poses = sim.poses.relative_to(sim.sites[0].name)
    out = []
    for moved in (False, True):
        msgs = sim.messages
        if moved:
            msgs = moved_after(msgs, "r3", Pose2D(shift_m, 0.0, np.radians(turn_deg)), MOVE_AT_S)
        when: dict[str, float] = {}
        watch = PoseWatch(poses, every_s=EVERY_S)
        for m in msgs:
            watch.saw(m)
            if watch.poll(m.rx):
                watch.join()
                for r in watch.moved:
                    when.setdefault(r, m.rx)
        after = when["r3"] - MOVE_AT_S if moved and "r3" in when else float("nan")
        k = scenario
        out.append(
            WatchScore(
                k.setup, k.trajectory, k.n_people, k.seed, moved, watch.checks,
                tuple(sorted(watch.moved)), after,
            )
        )  # fmt: skip
    return out


def watch_scenarios(seeds=(0,), people=(2, 3), duration_s: float = 80.0) -> list[Scenario]:
    return [
        Scenario(
            setup=s, trajectory=k, n_people=n, duration_s=duration_s,
            seed=5000 + 1000 * seed + 100 * s + 10 * n + TRAJECTORY_KINDS.index(k),
        )
        for seed, s, k, n in itertools.product(seeds, (1, 2), TRAJECTORY_KINDS, people)
    ]  # fmt: skip


def run_watch(scenarios: list[Scenario], workers: int = 1, **kw) -> list[WatchScore]:
    import functools

    return flat_map(functools.partial(score_sequence, **kw), scenarios, workers, "sequences")


def format_watch(scores: list[WatchScore]) -> str:
    lines = [
        "| walk | no radar moved: a radar reported | r3 moved: r3 reported (others too) "
        "| reported after the move, s (median) |",
        "|---|---|---|---|",
    ]
    for kind, sel in by_walk(scores):
        still = [s for s in sel if not s.moved]
        moved = [s for s in sel if s.moved]
        hit = [s for s in moved if "r3" in s.reported]
        extra = sum(bool(set(s.reported) - {"r3"}) for s in moved)
        after = [s.reported_after_s for s in hit]
        lines.append(
            f"| {kind} | {sum(bool(s.reported) for s in still)}/{len(still)} | "
            f"{len(hit)}/{len(moved)} ({extra}) | "
            f"{np.median(after) if after else float('nan'):.0f} |"
        )
    return "\n".join(lines)
