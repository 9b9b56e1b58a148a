"""The fusion center's tuning studies: `oracle bench tune-fusion` (every variant of
:data:`FUSION_VARIANTS` on the tuning sequences or a split's) and `oracle bench
false-positives` (where the default's false positives are, by kind). Neither runs on the
*test* split, which chooses nothing."""

from __future__ import annotations

import itertools

import numpy as np

from oracle_radar.bench.parallel import flat_map
from oracle_radar.fusion import FusionCenter, FusionConfig, fuse_messages, slots_to_table
from oracle_radar.fusion.config import CONSISTENCY_GATE
from oracle_radar.metrics.evaluate import evaluate_in_world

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
    "GNN, wall images reported": lambda T, room: FusionConfig(slot_s=T, mirror_s=None),
    "GNN, bounces reported": lambda T, room: FusionConfig(slot_s=T, bounce_s=None),
    "GNN, bounces held after 0.3 s": lambda T, room: FusionConfig(slot_s=T, bounce_s=0.3),
    "GNN, bounces held after 1 s": lambda T, room: FusionConfig(slot_s=T, bounce_s=1.0),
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
    "GNN, ids not stitched": lambda T, room: FusionConfig(slot_s=T, stitch_s=None),
    "GNN, ids stitched within 2 s": lambda T, room: FusionConfig(slot_s=T, stitch_s=2.0),
    "GNN, ids stitched within 10 s": lambda T, room: FusionConfig(slot_s=T, stitch_s=10.0),
    "GNN, ids stitched from held-back tracks too": lambda T, room: FusionConfig(
        slot_s=T, stitch_hidden=True
    ),
    "GNN, ids stitched within 0.5 m + 1 m/s": lambda T, room: FusionConfig(
        slot_s=T, stitch_m=0.5, stitch_walk_m_s=1.0
    ),
    "GNN, ids stitched within 1.5 m + 2 m/s": lambda T, room: FusionConfig(
        slot_s=T, stitch_m=1.5, stitch_walk_m_s=2.0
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


class _FeedsKept(FusionCenter):
    """The fusion center, keeping which radars fed each reported track in each slot."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.feeds: dict[float, dict[int, np.ndarray]] = {}

    def _process_slot(self, m: int):
        out = super()._process_slot(m)
        tr = self.tracks
        row = {int(i): k for k, i in enumerate(tr.id)}
        now = tr.fed == m
        self.feeds[out.t] = {
            int(i): now[row[int(c)]] for i, c in zip(out.ids, self.reported, strict=True)
        }
        return out


#: Where in its track's life a false positive falls (:func:`false_positive_context`).
PHASES = ("before its first match", "between matches", "after its last match", "never matched")


def _fp_kinds_one(scenario) -> list[tuple]:
    """Each fused track-frame of one sequence that matches nobody: its kind
    (:data:`FP_KINDS`), whether it is in the room, whether its track lived >= 2 s, how many
    radars fed it in the slot, whether one of them fed the track matching the person it
    duplicates in the same slot (None when it duplicates nobody), and where in its track's
    life it falls (:data:`PHASES`)."""
    from scipy.optimize import linear_sum_assignment

    from oracle_radar.bench.baselines import tuning_inputs
    from oracle_radar.fusion.region import inside

    sim, poses, msgs, T = tuning_inputs(scenario)
    slots, center = fuse_messages(msgs, poses, FusionConfig(slot_s=T), center_type=_FeedsKept)
    tab = slots_to_table(slots)
    if not len(tab):
        return []
    xy = sim.poses.poses["r1"].apply_points(tab.xy)
    room = sim.room.polygon()
    ids, first = np.unique(tab.ids, return_index=True)
    last = {i: tab.t[tab.ids == i].max() for i in ids}
    long_lived = {i: last[i] - tab.t[k] >= 2.0 for i, k in zip(ids, first, strict=True)}
    truth_t = np.unique(sim.truth.t)
    out, matched_t = [], {}  # track id -> times it matched a person
    for t in np.unique(tab.t):
        near_t = truth_t[np.argmin(np.abs(truth_t - t))]
        people = sim.truth.xy[sim.truth.t == near_t]
        here = tab.t == t
        H, hid = xy[here], tab.ids[here]
        feeds = center.feeds.get(float(t), {})
        D = np.linalg.norm(people[:, None] - H[None], axis=2)
        r, c = linear_sum_assignment(np.where(D < 0.5, D, 1e6))  # CLEAR-MOT's 0.5 m gate
        ok = D[r, c] < 0.5
        match_of = dict(zip(r[ok].tolist(), c[ok].tolist(), strict=True))
        matched = set(match_of.values())
        for j in matched:
            matched_t.setdefault(int(hid[j]), []).append(float(t))
        inroom = inside(H, room)
        for j in range(len(H)):
            if j in matched:
                continue
            k = int(np.argmin(D[:, j])) if len(people) else -1
            d = D[k, j] if k >= 0 else np.inf
            fed = feeds.get(int(hid[j]))
            shared = None
            if d < 1.0 and k in match_of:
                dd = float(np.linalg.norm(H[j] - H[match_of[k]]))
                kind = FP_KINDS[int(np.searchsorted([0.35, 0.5, 0.75], dd, side="right"))]
                other = feeds.get(int(hid[match_of[k]]))
                if fed is not None and other is not None:
                    shared = bool((fed & other).any())
            elif d < 1.0:
                kind = FP_KINDS[4]
            else:
                kind = FP_KINDS[5] if d < 2.0 else FP_KINDS[6]
            n_fed = -1 if fed is None else int(fed.sum())
            row = (kind, bool(inroom[j]), bool(long_lived[int(hid[j])]), n_fed, shared)
            out.append((row, int(hid[j]), float(t)))

    def phase(tid: int, t: float) -> str:  # once every match of the track is known
        times = matched_t.get(tid)
        if not times:
            return PHASES[3]
        return PHASES[0] if t < times[0] else PHASES[2] if t > times[-1] else PHASES[1]

    return [(*row, phase(tid, t)) for row, tid, t in out]


def false_positive_frames(split, people, variants, trackers, workers) -> tuple[list[tuple], int]:
    """Every false-positive track-frame (:func:`_fp_kinds_one`) of a split's sequences, and
    how many sequences: the rows of :func:`kinds_table` and :func:`false_positive_context`."""
    from oracle_radar.bench.splits import split_scenarios

    if split == "test":
        raise ValueError("the test split chooses nothing: study on 'tune' or 'validate'")
    seqs = split_scenarios(split, trackers=trackers, people=people, variants=variants)
    return flat_map(_fp_kinds_one, seqs, workers, progress="sequences"), len(seqs)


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
    frames, n_seqs = false_positive_frames(split, people, variants, trackers, workers)
    return kinds_table(frames, n_seqs)


def kinds_table(frames: list[tuple], n_seqs: int) -> list[dict]:
    """:func:`false_positive_kinds`' rows from the track-frames of :func:`_fp_kinds_one`."""
    n = max(len(frames), 1)
    out = []
    for kind in FP_KINDS:
        for room in (True, False):
            for lived in (True, False):
                k = sum(1 for r in frames if r[:3] == (kind, room, lived))
                if k:
                    out.append(
                        {"kind": kind, "in_room": room, "lived_2s": lived, "track_frames": k,
                         "share": 100 * k / n, "sequences": n_seqs}
                    )  # fmt: skip
    return out


def false_positive_context(frames: list[tuple]) -> list[dict]:
    """The same false positives by what fed them and when: how many radars fed the track
    in its slot (and, for a duplicate, whether one of them also fed the track that matches
    the person, i.e. that radar holds two tracks there), and where in its track's life the
    frame falls (:data:`PHASES`: a track that matches a person most of its life and
    duplicates one for a while, or one that never matches anyone)."""
    n = max(len(frames), 1)
    out = []

    def add(aspect: str, value: str, k: int) -> None:
        if k:
            out.append({"aspect": aspect, "value": value, "track_frames": k, "share": 100 * k / n})

    for fed in ("0", "1", "2+"):
        sel = [r for r in frames if (str(r[3]) if r[3] < 2 else "2+") == fed]
        add("radars that fed it in its slot", fed, len(sel))
        add(
            "...a duplicate, one of them also feeding the person's matched track",
            fed,
            sum(1 for r in sel if r[4] is True),
        )
    for phase in PHASES:
        add("place in its track's life", phase, sum(1 for r in frames if r[5] == phase))
    return out
