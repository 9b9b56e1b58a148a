"""The held-out campaign: `oracle bench accuracy --split tune|validate|test`.

On every sequence of a split (:mod:`oracle_radar.bench.splits`), for each per-radar tracker:

- **calibration**: every subset of 2, 3 and 4 radars that holds the reference r1 is
  self-calibrated with the defaults; each other radar of the subset is a *placement*: placed
  (with its error against the truth and the standard deviations the calibration states for
  it) or refused (with the reason);
- **fusion**: every combination of 2, 3 and 4 radars with r1, with the true poses ("GT")
  and with the poses self-calibrated from all four ("SF"), with the default settings and
  no boundary; each radar alone is its own tracker's output (the best of a combination's
  radars is what its fusion must beat);
- optionally, Stone Soup's trackers (its Kalman and its Chernoff track-fusion updaters) on
  radars r1-r3 of the 3-person sequences (a second's fusion there is several seconds of
  Stone Soup), beside ours without its reporting filters (the peers have none).

Everything is scored against every person in the room (CLEAR-MOT, 0.5 m).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from dataclasses import asdict, dataclass

import numpy as np

from oracle_radar.bench.fusion import FusionScore
from oracle_radar.bench.parallel import flat_map
from oracle_radar.bench.splits import variant_of
from oracle_radar.sim.simulate import Scenario

#: Our fusion center without its reporting filters (mirror images, bounces, the shared area, tracks
#: no radar feeds, duplicates), to set beside peers that have none.
NO_FILTERS = {
    "mirror_s": None,
    "bounce_s": None,
    "shared_margin_m": None,
    "unfed_report_s": None,
    "suppress_distance_m": None,
    "newcomer_s": None,
}

#: A placement off by more than this (m, deg) is a gross failure.
GROSS_M, GROSS_DEG = 0.5, 5.0


@dataclass(frozen=True)
class Placement:
    """One radar of one calibrated subset."""

    setup: int
    trajectory: str
    n_people: int
    seed: int
    variant: str
    tracker: str
    radars: tuple[str, ...]  # the calibrated subset (reference first)
    radar: str
    placed: bool
    reason: str  # why not placed ("" when placed)
    error_m: float = float("nan")
    error_deg: float = float("nan")
    std_m: float = float("nan")  # stated: sqrt(std_x^2 + std_y^2)
    std_deg: float = float("nan")

    @property
    def gross(self) -> bool:
        return self.placed and (self.error_m > GROSS_M or self.error_deg > GROSS_DEG)

    @property
    def honest(self) -> bool:
        """The true error within 3 of the stated standard deviations, in position and in
        orientation."""
        return self.placed and self.error_m <= 3 * self.std_m and self.error_deg <= 3 * self.std_deg


def _placements(
    sim, scenario: Scenario, tracker: str, var: str, calibration: dict | None = None
) -> tuple[list, dict]:
    from oracle_radar.calibration import CalibrationConfig, Calibrator
    from oracle_radar.calibration.calibrator import CalibrationError
    from oracle_radar.metrics.calibration import pose_errors

    names = [s.name for s in sim.sites]
    ref = names[0]
    out, full = [], {}
    for k in range(len(names), 1, -1):
        for sub in itertools.combinations(names[1:], k - 1):
            radars = (ref, *sub)
            try:
                cal = Calibrator(
                    reference=ref,
                    radars=list(radars),
                    config=CalibrationConfig(**(calibration or {})),
                ).fit(sim.messages)
            except CalibrationError as exc:
                reasons = dict.fromkeys(sub, str(exc))
                poses, errs, info = {}, {}, {}
            else:
                poses = cal.poses_.poses
                errs = pose_errors(cal.poses_, sim.poses, ref)
                info = cal.poses_.info
                reasons = cal.unreachable_
            if k == len(names):
                full = dict(poses)
            for r in sub:
                key = (scenario.setup, scenario.trajectory, scenario.n_people, scenario.seed)
                head = (*key, var, tracker, radars, r)
                if r in poses:
                    i = info[r]
                    out.append(
                        Placement(
                            *head,
                            True,
                            "",
                            errs[r]["position_m"],
                            errs[r]["orientation_deg"],
                            float(np.hypot(i["std_x_m"], i["std_y_m"])),
                            float(i["std_theta_deg"]),
                        )
                    )
                else:
                    out.append(Placement(*head, False, str(reasons.get(r, "not placed"))))
    return out, full


def score_sequence(
    scenario: Scenario,
    baselines: Iterable[str] = (),
    fusion: dict | None = None,
    calibration_only: bool = False,
    calibration: dict | None = None,
) -> list[tuple[str, object]]:
    """The campaign's records of one sequence (module text): ``("placement", Placement)``
    and (unless ``calibration_only``) ``("fusion", FusionScore)`` pairs. A combination
    fused with the self-calibrated poses fuses the radars that were placed: the reference
    alone where none other was (what a user of that calibration gets)."""
    from oracle_radar.bench.baselines import fuse_baseline
    from oracle_radar.calibration.calibrator import median_frame_period
    from oracle_radar.fusion import FusionConfig, fuse_messages, slots_to_table
    from oracle_radar.metrics.clear import clear_mot, frames_from_messages
    from oracle_radar.metrics.evaluate import evaluate_in_world
    from oracle_radar.sim.cache import cached_simulate

    sim = cached_simulate(scenario)
    var, tracker = variant_of(scenario), scenario.tracker_kind
    placements, sf = _placements(sim, scenario, tracker, var, calibration)
    names = [s.name for s in sim.sites]
    ref = names[0]
    pose_sets = {"GT": sim.poses.relative_to(ref).poses, "SF": sf}
    by_radar = {r: [m for m in sim.messages if m.radar == r] for r in names}
    key = (scenario.setup, scenario.trajectory, scenario.n_people, scenario.seed)

    def score(radars, label, rule, r, placed) -> FusionScore:
        return FusionScore(
            *key,
            tuple(radars),
            label,
            rule,
            1.0,
            r.mota,
            r.motp_m,
            r.num_switches,
            r.num_misses,
            r.num_false_positives,
            placed,
            r.num_objects,
            r.idf1,
            scenario.duration_s,
            var,
            tracker,
        )

    out: list[tuple[str, object]] = [("placement", p) for p in placements]
    if calibration_only:
        return out
    for r in names:  # each radar alone: its own tracker, mapped with its true pose
        res = clear_mot(frames_from_messages(sim.truth, by_radar[r], sim.poses.poses[r]))
        out.append(("fusion", score((r,), "own", "single", res, 1)))
    combos = [(ref, *c) for k in range(1, len(names)) for c in itertools.combinations(names[1:], k)]
    for combo in combos:
        for label, poses in pose_sets.items():
            placed = [r for r in combo if r in poses]
            if label == "GT" and len(placed) < 2:
                continue
            msgs = [m for r in placed for m in by_radar[r]]
            T_s = median_frame_period(msgs)
            sub = {r: poses[r] for r in placed}
            slots, _ = fuse_messages(msgs, sub, FusionConfig(slot_s=T_s, **(fusion or {})))
            res = evaluate_in_world(sim.truth, sim.poses.poses[ref], slots_to_table(slots))
            out.append(("fusion", score(combo, label, "ours", res, len(placed))))
            if combo == ("r1", "r2", "r3") and scenario.n_people == 3 and baselines:
                # the peers have no reporting filters: ours without its, beside them
                bare = FusionConfig(slot_s=T_s, **(fusion or {}), **NO_FILTERS)
                slots, _ = fuse_messages(msgs, sub, bare)
                res = evaluate_in_world(sim.truth, sim.poses.poses[ref], slots_to_table(slots))
                out.append(("fusion", score(combo, label, "ours-unfiltered", res, len(placed))))
                for b in baselines:
                    tab = fuse_baseline(b, msgs, sub, T_s)
                    res = evaluate_in_world(sim.truth, sim.poses.poses[ref], tab)
                    out.append(("fusion", score(combo, label, b, res, len(placed))))
    return out


def _job(args):
    return score_sequence(*args)


@dataclass
class SplitResults:
    split: str
    scenarios: list[Scenario]
    placements: list[Placement]
    fusion: list[FusionScore]


def run_split(
    split: str,
    scenarios: list[Scenario],
    workers: int = 1,
    baselines: Iterable[str] = (),
    fusion: dict | None = None,
    progress: bool = True,
    calibration_only: bool = False,
    calibration: dict | None = None,
) -> SplitResults:
    """The campaign (module text) on ``scenarios`` of ``split``; ``fusion`` and
    ``calibration``: FusionConfig and CalibrationConfig settings that replace the defaults
    (a study, never the headline); ``calibration_only``: the placements alone."""
    tagged = flat_map(
        _job,
        [(s, tuple(baselines), fusion, calibration_only, calibration) for s in scenarios],
        workers,
        progress="sequences" if progress else None,
    )
    return SplitResults(
        split,
        list(scenarios),
        [x for k, x in tagged if k == "placement"],
        [x for k, x in tagged if k == "fusion"],
    )


# --------------------------------------------------------------------------- summaries


def _run_key(s) -> tuple:
    return (s.setup, s.trajectory, s.n_people, s.seed, s.variant, s.tracker)


def best_single(scores: list[FusionScore]) -> dict[tuple, float]:
    """(run key, radars) -> the best MOTA of the combination's radars alone."""
    own = {(*_run_key(s), s.radars[0]): s.mota for s in scores if s.rule == "single"}
    return {
        (*_run_key(s), s.radars): max(own[(*_run_key(s), r)] for r in s.radars)
        for s in scores
        if s.rule != "single"
    }


def fusion_table(scores: list[FusionScore]) -> list[dict]:
    """One row per (variant, tracker, method, poses, people, radars): mean MOTA, MOTP,
    IDF1 (%), false positives and misses (% of person-frames), switches per run, and in how
    many runs the fusion beat the combination's best single radar."""
    best = best_single(scores)
    rows = []
    keys = sorted(
        {(s.variant, s.tracker, s.rule, s.poses, s.n_people, len(s.radars)) for s in scores},
        key=lambda k: (k[0], k[1], k[2] != "ours", k[2], k[3], k[4], k[5]),
    )
    for v, trk, rule, label, n, k in keys:
        sel = [
            s
            for s in scores
            if (s.variant, s.tracker, s.rule, s.poses, s.n_people, len(s.radars))
            == (v, trk, rule, label, n, k)
        ]
        obj = sum(s.objects for s in sel)
        motp = [s.motp_m for s in sel if np.isfinite(s.motp_m)]
        row = {
            "variant": v,
            "tracker": trk,
            "method": rule,
            "poses": label,
            "people": n,
            "radars": k,
            "mota": float(100 * np.mean([s.mota for s in sel])),
            "mota_min": float(100 * np.min([s.mota for s in sel])),
            "motp_m": float(np.mean(motp)) if motp else float("nan"),
            "idf1": float(100 * np.nanmean([s.idf1 for s in sel])),
            "fp_pct": float(100 * sum(s.false_positives for s in sel) / obj) if obj else 0.0,
            "miss_pct": float(100 * sum(s.misses for s in sel) / obj) if obj else 0.0,
            "switches": float(np.mean([s.switches for s in sel])),
            "runs": len(sel),
        }
        if rule != "single":
            row["beats_best_single"] = int(
                sum(s.mota > best[(*_run_key(s), s.radars)] for s in sel)
            )
        rows.append(row)
    return rows


def calibration_table(placements: list[Placement]) -> list[dict]:
    """Per (variant, tracker) and in all: placements, placed, gross, honest (error within
    3 stated stds) and the median errors."""
    rows = []
    groups = sorted({(p.variant, p.tracker) for p in placements})
    for v, trk in [*groups, ("all", "all")]:
        sel = [p for p in placements if v == "all" or (p.variant, p.tracker) == (v, trk)]
        placed = [p for p in sel if p.placed]
        rows.append(
            {
                "variant": v,
                "tracker": trk,
                "placements": len(sel),
                "placed": len(placed),
                "refused": len(sel) - len(placed),
                "gross": int(sum(p.gross for p in placed)),
                "honest_pct": float(100 * np.mean([p.honest for p in placed]))
                if placed
                else float("nan"),
                "median_m": float(np.median([p.error_m for p in placed]))
                if placed
                else float("nan"),
                "median_deg": float(np.median([p.error_deg for p in placed]))
                if placed
                else float("nan"),
                "worst_m": float(max((p.error_m for p in placed), default=float("nan"))),
                "worst_deg": float(max((p.error_deg for p in placed), default=float("nan"))),
            }
        )
    return rows


def targets(res: SplitResults) -> list[str]:
    """The issue's targets, each with the figure measured and whether it is met."""
    rows = fusion_table(res.fusion)
    out = []
    for r in rows:
        if (r["method"], r["poses"], r["people"], r["radars"], r["variant"]) == (
            "ours",
            "SF",
            3,
            3,
            "real",
        ):
            ok = r["mota"] >= 95 and r["motp_m"] <= 0.15 and r["idf1"] >= 85
            out.append(
                f"3 people, 3 radars, self-calibrated, {r['tracker']} tracker: MOTA "
                f"{r['mota']:.1f} %, MOTP {r['motp_m']:.3f} m, IDF1 {r['idf1']:.1f} % "
                f"(target 95 / 0.15 / 85: {'met' if ok else 'NOT met'})"
            )
    ours = [s for s in res.fusion if s.rule == "ours" and s.poses == "SF"]
    obj = sum(s.objects for s in ours)
    if obj:
        fp = 100 * sum(s.false_positives for s in ours) / obj
        out.append(
            f"false positives, every fused run (self-calibrated): {fp:.1f} % of person-frames "
            f"(target <= 2: {'met' if fp <= 2 else 'NOT met'})"
        )
    best = best_single(res.fusion)
    for label in ("GT", "SF"):
        sel = [s for s in res.fusion if s.rule == "ours" and s.poses == label]
        if not sel:
            continue
        wins = sum(s.mota > best[(*_run_key(s), s.radars)] for s in sel)
        out.append(
            f"fused above the best single radar ({label}): {wins} of {len(sel)} runs "
            f"(target: all{' met' if wins == len(sel) else ', NOT met'})"
        )
    cal = calibration_table(res.placements)[-1]
    if cal["placements"]:
        ok = cal["gross"] == 0 and cal["honest_pct"] >= 95
        out.append(
            f"calibration: {cal['placed']} of {cal['placements']} placements made, "
            f"{cal['gross']} off by > {GROSS_M} m or {GROSS_DEG} deg, "
            f"{cal['honest_pct']:.1f} % within 3 stated stds (target 0 and >= 95 %: "
            f"{'met' if ok else 'NOT met'})"
        )
    return out


def results_json(res: SplitResults, command: str) -> dict:
    return {
        "command": command,
        "split": res.split,
        "sequences": len({(s.setup, s.trajectory, s.n_people, s.seed) for s in res.scenarios}),
        "targets": targets(res),
        "fusion_table": fusion_table(res.fusion),
        "calibration_table": calibration_table(res.placements),
        "fusion": [asdict(s) for s in res.fusion],
        "placements": [asdict(p) for p in res.placements],
    }


# --------------------------------------------------------------------------- report


def _f(x: float, fmt: str) -> str:
    return "-" if not np.isfinite(x) else format(x, fmt)


def format_fusion_table(rows: list[dict], radars: tuple[int, ...] = (1, 2, 3, 4)) -> str:
    lines = [
        "| variant | tracker | method | poses | people | radars | MOTA % (worst run) | MOTP m "
        "| IDF1 % | FP % | misses % | switches per run | above best single radar |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r["radars"] not in radars:
            continue
        beats = f"{r['beats_best_single']} / {r['runs']}" if "beats_best_single" in r else "-"
        lines.append(
            f"| {r['variant']} | {r['tracker']} | {r['method']} | {r['poses']} | {r['people']} "
            f"| {r['radars']} | {r['mota']:.1f} ({r['mota_min']:.1f}) | {_f(r['motp_m'], '.3f')} "
            f"| {_f(r['idf1'], '.1f')} | {r['fp_pct']:.1f} | {r['miss_pct']:.1f} "
            f"| {r['switches']:.1f} | {beats} |"
        )
    return "\n".join(lines)


def format_calibration_table(rows: list[dict]) -> str:
    lines = [
        "| variant | tracker | placements | placed | refused | off > 0.5 m or 5 deg "
        "| within 3 stated stds % | median m | median deg | worst m | worst deg |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['tracker']} | {r['placements']} | {r['placed']} "
            f"| {r['refused']} | {r['gross']} | {_f(r['honest_pct'], '.1f')} "
            f"| {_f(r['median_m'], '.3f')} | {_f(r['median_deg'], '.2f')} "
            f"| {_f(r['worst_m'], '.2f')} | {_f(r['worst_deg'], '.1f')} |"
        )
    return "\n".join(lines)


def refusal_reasons(placements: list[Placement], top: int = 8) -> list[tuple[str, int]]:
    """The most frequent reasons placements were refused, with their counts."""
    from collections import Counter

    return Counter(p.reason for p in placements if not p.placed).most_common(top)


def write_split_report(res: SplitResults, out_dir, command: str) -> dict:
    """``report.md`` and ``results.json`` of a split's campaign in ``out_dir``."""
    import json
    from pathlib import Path

    from oracle_radar.bench.report import _clean, machine

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = results_json(res, command) | {"machine": machine()}
    (out / "results.json").write_text(json.dumps(_clean(data), indent=1) + "\n", "utf-8")
    rows = data["fusion_table"]
    md = [
        f"# Held-out campaign: the *{res.split}* split",
        "",
        f"Command: `{command}`",
        "",
        f"{data['sequences']} sequences of 40 s ({res.split} split, "
        "`oracle_radar.bench.splits`), each with the per-radar trackers listed; default "
        "settings, no boundary; CLEAR-MOT against every person in the room (0.5 m). "
        "GT: true poses; SF: poses self-calibrated from the same sequence (all four radars, "
        "reference r1). FP and misses are percentages of person-frames.",
        "",
        "## Targets",
        "",
        *[f"- {t}" for t in data["targets"]],
        "",
        "## Fusion, 3 radars",
        "",
        format_fusion_table(rows, (3,)),
        "",
        "## Each radar alone (its own tracker)",
        "",
        format_fusion_table(rows, (1,)),
        "",
        "## Fusion, 2 and 4 radars",
        "",
        format_fusion_table(rows, (2, 4)),
        "",
        "## Self-calibration: every subset of 2-4 radars with the reference",
        "",
        format_calibration_table(data["calibration_table"]),
        "",
        "Refused placements, most frequent reasons:",
        "",
        *[f"- {n} x {reason}" for reason, n in refusal_reasons(res.placements)],
        "",
    ]
    (out / "report.md").write_text("\n".join(md), "utf-8")
    return data
