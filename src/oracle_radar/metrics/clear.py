"""CLEAR-MOT (Bernardin & Stiefelhagen, 2008) and IDF1 (Ristani et al., 2016).

Frame by frame, with Euclidean distances gated at ``max_distance_m`` (a pair farther apart
cannot match):

1. a truth object keeps the hypothesis it was matched to before if that hypothesis is
   present and within the gate;
2. the remaining objects and hypotheses are matched by a minimum-cost assignment (most
   matches first, then least total distance); a match that gives an object a different
   hypothesis than its last one is an ID switch;
3. unmatched objects are misses, unmatched hypotheses false positives.

``MOTA = 1 - (misses + false positives + switches) / objects`` and ``MOTP`` is the mean
distance of matches in metres (not squared). This is the event logic of py-motmetrics'
``MOTAccumulator`` (which the tests check to 1e-9). IDF1 uses the one-to-one assignment of
truth to hypothesis identities over the whole sequence that maximises the number of frames
in which they match within the gate.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from oracle_radar.association.assignment import assign
from oracle_radar.io.tables import TrackTable


@dataclass(frozen=True)
class Frame:
    """One evaluation frame: truth ids/positions and hypothesis ids/positions."""

    t: float
    truth_ids: np.ndarray
    truth_xy: np.ndarray
    hyp_ids: np.ndarray
    hyp_xy: np.ndarray


@dataclass(frozen=True)
class ClearMot:
    """CLEAR-MOT and identity metrics of one sequence.

    ``num_matches`` counts every truth-hypothesis correspondence (the denominator of MOTP),
    switches included; py-motmetrics reports switches apart from its ``num_matches``.
    ``mostly_tracked`` counts people matched in at least 80 % of the frames they are in.
    """

    mota: float
    motp_m: float
    num_objects: int
    num_matches: int
    num_misses: int
    num_false_positives: int
    num_switches: int
    idf1: float
    idtp: int
    num_frames: int
    num_unique_objects: int
    num_unique_hypotheses: int
    mostly_tracked: int

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


def _distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)))
    return np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)


def clear_mot(
    frames: Iterable[Frame], max_distance_m: float = 0.5, switches: list | None = None
) -> ClearMot:
    """CLEAR-MOT and identity metrics over a sequence of frames; ``switches``, when given,
    gets ``(t, object id)`` of every identity switch."""
    last: dict[int, int] = {}  # object -> hypothesis of its last match
    n_obj = n_match = n_miss = n_fp = n_sw = 0
    dist_sum = 0.0
    n_frames = 0
    # identity bookkeeping
    pair_counts: dict[tuple[int, int], int] = {}
    obj_counts: dict[int, int] = {}
    hyp_counts: dict[int, int] = {}
    matched_frames: dict[int, int] = {}
    for fr in frames:
        n_frames += 1
        oids = np.asarray(fr.truth_ids)
        hids = np.asarray(fr.hyp_ids)
        D = _distances(
            np.asarray(fr.truth_xy, float).reshape(-1, 2),
            np.asarray(fr.hyp_xy, float).reshape(-1, 2),
        )
        feasible = D <= max_distance_m
        n_obj += len(oids)
        for o in oids.tolist():
            obj_counts[o] = obj_counts.get(o, 0) + 1
        for h in hids.tolist():
            hyp_counts[h] = hyp_counts.get(h, 0) + 1
        for i, j in zip(*np.nonzero(feasible), strict=True):
            key = (int(oids[i]), int(hids[j]))
            pair_counts[key] = pair_counts.get(key, 0) + 1
        o_used = np.zeros(len(oids), bool)
        h_used = np.zeros(len(hids), bool)
        hpos = {int(h): j for j, h in enumerate(hids.tolist())}
        # 1. keep previous correspondences still within the gate
        for i, o in enumerate(oids.tolist()):
            j = hpos.get(last.get(o, -(2**62)))
            if j is not None and not h_used[j] and feasible[i, j]:
                o_used[i] = h_used[j] = True
                n_match += 1
                dist_sum += D[i, j]
                matched_frames[o] = matched_frames.get(o, 0) + 1
        # 2. assignment among the rest
        ri = np.flatnonzero(~o_used)
        cj = np.flatnonzero(~h_used)
        if len(ri) and len(cj):
            sub = np.where(feasible[np.ix_(ri, cj)], D[np.ix_(ri, cj)], np.inf)
            rows, cols = assign(sub, max_distance_m)
            for a, b in zip(ri[rows], cj[cols], strict=True):
                o, h = int(oids[a]), int(hids[b])
                if o in last and last[o] != h:
                    n_sw += 1
                    if switches is not None:
                        switches.append((fr.t, o))
                last[o] = h
                o_used[a] = h_used[b] = True
                n_match += 1
                dist_sum += D[a, b]
                matched_frames[o] = matched_frames.get(o, 0) + 1
        n_miss += int((~o_used).sum())
        n_fp += int((~h_used).sum())

    # IDF1: maximise co-occurring matches over one-to-one identity maps
    objs = sorted(obj_counts)
    hyps = sorted(hyp_counts)
    idtp = 0
    if objs and hyps and pair_counts:
        oi = {o: k for k, o in enumerate(objs)}
        hj = {h: k for k, h in enumerate(hyps)}
        W = np.zeros((len(objs), len(hyps)))
        for (o, h), c in pair_counts.items():
            W[oi[o], hj[h]] = c
        r, c = linear_sum_assignment(-W)
        idtp = int(W[r, c].sum())
    n_hyp_dets = sum(hyp_counts.values())
    denom = n_obj + n_hyp_dets
    idf1 = 2.0 * idtp / denom if denom else float("nan")
    mota = 1.0 - (n_miss + n_fp + n_sw) / n_obj if n_obj else float("nan")
    motp = dist_sum / n_match if n_match else float("nan")
    mt = sum(1 for o, c in obj_counts.items() if matched_frames.get(o, 0) >= 0.8 * c)
    return ClearMot(
        mota=mota,
        motp_m=motp,
        num_objects=n_obj,
        num_matches=n_match,
        num_misses=n_miss,
        num_false_positives=n_fp,
        num_switches=n_sw,
        idf1=idf1,
        idtp=idtp,
        num_frames=n_frames,
        num_unique_objects=len(objs),
        num_unique_hypotheses=len(hyps),
        mostly_tracked=mt,
    )


def interpolate_truth(
    truth: TrackTable, t_s: np.ndarray, max_gap_s: float = 0.1
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Truth positions at times ``t_s``: for each time, ``(ids, xy)`` of the people present
    (linear interpolation between truth samples no more than ``max_gap_s`` apart)."""
    t_s = np.asarray(t_s, dtype=float)
    per_id: list[tuple[int, np.ndarray, np.ndarray]] = []
    for pid in np.unique(truth.ids):
        m = truth.ids == pid
        per_id.append((int(pid), truth.t[m], truth.xy[m]))
    out_ids = [[] for _ in range(len(t_s))]
    out_xy = [[] for _ in range(len(t_s))]
    eps = 1e-6  # grid times computed in floating point may overshoot the span by ulps
    for pid, tt, xy in per_id:
        inside = (t_s >= tt[0] - eps) & (t_s <= tt[-1] + eps)
        tq = np.clip(t_s, tt[0], tt[-1])
        j = np.searchsorted(tt, tq)
        j0 = np.clip(j - 1, 0, len(tt) - 1)
        j1 = np.clip(j, 0, len(tt) - 1)
        exact = tt[j1] == tq
        j0 = np.where(exact, j1, j0)
        ok = inside & ((tt[j1] - tt[j0]) <= max_gap_s)
        span = np.where(tt[j1] > tt[j0], tt[j1] - tt[j0], 1.0)
        w = np.clip((tq - tt[j0]) / span, 0, 1)[:, None]
        pos = xy[j0] * (1 - w) + xy[j1] * w
        for k in np.flatnonzero(ok):
            out_ids[k].append(pid)
            out_xy[k].append(pos[k])
    return [
        (np.array(i, dtype=np.int64), np.array(x).reshape(-1, 2))
        for i, x in zip(out_ids, out_xy, strict=True)
    ]


def frames_from_tables(
    truth: TrackTable,
    tracks: TrackTable,
    *,
    step_s: float | None = None,
    t_range: tuple[float, float] | None = None,
) -> list[Frame]:
    """Evaluation frames on a regular grid of the tracks' own time step.

    Tracks are binned to the nearest grid time (a slot with no row still is a frame: its
    people count as misses). The grid covers the truth's time span, or ``t_range``.
    """
    if len(truth) == 0:
        return []
    ut = np.unique(tracks.t)
    if step_s is None:
        step_s = float(np.median(np.diff(ut))) if len(ut) > 1 else 1.0 / 15.0
    lo, hi = t_range if t_range is not None else (float(truth.t[0]), float(truth.t[-1]))
    anchor = float(ut[0]) if len(ut) else lo
    k0 = int(np.ceil((lo - anchor) / step_s - 1e-9))
    k1 = int(np.floor((hi - anchor) / step_s + 1e-9))
    grid = anchor + step_s * np.arange(k0, k1 + 1)
    truth_at = interpolate_truth(truth, grid)
    k = np.round((tracks.t - anchor) / step_s).astype(np.int64) - k0
    frames = []
    order = np.argsort(k, kind="stable")
    ks = k[order]
    for gi, g in enumerate(grid):
        a, b = np.searchsorted(ks, gi), np.searchsorted(ks, gi, side="right")
        sel = order[a:b]
        ids = tracks.ids[sel]
        xy = tracks.xy[sel]
        if len(np.unique(ids)) < len(ids):  # two rows of one track binned together: keep last
            _, last_idx = np.unique(ids[::-1], return_index=True)
            keep = len(ids) - 1 - last_idx
            ids, xy = ids[keep], xy[keep]
        tid, txy = truth_at[gi]
        frames.append(Frame(float(g), tid, txy, ids, xy))
    return frames


def evaluate_tables(
    truth: TrackTable, tracks: TrackTable, max_distance_m: float = 0.5, **kw
) -> ClearMot:
    """CLEAR-MOT of a track table against a truth table, both in the same frame."""
    return clear_mot(frames_from_tables(truth, tracks, **kw), max_distance_m)


def frames_from_messages(truth: TrackTable, messages: Sequence, pose) -> list[Frame]:
    """Evaluation frames of one radar's own track messages, mapped into the world with
    ``pose``; truth interpolated at each message's timestamp."""
    ts = np.array([m.t for m in messages])
    truth_at = interpolate_truth(truth, ts)
    out = []
    for m, (tid, txy) in zip(messages, truth_at, strict=True):
        hxy = pose.apply_points(m.states[:, :2]) if m.n_tracks else np.zeros((0, 2))
        out.append(Frame(m.t, tid, txy, m.track_ids, hxy))
    return out
