"""The paper's Tab. 2 / Fig. 8 and Fig. 10 on the simulator: fused tracking accuracy.

For every sequence, every combination of 1, 2, 3 (and 4) of the 4 radars is fused and scored
with CLEAR-MOT against the truth (0.5 m gate), with the true poses ("GT") and with poses
self-calibrated from the same sequence ("SF", our calibrator, all 4 radars, reference r1).
A radar combination whose self-calibration left a radar unplaced is fused without it and
counted as such. One radar alone is the per-radar tracker itself (the paper's 1R column).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from oracle_radar.bench.parallel import flat_map
from oracle_radar.calibration import Calibrator
from oracle_radar.calibration.calibrator import median_frame_period
from oracle_radar.fusion import FusionConfig, fuse_messages, slots_to_table
from oracle_radar.metrics.clear import clear_mot, frames_from_messages
from oracle_radar.metrics.evaluate import evaluate_in_world
from oracle_radar.sim.cache import cached_simulate
from oracle_radar.sim.simulate import Scenario

#: The paper's Tab. 2 (self-calibrated poses): (people, radars) -> (MOTA %, MOTP m)
PAPER_TAB2 = {
    (1, 1): (95, 0.10),
    (1, 2): (97, 0.21),
    (1, 3): (97, 0.20),
    (2, 1): (74, 0.12),
    (2, 2): (90, 0.25),
    (2, 3): (94, 0.26),
    (3, 1): (60, 0.18),
    (3, 2): (77, 0.31),
    (3, 3): (87, 0.23),
}


@dataclass(frozen=True)
class FusionScore:
    setup: int
    trajectory: str
    n_people: int
    seed: int
    radars: tuple[str, ...]
    poses: str  # "GT" or "SF"
    rule: str
    slot_ratio: float
    mota: float
    motp_m: float
    switches: int
    misses: int
    false_positives: int
    placed: int  # radars of the combination that had a pose
    objects: int = 0  # person-frames of the truth in the run
    idf1: float = float("nan")
    duration_s: float = float("nan")
    variant: str = ""  # the simulator's (bench.splits), where known
    tracker: str = "ours"  # the per-radar tracker (Scenario.tracker_kind)


def score_fusion(
    scenario: Scenario,
    *,
    max_radars: int = 4,
    rules=("decorrelation",),
    slot_ratios=(1.0,),
    combos: Iterable[tuple[str, ...]] | None = None,
    calibrate: bool = True,
    baselines: Iterable[str] = (),
    baseline_sizes: Iterable[int] = (3,),
    fusion: dict | None = None,
) -> list[FusionScore]:
    """Score every radar combination of one sequence (see the module text).

    ``rules`` are the fusion center's rules; ``baselines`` (``naive``, ``stonesoup``) run on
    the combinations of ``baseline_sizes`` radars, at T_c = T_s, with the same poses and
    inputs. A score's ``rule`` names the method. ``fusion``: :class:`FusionConfig` settings
    that replace the defaults of our association's methods (see :func:`method_config`)."""
    from oracle_radar.bench.baselines import fuse_baseline

    sim = cached_simulate(scenario)
    names = [s.name for s in sim.sites]
    truth_rel = sim.poses.relative_to(names[0])
    pose_sets = {"GT": truth_rel.poses}
    if calibrate:
        pose_sets["SF"] = Calibrator(reference=names[0]).fit(sim.messages).poses_.poses
    if combos is None:
        combos = [c for k in range(1, max_radars + 1) for c in itertools.combinations(names, k)]
    baselines, baseline_sizes = tuple(baselines), set(baseline_sizes)
    by_radar = {r: [m for m in sim.messages if m.radar == r] for r in names}
    out = []
    for combo in combos:
        for label, poses in pose_sets.items():
            placed = tuple(r for r in combo if r in poses)
            methods = list(rules)
            if len(combo) in baseline_sizes:
                methods += baselines
            for rule in methods:
                for ratio in slot_ratios if rule in rules else (1.0,):
                    if len(combo) == 1:  # the radar's own tracker, mapped with its pose
                        if label == "SF" or rule != rules[0] or ratio != slot_ratios[0]:
                            continue
                        r = clear_mot(
                            frames_from_messages(
                                sim.truth, by_radar[combo[0]], sim.poses.poses[combo[0]]
                            )
                        )
                    else:
                        msgs = [m for r_ in placed for m in by_radar[r_]]
                        if not placed or names[0] not in poses:
                            continue
                        # T_s as `oracle fuse` measures it: the median frame period of the
                        # fused radars' messages
                        T_s = median_frame_period(msgs)
                        sub = {r_: poses[r_] for r_ in placed}
                        if rule in rules:
                            cfg = method_config(rule, ratio * T_s, fusion)
                            slots, _ = fuse_messages(msgs, sub, cfg)
                            tab = slots_to_table(slots)
                        else:
                            tab = fuse_baseline(rule, msgs, sub, T_s)
                        r = evaluate_in_world(sim.truth, sim.poses.poses[names[0]], tab)
                    out.append(
                        FusionScore(
                            scenario.setup,
                            scenario.trajectory,
                            scenario.n_people,
                            scenario.seed,
                            combo,
                            label,
                            rule,
                            ratio,
                            r.mota,
                            r.motp_m,
                            r.num_switches,
                            r.num_misses,
                            r.num_false_positives,
                            len(placed),
                            r.num_objects,
                            r.idf1,
                            scenario.duration_s,
                        )
                    )
    return out


#: The fusion center's methods the benchmark scores: our default association ("gnn") with
#: information decorrelation or covariance intersection, and the paper's association.
METHODS = ("decorrelation", "ci", "paper")


def method_config(method: str, slot_s: float, fusion: dict | None = None) -> FusionConfig:
    """The :class:`FusionConfig` of a benchmark method (:data:`METHODS`); ``fusion``
    replaces settings of our association's methods (the paper's keeps its own)."""
    if method == "paper":
        return FusionConfig.paper(slot_s=slot_s)
    return FusionConfig(slot_s=slot_s, rule=method, **(fusion or {}))


def select(
    scores: Iterable[FusionScore],
    *,
    n_people: int | None = None,
    n_radars: int | None = None,
    poses: str | None = None,
    rule: str | None = "decorrelation",
    slot_ratio: float | None = 1.0,
    **fields,
) -> list[FusionScore]:
    """The scores matching every criterion given (None: any); ``fields``: other attributes
    that must be equal (e.g. ``setup=1``, ``radars=("r1", "r3")``)."""
    return [
        s
        for s in scores
        if (n_people is None or s.n_people == n_people)
        and (n_radars is None or len(s.radars) == n_radars)
        and (poses is None or s.poses == poses)
        and (rule is None or s.rule == rule)
        and (slot_ratio is None or s.slot_ratio == slot_ratio)
        and all(getattr(s, k) == v for k, v in fields.items())
    ]


def _run(args):
    scenario, kw = args
    return score_fusion(scenario, **kw)


def run_fusion_bench(scenarios: list[Scenario], workers: int = 1, **kw) -> list[FusionScore]:
    jobs = [(s, kw) for s in scenarios]
    return flat_map(_run, jobs, workers)


def summarize_tab2(scores: list[FusionScore], rule: str = "decorrelation") -> dict:
    """(people, radars, poses) -> mean/std MOTA (%) and MOTP (m) over sequences and combos."""
    out: dict = {}
    keys = sorted(
        {
            (s.n_people, len(s.radars), s.poses)
            for s in scores
            if s.rule == rule and s.slot_ratio == 1.0
        }
    )
    for n, k, label in keys:
        sel = select(scores, n_people=n, n_radars=k, poses=label, rule=rule)
        mota = np.array([100 * s.mota for s in sel])
        motp = np.array([s.motp_m for s in sel if np.isfinite(s.motp_m)])
        out[(n, k, label)] = {
            "mota": float(mota.mean()),
            "mota_std": float(mota.std()),
            "motp": float(motp.mean()) if len(motp) else float("nan"),
            "motp_std": float(motp.std()) if len(motp) else float("nan"),
            "runs": len(sel),
        }
    return out


def format_tab2(summary: dict) -> str:
    lines = [
        "| people | radars | poses | MOTA % | MOTP m | runs | paper MOTA % | paper MOTP m |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (n, k, label), s in summary.items():
        pm, pp = PAPER_TAB2.get((n, k), (float("nan"), float("nan")))
        has = (n, k) in PAPER_TAB2 and (label == "SF" or k == 1)
        paper = f"{pm:.0f} | {pp:.2f}" if has else "- | -"
        lines.append(
            f"| {n} | {k} | {label if k > 1 else 'own'} | {s['mota']:.1f} ± "
            f"{s['mota_std']:.1f} | {s['motp']:.3f} ± {s['motp_std']:.3f} | "
            f"{s['runs']} | {paper} |"
        )
    return "\n".join(lines)


def best_single_check(
    scores: list[FusionScore], n_people: int = 3, n_radars: int = 3, label: str = "SF"
) -> tuple[int, int]:
    """In how many (sequence, 3-radar combination) runs the fused MOTA beats the best of the
    combination's single radars: (wins, runs)."""
    single = {
        (s.setup, s.trajectory, s.seed, s.radars[0]): s.mota
        for s in scores
        if len(s.radars) == 1 and s.n_people == n_people
    }
    wins = runs = 0
    for s in select(scores, n_people=n_people, n_radars=n_radars, poses=label):
        best = max(single[(s.setup, s.trajectory, s.seed, r)] for r in s.radars)
        runs += 1
        wins += s.mota > best
    return wins, runs


#: The slot-length ratios T_c / T_s of the paper's Fig. 10.
SWEEP_RATIOS = (0.2, 0.5, 0.8, 1.0, 2.0, 3.0, 5.0, 10.0, 25.0)


def run_slot_sweep(
    scenarios: list[Scenario], workers: int = 1, ratios=SWEEP_RATIOS
) -> list[FusionScore]:
    """Fig. 10: radars r1, r2, r3 fused with the true poses at each T_c / T_s."""
    return run_fusion_bench(
        scenarios, workers, slot_ratios=ratios, combos=[("r1", "r2", "r3")], calibrate=False
    )


def summarize_sweep(
    scores: list[FusionScore], label: str = "GT", rule: str = "decorrelation"
) -> dict[float, dict[str, float]]:
    """T_c / T_s -> mean/std MOTA (%) and MOTP (m), mean IDF1 (%) and identity switches
    per run of the 3-radar runs of method ``rule`` with ``label`` poses."""
    out = {}
    for ratio in sorted({s.slot_ratio for s in scores}):
        sel = select(scores, n_radars=3, poses=label, rule=rule, slot_ratio=ratio)
        if not sel:
            continue
        mota = np.array([100 * s.mota for s in sel])
        motp = np.array([s.motp_m for s in sel if np.isfinite(s.motp_m)])
        out[ratio] = {
            "mota": float(mota.mean()),
            "mota_std": float(mota.std()),
            "motp": float(motp.mean()),
            "motp_std": float(motp.std()),
            "idf1": float(100 * np.nanmean([s.idf1 for s in sel])),
            "switches": float(np.mean([s.switches for s in sel])),
            "runs": len(sel),
        }
    return out


def format_sweep(summary: dict[float, dict[str, float]]) -> str:
    best = max(s["mota"] for s in summary.values())
    lines = [
        "| T_c / T_s | MOTA % | MOTP m | below best MOTA (points) | IDF1 % | switches per run "
        "| runs |",
        "|---|---|---|---|---|---|---|",
    ]
    for r, s in summary.items():
        lines.append(
            f"| {r:g} | {s['mota']:.1f} ± {s['mota_std']:.1f} | {s['motp']:.3f} ± "
            f"{s['motp_std']:.3f} | {best - s['mota']:.1f} | {s['idf1']:.1f} | "
            f"{s['switches']:.2f} | {s['runs']} |"
        )
    return "\n".join(lines)


def error_mix(
    scores: list[FusionScore],
    n_people: int = 3,
    n_radars: int = 3,
    label: str = "GT",
    rule: str = "decorrelation",
) -> dict[str, float]:
    """Misses, false positives and switches as percentages of person-frames, over the runs
    of one (people, radars, poses) cell at T_c = T_s."""
    sel = select(scores, n_people=n_people, n_radars=n_radars, poses=label, rule=rule)
    objects = sum(s.objects for s in sel)
    if not objects:
        return {}
    return {
        k: 100.0 * sum(getattr(s, k) for s in sel) / objects
        for k in ("misses", "false_positives", "switches")
    }
