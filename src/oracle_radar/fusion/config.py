"""The fusion center's settings (:class:`FusionConfig`) and the constants they rest on."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from oracle_radar.fusion.region import as_polygon

#: A sensor track whose reported position variance grew by this factor since its last
#: message is coasting (its radar predicts it without detections).
COAST_GROWTH = 1.1

#: A sensor track whose state has a component beyond this (m, m/s) or a variance beyond its
#: square is no person a radar sees: bad input, dropped and counted (the fusion arithmetic
#: would overflow on it).
MAX_STATE = 1e4

#: The fusion rules and association methods of :class:`FusionConfig`.
RULES = ("decorrelation", "ci")
ASSOCIATIONS = ("gnn", "paper")

#: The consistency check's gate when it is turned on (``oracle fuse --consistency-check``):
#: chi-square 2 at 99 %.
CONSISTENCY_GATE = 9.2

#: The settings that :meth:`FusionConfig.paper` changes: the paper's association order with
#: its A_th, our CV noise for it and the merging of duplicates (tuned on the simulator's
#: tuning sequences, `oracle_radar.bench.baselines.tuning_dataset`).
PAPER_SETTINGS = {
    "association": "paper",
    "gate": 18.0,
    "q_accel": 1.5,
    "absorb_gate": 18.0,
    "merge_distance_m": 0.35,
    "suppress_distance_m": None,
    "newcomer_s": None,
    "consistency_gate": None,
    "second_person_gate": None,
    "unfed_report_s": None,
    "gate_slot_s": None,
    "shared_margin_m": None,
    "mirror_s": None,
    "bounce_s": None,
    "stitch_s": None,
}


@dataclass(frozen=True)
class FusionConfig:
    """Settings of the fusion center (defaults in brackets; :meth:`paper` for the paper's).
    How each default was chosen, and on which split, is in docs/methodology.md.

    Slots and time
        slot_s (None): T_c; None = the radars' median frame period.
        max_latency_s (0.1): a slot is processed this long after its end (center clock);
            later messages for it are late (dropped, counted).
        max_ahead_s (10.0): a message stamped further ahead of the center's clock is
            dropped (``future``). None: no bound.
        max_gap_s (5.0): after this long without any message every track and memory ends
            and the center jumps to the next message's slot (``gaps``). None: never.
        memory_s (5.0): sensor-track memories unseen for this long are forgotten.
        skip_empty_slots (True): a slot no radar reported in is neither hit nor miss.

    Association
        association ("gnn"): "gnn": each central track also runs an association filter
            (its sensor tracks fused as if independent: confident, it keeps to its person);
            every slot, one gated Hungarian per radar on those filters. "paper": the
            paper's order (previous associations inside the gate kept, the rest assigned
            on decorrelated costs).
        gate (50.0; paper 18): A_th, the squared Mahalanobis acceptance threshold.
        gate_slot_s (0.1; paper None), gate_floor (24.0): in slots longer than gate_slot_s,
            ``gate`` and ``absorb_gate`` shrink by gate_slot_s / T_c, ``gate`` never below
            gate_floor (a track predicted far ahead would gate its neighbours). None: fixed.
        t_th_slots (1.3): T_th = t_th_slots * T_c, the window of decorrelation.
        consistency_gate (None), consistency_slots (6), consistency_s (0.4),
            consistency_min_slots (3): the consistency check
            (:mod:`~oracle_radar.fusion.consistency`): two radars' tracks of one central
            track further apart than this squared distance for min(consistency_slots,
            max(consistency_min_slots, consistency_s / T_c)) slots in a row see two
            people; the one further from the prediction is taken off (and joins another
            central track first, if one takes it). Off: it costs MOTA on the tuning
            sequences and on the tune split (docs/methodology.md); ``oracle fuse
            --consistency-check`` turns it on (HLK-LD2450 modules blur two people into
            one target, which the check is for).

    Fusion
        rule ("decorrelation"): "decorrelation" (the paper) or "ci" (covariance
            intersection).
        q_accel (4.0; paper 1.5): white-noise acceleration PSD of the central CV model,
            m^2/s^3.
        c_max (50.0): c*, the condition-number bound of the ridge regularisation (None:
            off); ridge ("correlation"): it acts on the correlation matrix (variances kept,
            unit-free) or "raw" (the paper's Eq. 17-18 on the covariance).

    Track management
        confirm_m, confirm_n (1, 1): m/n confirmation in slots (sensor tracks arrive
            confirmed by their radar's own m/n logic).
        keep_m (1), keep_s (0.7), keep_min_slots (3): deleted with fewer than keep_m
            associated slots in the last keep_s seconds (never fewer than keep_min_slots).
        merge_distance_m (0.0; paper 0.35), merge_veto (True): confirmed tracks closer
            than this are merged (0: never), unless one radar fed both in one slot of the
            deletion window.
        absorb_gate (50.0; paper 18): a leftover sensor track this close to a confirmed
            central track starts nothing (that person seen twice). None: every one starts.
        second_person_gate (9.2; paper None): ...except leftovers of two radars that agree
            at this distance beside one central track both radars feed with another track
            (a second person there).

    Reporting (a track not reported is still tracked and keeps its id)
        unfed_report_s (0.3; paper None): not reported once no radar fed it this long.
        suppress_distance_m (0.35; paper None): of two closer than this that no radar fed
            both of, only the older is reported.
        newcomer_s (2.0; paper None), newcomer_distance_m (1.0), newcomer_witnesses (2): a
            track younger than newcomer_s that at most one radar fed in the slot is not
            reported within newcomer_distance_m of an older reported track that
            newcomer_witnesses radars fed in the slot without feeding the young one (one
            radar's duplicate of a person; :class:`~oracle_radar.fusion.report.Newcomers`).
            Chosen on *tune* and confirmed on *validate*, at 3 and 2 radars (docs/methodology.md).
            None: off.
        mirror_s (0.5; paper None): not reported once it has been a wall reflection's
            mirror image of an older track for this long
            (:class:`~oracle_radar.fusion.ghosts.MirrorWatch`).
        bounce_s (0.1; paper None): not reported once one radar alone has fed it for
            this long where a bounce between two people it also tracks returns from
            (beyond both, between their directions, at half the path's length; it is
            younger than both; :class:`~oracle_radar.fusion.report.PairBounces`). Chosen on
            *tune* and confirmed on *validate* (docs/methodology.md).
        shared_margin_m (0.6; paper None): a track only one radar ever fed is not reported
            further than this outside the area the radars share (learned as the run goes).
        stitch_s (5.0; paper None), stitch_m (1.0), stitch_walk_m_s (1.5), stitch_hidden
            (False): a track reported for the first time is reported under the id of a
            track the center ended at most stitch_s before, where that one could have
            walked to since (stitch_m plus stitch_walk_m_s per second); with stitch_hidden
            also of one a report filter holds back
            (:class:`~oracle_radar.fusion.report.Stitch`). None: every track under its own
            id.
        boundary (None): a polygon ``((x, y), ...)`` in the central frame, or several
            (a floor plan's rooms): tracks outside every one are not reported.
    """

    slot_s: float | None = None
    association: str = "gnn"
    gate: float = 50.0
    gate_slot_s: float | None = 0.1
    gate_floor: float = 24.0
    t_th_slots: float = 1.3
    q_accel: float = 4.0
    rule: str = "decorrelation"
    confirm_m: int = 1
    confirm_n: int = 1
    keep_m: int = 1
    keep_s: float = 0.7
    keep_min_slots: int = 3
    merge_distance_m: float = 0.0
    c_max: float | None = 50.0
    ridge: str = "correlation"
    max_latency_s: float = 0.1
    memory_s: float = 5.0
    max_ahead_s: float | None = 10.0
    max_gap_s: float | None = 5.0
    merge_veto: bool = True
    suppress_distance_m: float | None = 0.35
    newcomer_s: float | None = 2.0
    newcomer_distance_m: float = 1.0
    newcomer_witnesses: int = 2
    absorb_gate: float | None = 50.0
    skip_empty_slots: bool = True
    consistency_gate: float | None = None
    second_person_gate: float | None = 9.2
    consistency_slots: int = 6
    consistency_s: float = 0.4
    consistency_min_slots: int = 3
    boundary: tuple[tuple[float, float], ...] | None = None
    shared_margin_m: float | None = 0.6
    unfed_report_s: float | None = 0.3
    mirror_s: float | None = 0.5
    bounce_s: float | None = 0.1
    stitch_s: float | None = 5.0
    stitch_m: float = 1.0
    stitch_walk_m_s: float = 1.5
    stitch_hidden: bool = False

    @classmethod
    def paper(cls, **overrides: Any) -> FusionConfig:
        """The paper's association (Sec. IV-B) with its A_th = 18 (:data:`PAPER_SETTINGS`);
        ``overrides`` as the constructor's."""
        return cls(**{**PAPER_SETTINGS, **overrides})

    def __post_init__(self) -> None:
        if self.rule not in RULES:
            raise ValueError(f"rule must be one of {', '.join(RULES)}")
        if self.association not in ASSOCIATIONS:
            raise ValueError(f"association must be one of {', '.join(ASSOCIATIONS)}")
        if not 1 <= self.confirm_m <= self.confirm_n <= 62:
            raise ValueError("need 1 <= confirm_m <= confirm_n <= 62")
        if self.ridge not in ("correlation", "raw"):
            raise ValueError("ridge must be 'correlation' or 'raw'")
        if self.slot_s is not None and not self.slot_s > 0:
            raise ValueError("slot_s must be > 0")
        if self.gate_slot_s is not None and not self.gate_slot_s > 0:
            raise ValueError("gate_slot_s must be > 0 (None: fixed gates)")
        if not self.gate_floor > 0:
            raise ValueError("gate_floor must be > 0")
        if not 0 <= self.max_latency_s < math.inf:
            raise ValueError("max_latency_s must be a finite number of seconds >= 0")
        if self.unfed_report_s is not None and not self.unfed_report_s >= 0:
            raise ValueError("unfed_report_s must be >= 0 (None: report every track)")
        if self.newcomer_s is not None and not self.newcomer_s >= 0:
            raise ValueError("newcomer_s must be >= 0 seconds (None: off)")
        if not self.newcomer_distance_m > 0:
            raise ValueError("newcomer_distance_m must be > 0")
        if not (isinstance(self.newcomer_witnesses, int) and self.newcomer_witnesses >= 0):
            raise ValueError("newcomer_witnesses must be a whole number of radars >= 0")
        if self.bounce_s is not None and not self.bounce_s >= 0:
            raise ValueError("bounce_s must be >= 0 seconds (None: off)")
        if self.stitch_s is not None and not self.stitch_s >= 0:
            raise ValueError("stitch_s must be >= 0 seconds (None: off)")
        if not (self.stitch_m >= 0 and self.stitch_walk_m_s >= 0):
            raise ValueError("stitch_m and stitch_walk_m_s must be >= 0")
        if self.boundary is not None:
            object.__setattr__(self, "boundary", _boundary(self.boundary))


def _boundary(value):
    """A polygon as a tuple of ``(x, y)``, or several (rooms: a tuple of such tuples)."""
    try:
        many = len(value) > 0 and len(value[0]) > 0 and hasattr(value[0][0], "__len__")
    except TypeError:
        many = False
    if not many:
        return tuple((float(x), float(y)) for x, y in as_polygon(value))
    return tuple(tuple((float(x), float(y)) for x, y in as_polygon(p)) for p in value)


def boundary_polygons(boundary) -> list[np.ndarray]:
    """The polygons of a :attr:`FusionConfig.boundary` (validated), as arrays."""
    if boundary is None:
        return []
    if isinstance(boundary[0][0], tuple):
        return [np.asarray(p, dtype=float) for p in boundary]
    return [np.asarray(boundary, dtype=float)]
