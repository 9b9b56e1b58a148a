"""The paper's Tab. 1 on the simulator: self-calibration errors, old vs new vs ours.

For every sequence (setup x trajectory kind x people x seed) each non-reference radar is
calibrated against radar r1 and its position and orientation errors are recorded, for:

- ``old``: the paper's pipeline without masking (mmSCALE), paper cost, no sufficiency check;
- ``new``: the paper's pipeline with masking (ORACLE), paper cost, no sufficiency check;
- ``ours``: consensus association, robust fit with range bias, joint network solve, and
  sufficiency checks (a radar reported as insufficient counts as a failure, not a pose);
- ``ours+clock``: the same, with each radar's time offset estimated and applied.

For ``ours`` the estimated time offset of each radar is also compared with the simulator's
true relative clock offset (``clock_error_s``).
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from oracle_radar.bench.parallel import flat_map
from oracle_radar.calibration import CalibrationConfig, Calibrator
from oracle_radar.metrics.calibration import pose_errors
from oracle_radar.sim.cache import cached_simulate
from oracle_radar.sim.people import TRAJECTORY_KINDS
from oracle_radar.sim.simulate import Scenario

#: The paper's Tab. 1: people -> variant -> (median position m, IQR, median orientation deg, IQR)
PAPER_TAB1 = {
    1: {"old": (0.21, 0.14, 0.95, 1.50), "new": (0.21, 0.14, 1.00, 1.60)},
    2: {"old": (0.16, 0.25, 0.75, 1.70), "new": (0.15, 0.21, 0.09, 0.81)},
    3: {"old": (0.17, 0.26, 0.66, 2.20), "new": (0.12, 0.18, 0.03, 0.22)},
}

VARIANTS = {
    "old": (CalibrationConfig(method="paper", masking=False, check_sufficiency=False), False),
    "new": (CalibrationConfig(method="paper", masking=True, check_sufficiency=False), False),
    "ours": (CalibrationConfig(), True),
    "ours+clock": (CalibrationConfig(estimate_clock=True), True),
}


@dataclass(frozen=True)
class CalScore:
    setup: int
    trajectory: str
    n_people: int
    seed: int
    variant: str
    radar: str
    position_m: float  # nan when not placed
    orientation_deg: float
    status: str
    seconds: float
    clock_error_s: float = float("nan")  # estimated minus true relative clock offset


def calibration_scenarios(
    seeds: Iterable[int] = (0,),
    setups=(1, 2),
    kinds=TRAJECTORY_KINDS,
    people=(1, 2, 3),
    duration_s: float = 40.0,
) -> list[Scenario]:
    return [
        Scenario(
            setup=s,
            trajectory=k,
            n_people=n,
            duration_s=duration_s,
            seed=1000 * seed + 100 * s + 10 * n + TRAJECTORY_KINDS.index(k),
        )
        for seed, s, k, n in itertools.product(seeds, setups, kinds, people)
    ]


def score_calibration(
    scenario: Scenario, variants: Iterable[str] = tuple(VARIANTS)
) -> list[CalScore]:
    sim = cached_simulate(scenario)
    out = []
    for v in variants:
        cfg, all_pairs = VARIANTS[v]
        t0 = time.perf_counter()
        cal = Calibrator(reference="r1", config=cfg, all_pairs=all_pairs).fit(sim.messages)
        dt = time.perf_counter() - t0
        errs = pose_errors(cal.poses_, sim.poses)
        ref_clock = sim.clocks[sim.sites[0].name].offset_s
        for site in sim.sites[1:]:
            e = errs.get(site.name)
            ce = (
                (
                    cal.clock_offsets_s_.get(site.name, float("nan"))
                    - (sim.clocks[site.name].offset_s - ref_clock)
                )
                if e
                else float("nan")
            )
            out.append(
                CalScore(
                    scenario.setup,
                    scenario.trajectory,
                    scenario.n_people,
                    scenario.seed,
                    v,
                    site.name,
                    e["position_m"] if e else float("nan"),
                    e["orientation_deg"] if e else float("nan"),
                    "ok" if e else "insufficient",
                    dt,
                    ce,
                )
            )
    return out


def run_calibration_bench(scenarios: list[Scenario], workers: int = 1) -> list[CalScore]:
    return flat_map(score_calibration, scenarios, workers)


def _med_iqr(x: np.ndarray) -> tuple[float, float]:
    if len(x) == 0:
        return float("nan"), float("nan")
    q1, q2, q3 = np.percentile(x, [25, 50, 75])
    return float(q2), float(q3 - q1)


def summarize_calibration(scores: list[CalScore]) -> dict:
    """Per people and variant: median (IQR) of position and orientation errors over placed
    radars, gross failures (> 0.5 m), and radars not placed."""
    out: dict = {}
    for n in sorted({s.n_people for s in scores}):
        out[n] = {}
        for v in VARIANTS:
            sel = [s for s in scores if s.n_people == n and s.variant == v]
            if not sel:
                continue
            pos = np.array([s.position_m for s in sel if s.status == "ok"])
            clock_err = np.array(
                [s.clock_error_s for s in sel if s.status == "ok" and s.position_m <= 0.5]
            )
            ori = np.array([s.orientation_deg for s in sel if s.status == "ok"])
            pm, pi = _med_iqr(pos)
            om, oi = _med_iqr(ori)
            out[n][v] = {
                "position_median_m": pm,
                "position_iqr_m": pi,
                "orientation_median_deg": om,
                "orientation_iqr_deg": oi,
                "gross_failures": int((pos > 0.5).sum()),
                "not_placed": int(sum(s.status != "ok" for s in sel)),
                "radars": len(sel),
                "median_seconds": float(np.median([s.seconds for s in sel])),
                "clock_error_median_ms": float(
                    1e3 * np.median(np.abs(clock_err)) if len(clock_err) else np.nan
                ),
            }
    return out


def format_clock(summary: dict) -> str:
    """The accuracy of ``ours``' time-offset estimates (placed radars within 0.5 m)."""
    return "\n".join(
        f"{n} people: median |estimated - true relative clock offset| "
        f"{byv['ours']['clock_error_median_ms']:.1f} ms"
        for n, byv in summary.items()
        if "ours" in byv
    )


def format_calibration(summary: dict) -> str:
    lines = [
        "| people | variant | position m, median (IQR) | orientation deg, median (IQR) "
        "| > 0.5 m | not placed | paper: position | paper: orientation |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for n, byv in summary.items():
        for v, s in byv.items():
            paper = PAPER_TAB1.get(n, {}).get(v)
            pp = f"{paper[0]:.2f} ({paper[1]:.2f})" if paper else "-"
            po = f"{paper[2]:.2f} ({paper[3]:.2f})" if paper else "-"
            lines.append(
                f"| {n} | {v} | {s['position_median_m']:.3f} ({s['position_iqr_m']:.3f}) | "
                f"{s['orientation_median_deg']:.2f} ({s['orientation_iqr_deg']:.2f}) | "
                f"{s['gross_failures']} | {s['not_placed']}/{s['radars']} | {pp} | {po} |"
            )
    return "\n".join(lines)
