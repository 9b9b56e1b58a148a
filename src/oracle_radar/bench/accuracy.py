"""`oracle bench accuracy`: the paper's campaign on the simulator, and the peer baselines.

The dataset mirrors the paper's: 55 sequences of 40 s over the two setups, the six
trajectory kinds and 1-3 people (:func:`paper_dataset`). Every sequence is generated from
its seed on demand (and cached), then

- calibrated against r1 with the paper's "old" and "new" pipelines and ours (Tab. 1);
- fused for every combination of 1-4 of its radars, with true ("GT") and self-calibrated
  ("SF") poses, with information decorrelation and with covariance intersection (Tab. 2,
  Fig. 8, Fig. 11);
- fused by r1, r2, r3 at T_c / T_s from 0.2 to 25 (Fig. 10);
- fused on every 3-radar combination by the baselines of :mod:`oracle_radar.bench.baselines`
  (naive nearest neighbour, Stone Soup), beside the best single radar.

:mod:`oracle_radar.bench.report` turns the scores into the report folder.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from oracle_radar.bench.calibration import CalScore, score_calibration
from oracle_radar.bench.fusion import METHODS, SWEEP_RATIOS, FusionScore, score_fusion, select
from oracle_radar.bench.parallel import flat_map
from oracle_radar.sim.people import TRAJECTORY_KINDS
from oracle_radar.sim.simulate import Scenario

#: Sequences in the paper's campaign (Sec. V-B).
PAPER_SEQUENCES = 55


def _seed(rep: int, setup: int, people: int, kind: str) -> int:
    # the seed scheme of `oracle bench calibration` / `fusion`: repetition 0 of a cell is the
    # same sequence there and here
    return 1000 * rep + 100 * setup + 10 * people + TRAJECTORY_KINDS.index(kind)


def paper_dataset(n_sequences: int = PAPER_SEQUENCES, duration_s: float = 40.0) -> list[Scenario]:
    """``n_sequences`` sequences over the 2 setups x 6 kinds x 1-3 people (36 cells).

    Cells are taken in the order people 3, 2, 1 (then setup, then kind) and repeated with the
    next seed until ``n_sequences`` are drawn: the paper's 55 are the 36 cells once, plus a
    second sequence of the 12 three-person and the first 7 two-person cells (crowded scenes
    are the informative ones)."""
    cells = [(s, k, n) for n in (3, 2, 1) for s in (1, 2) for k in TRAJECTORY_KINDS]
    out = []
    for i in range(n_sequences):
        s, k, n = cells[i % len(cells)]
        rep = i // len(cells)
        out.append(
            Scenario(
                setup=s, trajectory=k, n_people=n, duration_s=duration_s, seed=_seed(rep, s, n, k)
            )
        )
    return out


def quick_dataset(duration_s: float = 20.0) -> list[Scenario]:
    """Two sequences (one per setup; 3 and 2 people) of ``duration_s``: the ``--quick``
    subset."""
    return [
        Scenario(
            setup=1,
            trajectory="free",
            n_people=3,
            duration_s=duration_s,
            seed=_seed(0, 1, 3, "free"),
        ),
        Scenario(
            setup=2,
            trajectory="parallel",
            n_people=2,
            duration_s=duration_s,
            seed=_seed(0, 2, 2, "parallel"),
        ),
    ]


@dataclass
class AccuracyResults:
    scenarios: list[Scenario]
    calibration: list[CalScore] = field(default_factory=list)
    fusion: list[FusionScore] = field(default_factory=list)  # T_c = T_s, all combos, baselines
    sweep: list[FusionScore] = field(default_factory=list)  # r1, r2, r3 at each T_c / T_s


def _job(args) -> list[tuple[str, object]]:
    scenario, baselines, fusion = args
    out: list[tuple[str, object]] = [
        ("calibration", s) for s in score_calibration(scenario, ("old", "new", "ours"))
    ]
    out += [
        ("fusion", s)
        for s in score_fusion(scenario, rules=METHODS, baselines=baselines, fusion=fusion)
    ]
    out += [
        ("sweep", s)
        for s in score_fusion(
            scenario,
            rules=("decorrelation", "paper"),
            slot_ratios=SWEEP_RATIOS,
            combos=[("r1", "r2", "r3")],
            calibrate=True,
            fusion=fusion,
        )
    ]
    return out


def run_accuracy(
    scenarios: list[Scenario],
    workers: int = 1,
    baselines: tuple[str, ...] = ("naive", "stonesoup"),
    progress: bool = True,
    fusion: dict | None = None,
) -> AccuracyResults:
    """The campaign on ``scenarios``; ``fusion``: :class:`FusionConfig` settings that
    replace the defaults of our association's methods (the paper's keeps its own)."""
    tagged = flat_map(
        _job,
        [(s, baselines, fusion) for s in scenarios],
        workers,
        progress="sequences" if progress else None,
    )
    res = AccuracyResults(list(scenarios))
    for kind, score in tagged:
        getattr(res, kind).append(score)
    return res


# --------------------------------------------------------------------------- summaries

#: Fig. 11's radar combinations in setup-1 (radar numbers as in the paper's Fig. 7).
FIG11_COMBOS = {
    "facing (1,3)": ("r1", "r3"),
    "perpendicular (2,3)": ("r2", "r3"),
    "all three (1,2,3)": ("r1", "r2", "r3"),
}


def _stats(sel: list[FusionScore]) -> dict[str, float]:
    mota = np.array([100 * s.mota for s in sel])
    motp = np.array([s.motp_m for s in sel if np.isfinite(s.motp_m)])
    idf1 = np.array([100 * s.idf1 for s in sel if np.isfinite(s.idf1)])
    nan = float("nan")
    return {
        "mota": float(mota.mean()) if len(mota) else nan,
        "mota_median": float(np.median(mota)) if len(mota) else nan,
        "motp": float(motp.mean()) if len(motp) else nan,
        "motp_median": float(np.median(motp)) if len(motp) else nan,
        "idf1": float(idf1.mean()) if len(idf1) else nan,
        "runs": len(sel),
    }


def summarize_fig11(scores: list[FusionScore], label: str = "SF") -> dict:
    """kind -> combination name -> stats (+ per-run MOTA/MOTP lists), setup-1 sequences."""
    out: dict = {}
    for kind in TRAJECTORY_KINDS:
        row = {}
        for name, combo in FIG11_COMBOS.items():
            sel = select(scores, poses=label, setup=1, trajectory=kind, radars=combo)
            if sel:
                st = _stats(sel)
                st["mota_runs"] = [100 * s.mota for s in sel]
                st["motp_runs"] = [s.motp_m for s in sel]
                row[name] = st
        if row:
            out[kind] = row
    return out


def best_single(scores: list[FusionScore]) -> dict[tuple, float]:
    """(setup, trajectory, seed, radars) -> best single-radar MOTA among the radars."""
    single = {
        (s.setup, s.trajectory, s.seed, s.radars[0]): s.mota for s in scores if len(s.radars) == 1
    }
    return {
        (s.setup, s.trajectory, s.seed, s.radars): max(
            single[(s.setup, s.trajectory, s.seed, r)] for r in s.radars
        )
        for s in scores
        if len(s.radars) > 1
    }


def summarize_baselines(scores: list[FusionScore], n_radars: int = 3) -> dict:
    """(people, poses) -> method -> stats, on the ``n_radars`` combinations; each method also
    reports in how many runs its MOTA beats the combination's best single radar."""
    best = best_single(scores)
    methods = sorted({s.rule for s in scores if len(s.radars) == n_radars})
    order = ["decorrelation", "ci", "paper", "naive", "stonesoup"]
    methods = [m for m in order if m in methods] + [m for m in methods if m not in order]
    out: dict = {}
    for n in sorted({s.n_people for s in scores}):
        for label in ("GT", "SF"):
            row: dict = {}
            for m in methods:
                sel = select(scores, n_people=n, n_radars=n_radars, poses=label, rule=m)
                if not sel:
                    continue
                st = _stats(sel)
                st["beats_best_single"] = int(
                    sum(s.mota > best[(s.setup, s.trajectory, s.seed, s.radars)] for s in sel)
                )
                row[m] = st
            if row:
                keys = {
                    (s.setup, s.trajectory, s.seed, s.radars)
                    for s in scores
                    if s.n_people == n and len(s.radars) == n_radars and s.poses == label
                }
                b = np.array([100 * best[k] for k in keys])
                row["best single radar"] = {
                    "mota": float(b.mean()),
                    "mota_median": float(np.median(b)),
                    "motp": float("nan"),
                    "motp_median": float("nan"),
                    "idf1": float("nan"),
                    "runs": len(b),
                    "beats_best_single": 0,
                }
                out[(n, label)] = row
    return out
