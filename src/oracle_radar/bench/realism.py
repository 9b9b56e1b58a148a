"""Realism check of the simulator: the per-radar tracker on simulated point clouds against
the paper's single-radar column (Tab. 2, 1R).

Every radar of both setups is evaluated on its own (tracks mapped to the world with its true
pose, against every person in the room), over all six trajectory kinds and 1-3 people, and
the per-radar MOTA/MOTP are averaged like the paper's table.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from dataclasses import dataclass, replace

import numpy as np

from oracle_radar.bench.parallel import flat_map
from oracle_radar.metrics.clear import clear_mot, frames_from_messages
from oracle_radar.sim.people import TRAJECTORY_KINDS
from oracle_radar.sim.simulate import Scenario, simulate

#: The paper's Tab. 2, column 1R: people -> (MOTA %, MOTP m).
PAPER_1R = {1: (95.0, 0.10), 2: (74.0, 0.12), 3: (60.0, 0.18)}


@dataclass(frozen=True)
class RadarScore:
    setup: int
    trajectory: str
    n_people: int
    seed: int
    radar: str
    mota: float
    motp_m: float
    misses: int
    false_positives: int
    switches: int
    objects: int


def score_sequence(scenario: Scenario) -> list[RadarScore]:
    """Simulate one sequence and score each radar's own tracks."""
    sim = simulate(scenario)
    out = []
    for site in sim.sites:
        msgs = [m for m in sim.messages if m.radar == site.name]
        r = clear_mot(frames_from_messages(sim.truth, msgs, site.pose))
        out.append(
            RadarScore(
                scenario.setup,
                scenario.trajectory,
                scenario.n_people,
                scenario.seed,
                site.name,
                r.mota,
                r.motp_m,
                r.num_misses,
                r.num_false_positives,
                r.num_switches,
                r.num_objects,
            )
        )
    return out


def realism_scenarios(
    seeds: Iterable[int] = (0,),
    setups: Iterable[int] = (1, 2),
    kinds: Iterable[str] = TRAJECTORY_KINDS,
    people: Iterable[int] = (1, 2, 3),
    duration_s: float = 40.0,
    base: Scenario | None = None,
) -> list[Scenario]:
    base = base or Scenario()
    out = []
    for seed, setup, kind, n in itertools.product(seeds, setups, kinds, people):
        out.append(
            replace(
                base,
                setup=setup,
                trajectory=kind,
                n_people=n,
                duration_s=duration_s,
                seed=1000 * seed + 100 * setup + 10 * n + TRAJECTORY_KINDS.index(kind),
            )
        )
    return out


def run_realism(scenarios: list[Scenario], workers: int = 1) -> list[RadarScore]:
    return flat_map(score_sequence, scenarios, workers)


def summarize(scores: list[RadarScore]) -> dict[int, dict[str, float]]:
    """Per number of people: mean and std of per-radar MOTA (%) and MOTP (m)."""
    out = {}
    for n in sorted({s.n_people for s in scores}):
        sel = [s for s in scores if s.n_people == n]
        mota = np.array([100 * s.mota for s in sel])
        motp = np.array([s.motp_m for s in sel if np.isfinite(s.motp_m)])
        out[n] = {
            "mota_mean": float(mota.mean()),
            "mota_std": float(mota.std()),
            "motp_mean": float(motp.mean()),
            "motp_std": float(motp.std()),
            "runs": len(sel),
        }
    return out


def format_table(summary: dict[int, dict[str, float]]) -> str:
    lines = [
        "| people | MOTA % (sim) | MOTA % (paper 1R) | MOTP m (sim) | MOTP m (paper 1R) "
        "| radar runs |",
        "|---|---|---|---|---|---|",
    ]
    for n, s in summary.items():
        pm, pp = PAPER_1R.get(n, (float("nan"), float("nan")))
        lines.append(
            f"| {n} | {s['mota_mean']:.1f} ± {s['mota_std']:.1f} | {pm:.0f} | "
            f"{s['motp_mean']:.3f} ± {s['motp_std']:.3f} | {pp:.2f} | {s['runs']} |"
        )
    return "\n".join(lines)


def format_by_kind(scores: list[RadarScore]) -> str:
    """MOTA % per trajectory kind (rows) and number of people (columns), and the error mix."""
    people = sorted({s.n_people for s in scores})
    lines = [
        "| trajectory | " + " | ".join(f"{n} people" for n in people) + " |",
        "|---|" + "---|" * len(people),
    ]
    for kind in TRAJECTORY_KINDS:
        cells = []
        for n in people:
            sel = [100 * s.mota for s in scores if s.trajectory == kind and s.n_people == n]
            cells.append(f"{np.mean(sel):.1f}" if sel else "-")
        lines.append(f"| {kind} | " + " | ".join(cells) + " |")
    mix = []
    for n in people:
        sel = [s for s in scores if s.n_people == n]
        obj = sum(s.objects for s in sel)
        mix.append(
            f"| {n} | {100 * sum(s.misses for s in sel) / obj:.1f} | "
            f"{100 * sum(s.false_positives for s in sel) / obj:.1f} | "
            f"{100 * sum(s.switches for s in sel) / obj:.1f} |"
        )
    lines += [
        "",
        "| people | misses % | false positives % | switches % |",
        "|---|---|---|---|",
        *mix,
    ]
    return "\n".join(lines)
