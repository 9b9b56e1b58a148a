"""The mirror check of self-calibration (``Calibrator(check_mirror=True)``) on the
simulator: how often it names a radar whose x axis was flipped, and how often it names a
radar when none was.

For every sequence of :func:`~oracle_radar.bench.calibration.calibration_scenarios`, the
radars are calibrated (reference r1) as simulated, and again with each non-reference radar's
tracks in turn mirrored (x and vx negated, the covariance flipped likewise): a radar that
reports x the other way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oracle_radar.bench.parallel import by_walk, flat_map
from oracle_radar.bench.remount import remounted
from oracle_radar.calibration import Calibrator
from oracle_radar.calibration.calibrator import CalibrationError
from oracle_radar.io.recording import RadarMessage
from oracle_radar.metrics.calibration import pose_errors
from oracle_radar.sim.cache import cached_simulate
from oracle_radar.sim.simulate import Scenario


def x_flipped(messages: list[RadarMessage], radar: str) -> list[RadarMessage]:
    """The messages as if ``radar``'s x axis pointed the other way."""
    return remounted(messages, radar, np.diag([-1.0, 1.0]))


@dataclass(frozen=True)
class MirrorScore:
    setup: int
    trajectory: str
    n_people: int
    seed: int
    flipped: str | None  # the radar mirrored (None: the sequence as simulated)
    named: tuple[str, ...]  # radars the check named
    placed_error_m: float  # the flipped radar's position error when placed (nan otherwise)
    placed_rms_m: float = float("nan")  # ... and its fit residual (the pose file's rms_m)
    others_rms_m: float = float("nan")  # the other placed radars' fit residual (mean)


def score_sequence(scenario: Scenario) -> list[MirrorScore]:
    sim = cached_simulate(scenario)
    out = []
    for radar in [None, *(s.name for s in sim.sites[1:])]:
        msgs = sim.messages if radar is None else x_flipped(sim.messages, radar)
        try:
            cal = Calibrator(reference=sim.sites[0].name, check_mirror=True).fit(msgs)
        except CalibrationError:
            continue
        err = rms = others = float("nan")
        if radar is not None and radar in cal.poses_.poses:
            err = pose_errors(cal.poses_, sim.poses)[radar]["position_m"]
            info = cal.poses_.info
            rms = info[radar]["rms_m"]
            rest = [info[r]["rms_m"] for r in cal.poses_.names if "rms_m" in info[r] and r != radar]
            others = float(np.mean(rest)) if rest else float("nan")
        k = scenario
        out.append(
            MirrorScore(
                k.setup, k.trajectory, k.n_people, k.seed, radar, tuple(cal.mirrored_), err,
                rms, others,
            )
        )  # fmt: skip
    return out


def run_mirror(scenarios: list[Scenario], workers: int = 1) -> list[MirrorScore]:
    return flat_map(score_sequence, scenarios, workers, progress="sequences")


def format_mirror(scores: list[MirrorScore]) -> str:
    """Per walk: calibrations as simulated naming any radar (false alarms), and of the
    calibrations with one radar flipped, those naming exactly that radar."""
    lines = [
        "| walk | as simulated: a radar named | one radar flipped: it alone named "
        "| flipped and placed: median position error m | its fit RMS m (median) "
        "| the other radars' fit RMS m (median) |",
        "|---|---|---|---|---|---|",
    ]
    for kind, sel in by_walk(scores):
        clean = [s for s in sel if s.flipped is None]
        flip = [s for s in sel if s.flipped is not None]
        found = sum(s.named == (s.flipped,) for s in flip)
        placed = [s for s in flip if np.isfinite(s.placed_error_m)]

        def med(field: str, ss=placed) -> float:
            v = [getattr(s, field) for s in ss if np.isfinite(getattr(s, field))]
            return float(np.median(v)) if v else float("nan")

        lines.append(
            f"| {kind} | {sum(bool(s.named) for s in clean)}/{len(clean)} | "
            f"{found}/{len(flip)} | {med('placed_error_m'):.2f} | {med('placed_rms_m'):.3f} | "
            f"{med('others_rms_m'):.3f} |"
        )
    return "\n".join(lines)
