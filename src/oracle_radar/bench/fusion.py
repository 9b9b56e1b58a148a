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
from oracle_radar.fusion.config import CONSISTENCY_GATE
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


# --------------------------------------------------------------------------- tuning

#: The fusion center's variants `oracle bench tune-fusion` compares: name -> a function of the
#: slot length and the room's walls (a polygon in the central frame) returning its config.
#: The default was chosen with this table.
FUSION_VARIANTS = {
    "paper's association (A_th 18, merge at 0.35 m)": lambda T, room: FusionConfig.paper(slot_s=T),
    "paper's association, A_th 50": lambda T, room: FusionConfig.paper(
        slot_s=T, gate=50.0, absorb_gate=50.0
    ),
    "paper's association, suppression instead of merging": lambda T, room: FusionConfig.paper(
        slot_s=T, merge_distance_m=0.0, suppress_distance_m=0.35
    ),
    "GNN, A_th 18 at every slot length": lambda T, room: FusionConfig(
        slot_s=T, gate=18.0, absorb_gate=18.0, gate_slot_s=None
    ),
    "GNN, A_th 50 at every slot length": lambda T, room: FusionConfig(
        slot_s=T, gate=50.0, gate_slot_s=None
    ),
    "GNN, A_th 80, narrowed in long slots as the default's": lambda T, room: FusionConfig(
        slot_s=T, gate=80.0
    ),
    "GNN, A_th 150 at every slot length": lambda T, room: FusionConfig(
        slot_s=T, gate=150.0, gate_slot_s=None
    ),
    "GNN, merging instead of suppression": lambda T, room: FusionConfig(
        slot_s=T, merge_distance_m=0.35, suppress_distance_m=None
    ),
    "GNN, q 1.5": lambda T, room: FusionConfig(slot_s=T, q_accel=1.5),
    "GNN, consistency check": lambda T, room: FusionConfig(
        slot_s=T, consistency_gate=CONSISTENCY_GATE
    ),
    "GNN, lone tracks outside the shared area reported": lambda T, room: FusionConfig(
        slot_s=T, shared_margin_m=None
    ),
    "GNN, central tracks confirmed on 2 of 3 slots": lambda T, room: FusionConfig(
        slot_s=T, confirm_m=2, confirm_n=3
    ),
    "GNN, a second person's tracks absorbed": lambda T, room: FusionConfig(
        slot_s=T, second_person_gate=None
    ),
    "GNN, tracks no radar fed for 0.3 s reported": lambda T, room: FusionConfig(
        slot_s=T, unfed_report_s=None
    ),
    "GNN, the same gates in long slots": lambda T, room: FusionConfig(slot_s=T, gate_slot_s=None),
    "GNN, gates in long slots down to A_th 12": lambda T, room: FusionConfig(
        slot_s=T, gate_floor=12.0
    ),
    "GNN (the default)": lambda T, room: FusionConfig(slot_s=T),
    "GNN, newcomers reported": lambda T, room: FusionConfig(slot_s=T, newcomer_s=None),
    "GNN, newcomers held 3 s": lambda T, room: FusionConfig(slot_s=T, newcomer_s=3.0),
    "GNN, newcomers held 10 s": lambda T, room: FusionConfig(slot_s=T, newcomer_s=10.0),
    "GNN, newcomers held at any age": lambda T, room: FusionConfig(
        slot_s=T, newcomer_s=float("inf")
    ),
    "GNN, newcomers held on one witness": lambda T, room: FusionConfig(
        slot_s=T, newcomer_witnesses=1
    ),
    "GNN, newcomers held on no witness": lambda T, room: FusionConfig(
        slot_s=T, newcomer_witnesses=0
    ),
    "GNN, covariance intersection": lambda T, room: FusionConfig(slot_s=T, rule="ci"),
    "GNN, the room's walls as boundary": lambda T, room: FusionConfig(slot_s=T, boundary=room),
}


def _tune_fusion_one(
    scenario, slot_ratio: float = 1.0, radars: int = 3, names: tuple[str, ...] | None = None
) -> list[tuple[str, float, float, float, int, int]]:
    from oracle_radar.bench.baselines import tuning_inputs

    sim, poses, msgs, T = tuning_inputs(scenario)
    T = T * slot_ratio
    room = sim.poses.poses["r1"].inverse().apply_points(sim.room.polygon())
    out = []
    for combo in itertools.combinations(sorted(poses), radars):
        sub = {r: poses[r] for r in combo}
        mm = [m for m in msgs if m.radar in sub]
        for name in names or FUSION_VARIANTS:
            make = FUSION_VARIANTS[name]
            slots, center = fuse_messages(mm, sub, make(T, tuple(map(tuple, room))))
            tab = slots_to_table(slots)
            r = evaluate_in_world(sim.truth, sim.poses.poses["r1"], tab)
            ids = len(np.unique(tab.ids)) if len(tab) else 0
            fp = r.num_false_positives / max(r.num_objects, 1)
            out.append((name, r.mota, r.motp_m, r.idf1, ids, center.stats.started, fp))
    return out


def tune_fusion(
    workers: int = 1,
    slot_ratio: float = 1.0,
    people: tuple[int, ...] = (3,),
    seeds: int = 1,
    split: str | None = None,
    variants: tuple[str, ...] = ("real",),
    radars: int = 3,
    only: tuple[str, ...] = (),
) -> list[dict]:
    """Every variant of :data:`FUSION_VARIANTS` on radars r1-r3 with their true poses, T_c =
    ``slot_ratio`` T_s; with ``radars`` 2 (1), on each pair of them (each alone: three
    runs a sequence). Without ``split``: the baselines' tuning sequences of the classic
    simulator, 12 per number of ``people`` and seed
    (:func:`~oracle_radar.bench.baselines.tuning_dataset`; by default the 12 of 3 people and
    seeds 5000+). With ``split`` (the protocol's, :mod:`~oracle_radar.bench.splits`): its
    sequences of those people and simulator ``variants``, each with every per-radar tracker.
    Mean MOTA, MOTP, IDF1, reported central ids, central tracks started per sequence, and
    false positives as a share of person-frames. ``only``: just the variants whose names
    contain one of these words."""
    import functools

    from oracle_radar.bench.baselines import tuning_dataset

    if not slot_ratio > 0:
        raise ValueError("slot_ratio must be > 0")
    if not people or any(n < 1 for n in people) or seeds < 1:
        raise ValueError("need at least one number of people (each >= 1) and seeds >= 1")
    if radars not in (1, 2, 3):
        raise ValueError("radars must be 1, 2 or 3 (of r1-r3)")
    if split == "test":
        raise ValueError("the test split chooses nothing: tune on 'tune', confirm on 'validate'")
    names = tuple(n for n in FUSION_VARIANTS if not only or any(w in n for w in only))
    if not names:
        raise ValueError(f"no variant's name contains any of {list(only)}")
    one = functools.partial(_tune_fusion_one, slot_ratio=slot_ratio, radars=radars, names=names)
    if split is not None:
        from oracle_radar.bench.splits import split_scenarios
        from oracle_radar.sensor.plain import TRACKER_KINDS

        seqs = split_scenarios(
            split, trackers=TRACKER_KINDS, people=people, variants=variants, reps=seeds
        )
    else:
        seqs = [sc for rep in range(seeds) for n in people for sc in tuning_dataset(n, rep=rep)]
    rows = flat_map(one, seqs, workers, progress="sequences")
    out = []
    for name in names:
        sel = np.array([r[1:] for r in rows if r[0] == name], dtype=float)
        out.append(
            {
                "variant": name,
                "mota": float(100 * sel[:, 0].mean()),
                "motp_m": float(np.nanmean(sel[:, 1])),
                "idf1": float(100 * np.nanmean(sel[:, 2])),
                "ids": float(sel[:, 3].mean()),
                "started": float(sel[:, 4].mean()),
                "false_positives": float(100 * sel[:, 5].mean()),
                "runs": len(sel),
            }
        )
    return out


#: The kinds of :func:`false_positive_kinds`, in the order it reports them.
FP_KINDS = (
    "duplicate: < 0.35 m from the track that matches the person",
    "duplicate: 0.35-0.5 m",
    "duplicate: 0.5-0.75 m",
    "duplicate: 0.75-1 m",
    "offset: < 1 m from a person no track matches",
    "1-2 m from a person",
    "phantom: > 2 m from everyone",
)


def _fp_kinds_one(scenario) -> list[tuple[str, bool, bool]]:
    """Each fused track-frame of one sequence that matches nobody: its kind
    (:data:`FP_KINDS`), whether it is in the room, whether its track lived >= 2 s."""
    from scipy.optimize import linear_sum_assignment

    from oracle_radar.bench.baselines import tuning_inputs
    from oracle_radar.fusion.region import inside

    sim, poses, msgs, T = tuning_inputs(scenario)
    slots, _ = fuse_messages(msgs, poses, FusionConfig(slot_s=T))
    tab = slots_to_table(slots)
    if not len(tab):
        return []
    xy = sim.poses.poses["r1"].apply_points(tab.xy)
    room = sim.room.polygon()
    ids, first = np.unique(tab.ids, return_index=True)
    last = {i: tab.t[tab.ids == i].max() for i in ids}
    long_lived = {i: last[i] - tab.t[k] >= 2.0 for i, k in zip(ids, first, strict=True)}
    truth_t = np.unique(sim.truth.t)
    out = []
    for t in np.unique(tab.t):
        near_t = truth_t[np.argmin(np.abs(truth_t - t))]
        people = sim.truth.xy[sim.truth.t == near_t]
        here = tab.t == t
        H, hid = xy[here], tab.ids[here]
        D = np.linalg.norm(people[:, None] - H[None], axis=2)
        r, c = linear_sum_assignment(np.where(D < 0.5, D, 1e6))  # CLEAR-MOT's 0.5 m gate
        ok = D[r, c] < 0.5
        match_of = dict(zip(r[ok].tolist(), c[ok].tolist(), strict=True))
        matched = set(match_of.values())
        inroom = inside(H, room)
        for j in range(len(H)):
            if j in matched:
                continue
            k = int(np.argmin(D[:, j])) if len(people) else -1
            d = D[k, j] if k >= 0 else np.inf
            if d < 1.0 and k in match_of:
                dd = float(np.linalg.norm(H[j] - H[match_of[k]]))
                kind = FP_KINDS[int(np.searchsorted([0.35, 0.5, 0.75], dd, side="right"))]
            elif d < 1.0:
                kind = FP_KINDS[4]
            else:
                kind = FP_KINDS[5] if d < 2.0 else FP_KINDS[6]
            out.append((kind, bool(inroom[j]), bool(long_lived[int(hid[j])])))
    return out


def false_positive_kinds(
    split: str,
    *,
    people: tuple[int, ...] = (3,),
    variants: tuple[str, ...] = ("real",),
    trackers: tuple[str, ...] = ("ours",),
    workers: int = 1,
) -> list[dict]:
    """Where the default fusion center's false positives are, on a split's sequences
    (radars r1-r3, true poses, T_c = T_s): every fused track-frame CLEAR-MOT matches to
    nobody (0.5 m), by kind (:data:`FP_KINDS`; a *duplicate* is near a person whom another
    track matches, by its distance to that track), in or outside the room, and whether
    its track lived 2 s or more. Rows with counts and shares of all false positives."""
    from oracle_radar.bench.parallel import flat_map
    from oracle_radar.bench.splits import split_scenarios

    if split == "test":
        raise ValueError("the test split chooses nothing: study on 'tune' or 'validate'")
    seqs = split_scenarios(split, trackers=trackers, people=people, variants=variants)
    rows = flat_map(_fp_kinds_one, seqs, workers, progress="sequences")
    n = max(len(rows), 1)
    out = []
    for kind in FP_KINDS:
        for room in (True, False):
            for lived in (True, False):
                k = sum(1 for r in rows if r == (kind, room, lived))
                if k:
                    out.append(
                        {"kind": kind, "in_room": room, "lived_2s": lived, "track_frames": k,
                         "share": 100 * k / n, "sequences": len(seqs)}
                    )  # fmt: skip
    return out
