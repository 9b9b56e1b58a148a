"""Why the default fusion center misses people: every person-frame that no fused track
matches, by what the slot held near that person (``oracle bench misses``).

The complement of the false-positive study in :mod:`oracle_radar.bench.tuning`: a miss is
either upstream (no radar reported a track near the person: occlusion, the radars'
trackers) or the fusion center's own doing (a radar's track was there, but the central
track near it was held back by one of the report filters, or no central track was near it,
or the one near it matched another person). On the protocol's *tune* and *validate*
splits only (docs/methodology.md).
"""

from __future__ import annotations

import numpy as np

from oracle_radar.bench.parallel import flat_map
from oracle_radar.fusion import FusionCenter, FusionConfig, fuse_messages, slots_to_table

#: CLEAR-MOT's match distance (m), which the benchmark's evaluation uses.
MATCH_M = 0.5

#: What a missed person-frame had near it, in the order of :func:`miss_cause`.
CAUSES = (
    "no radar's track within 0.5 m (nothing to fuse)",
    "a reported track within 0.5 m matched another person",
    "a central track within 0.5 m held back: unfed or a duplicate (Unfed)",
    "a central track within 0.5 m held back: a newcomer (Newcomers)",
    "a central track within 0.5 m held back: a mirror image (MirrorImages)",
    "a central track within 0.5 m held back: outside the shared area (SharedArea)",
    "a central track within 0.5 m held back: not confirmed",
    "a radar's track within 0.5 m, no central track within 0.5 m",
    "a central track within 0.5 m held back: a bounce between two people (PairBounces)",
)

#: The report filters by class name, as :data:`CAUSES` names them (index into CAUSES).
_FILTER_CAUSE = {"Unfed": 2, "Newcomers": 3, "MirrorImages": 4, "SharedArea": 5, "PairBounces": 8}


class _Recorded(FusionCenter):
    """The fusion center, keeping for each slot where the sensor tracks were (central
    frame, propagated to the slot) and every central track's position and fate: reported,
    or which report filter held it back (``Unconfirmed`` for one not confirmed)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.slots: dict[float, tuple[np.ndarray, np.ndarray, list[str]]] = {}
        self.ids: dict[float, np.ndarray] = {}  # each slot's central track ids, as slots
        self.reported_ids: dict[float, np.ndarray] = {}  # the central ids it reported
        self._sensor_xy = np.zeros((0, 2))
        self._fate: np.ndarray | None = None
        self.report = [self._recording(f) for f in self.report]

    def _recording(self, f):
        name = type(f).__name__

        def run(fc, m, c):
            before = fc.tracks.conf.copy() if c is None else c
            out = f(fc, m, c)
            if self._fate is None:
                self._fate = np.where(fc.tracks.conf, "", "Unconfirmed").astype(object)
            self._fate[before & ~out] = name
            return out

        return run

    def _sensor_tracks(self, m, tau):
        s = super()._sensor_tracks(m, tau)
        self._sensor_xy = s.xs[:, :2].copy()
        return s

    def _process_slot(self, m: int):
        self._fate = None
        out = super()._process_slot(m)
        tr = self.tracks
        fate = self._fate if self._fate is not None else np.full(len(tr), "", dtype=object)
        self.slots[out.t] = (self._sensor_xy, tr.x[:, :2].copy(), list(fate))
        self.ids[out.t] = tr.id.copy()
        self.reported_ids[out.t] = self.reported
        return out


def miss_cause(person, sensor_xy, central_xy, fate, reported_taken) -> int:
    """The index into :data:`CAUSES` of one missed person-frame at ``person`` (central
    frame): ``sensor_xy`` the slot's sensor tracks, ``central_xy`` and ``fate`` every
    central track ("" reported, else the filter that held it back), ``reported_taken``
    for each central track whether it is reported and matched to someone else."""
    near_s = len(sensor_xy) and (np.linalg.norm(sensor_xy - person, axis=1) < MATCH_M).any()
    d = np.linalg.norm(central_xy - person, axis=1) if len(central_xy) else np.zeros(0)
    near_c = np.flatnonzero(d < MATCH_M)
    if not near_s and not len(near_c):
        return 0
    if len(near_c):
        order = near_c[np.argsort(d[near_c])]
        for k in order:  # a reported one first (it was taken), then the nearest held back
            if fate[k] == "" and reported_taken[k]:
                return 1
        k = order[0]
        if fate[k] == "Unconfirmed":
            return 6
        if fate[k] in _FILTER_CAUSE:
            return _FILTER_CAUSE[fate[k]]
    return 0 if not near_s else 7


def _misses_one(scenario) -> list[int]:
    """The cause (:data:`CAUSES`) of every missed person-frame of one sequence (radars
    r1-r3, true poses, T_c = T_s), with each frame matched as the false-positive study does
    (Hungarian within 0.5 m, frame by frame)."""
    from scipy.optimize import linear_sum_assignment

    from oracle_radar.bench.baselines import tuning_inputs

    sim, poses, msgs, T = tuning_inputs(scenario)
    slots, center = fuse_messages(msgs, poses, FusionConfig(slot_s=T), center_type=_Recorded)
    tab = slots_to_table(slots)
    to_r1 = sim.poses.poses["r1"].inverse()
    truth_t = np.unique(sim.truth.t)
    out = []
    for t, (sensor_xy, central_xy, fate) in center.slots.items():
        near_t = truth_t[np.argmin(np.abs(truth_t - t))]
        if abs(near_t - t) > T:
            continue
        people = to_r1.apply_points(sim.truth.xy[sim.truth.t == near_t])
        here = tab.t == t
        H = tab.xy[here]
        taken = np.zeros(len(central_xy), dtype=bool)
        matched_people: set[int] = set()
        if len(H) and len(people):
            D = np.linalg.norm(people[:, None] - H[None], axis=2)
            r, c = linear_sum_assignment(np.where(D < MATCH_M, D, 1e6))
            ok = D[r, c] < MATCH_M
            matched_people = set(r[ok].tolist())
            # the reported tracks that matched someone, as rows of the central tracks
            for j in c[ok]:
                hit = np.flatnonzero(np.all(np.isclose(central_xy, H[j]), axis=1))
                taken[hit] = True
        for k, p in enumerate(people):
            if k not in matched_people:
                out.append(miss_cause(p, sensor_xy, central_xy, fate, taken))
    return out


def miss_causes(
    split: str,
    *,
    people: tuple[int, ...] = (3,),
    variants: tuple[str, ...] = ("real",),
    trackers: tuple[str, ...] = ("ours",),
    workers: int = 1,
) -> tuple[list[dict], int, int]:
    """The default fusion center's missed person-frames on a split's sequences, by cause
    (:data:`CAUSES`): rows ``{cause, person_frames, share}``, the number of sequences and
    of person-frames in all."""
    from oracle_radar.bench.splits import split_scenarios

    if split == "test":
        raise ValueError("the test split chooses nothing: study on 'tune' or 'validate'")
    seqs = split_scenarios(split, trackers=trackers, people=people, variants=variants)
    causes = flat_map(_misses_one, seqs, workers, progress="sequences")
    n = max(len(causes), 1)
    counts = np.bincount(np.asarray(causes, dtype=np.int64), minlength=len(CAUSES))
    rows = [
        {"cause": name, "person_frames": int(k), "share": 100 * int(k) / n}
        for name, k in zip(CAUSES, counts, strict=True)
    ]
    return rows, len(seqs), len(causes)
