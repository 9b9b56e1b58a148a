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
    "consistency_gate": None,
    "second_person_gate": None,
    "unfed_report_s": None,
    "gate_slot_s": None,
    "shared_margin_m": None,
    "mirror_s": None,
}


@dataclass(frozen=True)
class FusionConfig:
    """Settings of the fusion center (defaults in brackets; :meth:`paper` for the paper's).

    slot_s (None): T_c; None = the radars' median frame period (needs ``t0`` or data).
    association ("gnn"): how sensor tracks find their central track each slot.
        "gnn": every central track also runs an *association filter*, the same sensor
        tracks fused as if they were independent (double counted, so it is confident and
        keeps to its person); each radar's tracks are assigned to the central tracks by one
        gated Hungarian per radar per slot on the association filters (global nearest
        neighbour; a radar's id swap or a person passing another cannot drag a track
        along). The estimate itself is fused by ``rule``.
        "paper": the paper's order: previous associations still inside the gate are kept,
        the rest are assigned on costs against the estimate (decorrelated with the
        "decorrelation" rule; covariance intersection keeps no per-sensor information to
        remove).
    gate (80.0; paper: 18): the Mahalanobis acceptance threshold A_th in slots up to
        ``gate_slot_s`` (chosen on the tuning sequences of ``oracle bench tune-fusion``: 50
        gives the same MOTA and 2 points less IDF1).
    gate_slot_s (0.1 s; paper mode None), gate_floor (24.0): in slots longer than
        gate_slot_s, ``gate`` and ``absorb_gate`` shrink by one factor, gate_slot_s / T_c,
        but never so far that ``gate`` drops below gate_floor (both gates are then 24 / 80
        of theirs, from T_c = 5 T_s on). A central track predicted 0.67 s ahead has a
        position std of about 0.6 m, and a wide gate lets a sensor track join, or be
        absorbed by, a neighbour's track. Chosen on the tuning sequences: ``oracle bench
        tune-fusion --slot-ratio 5`` prefers small gates, ``--slot-ratio 1`` prefers 80;
        the floor of 24 against 12 (the default until the radars' finer clustering) gains
        1.6 points of IDF1 at 10 T_s and 0.8 of MOTA at 15 T_s there, and the
        benchmark's slot sweep bears it out (docs/results.md, Association). The
        sensor-to-sensor grouping of leftovers uses the same gate. None: fixed gates.
    t_th_slots (1.3): T_th = t_th_slots * T_c (paper: 1.3 T_c).
    q_accel (4.0; paper mode 1.5): white-noise acceleration PSD of the central CV model,
        m^2/s^3.
    rule ("decorrelation"): "decorrelation" (the paper) or "ci" (covariance intersection).
    confirm_m, confirm_n (1, 1): m/n confirmation of central tracks, in slots. Sensor
        tracks arrive confirmed by their radar's own m/n logic, so a central track is
        reported from its first slot; 2 of 3 delays every new person by a slot (0.67 s at
        T_c = 10 T_s) and costs MOTA at every slot length on the tuning sequences (the
        tune-fusion row "confirmed on 2 of 3 slots").
    keep_m (1), keep_s (0.7), keep_min_slots (3): a confirmed track is deleted with fewer
        than keep_m associated slots in its last keep_s seconds, and never on fewer than
        keep_min_slots slots (long slots would otherwise delete a track after one miss).
    merge_distance_m (0.0; paper mode 0.35): confirmed central tracks closer than this are
        merged (0: never)...
    merge_veto (True): ...unless one radar fed both in one slot of the deletion window (that
        radar resolves two people there).
    suppress_distance_m (0.35; paper mode None): of two confirmed central tracks closer than
        this, not vetoed as above, only the older is reported; the younger is kept and is
        reported again when they part (two radars that see one person apart make two
        tracks; merging them would end one person's track when two people meet).
    absorb_gate (50.0; paper mode 18): a sensor track left over after association whose
        Mahalanobis distance to a confirmed central track is at most this starts no new
        central track (it is that person seen twice); None: every leftover starts one.
    second_person_gate (9.2; paper mode None): ...except leftovers of two radars that agree
        with each other at this squared Mahalanobis distance (chi-square 2 at 99 %) and lie
        beside one central track that both radars feed this slot with another track: each
        radar sees two people there, so they are the second person and start a track. Two
        people who start side by side are one cluster for every radar and one central
        track; without this the radars' later tracks of the second person are absorbed
        into it for good. None: off.
    skip_empty_slots (True): a slot in which no radar reported (slots shorter than the
        radars' frame period) is neither a hit nor a miss for the m/n logic.
    id_bonus (0.0): "gnn" only: cost taken off the pair associated in the previous slot.
    consistency_gate (None: off; 9.2 is the value studied), consistency_slots (6): two
        radars' tracks given to one central track whose positions differ by more than this
        squared Mahalanobis distance (on their own covariances; 9.2 is chi-square 2 at 99 %)
        see two people: the one further from the central track's prediction is taken off it
        once the two have disagreed for consistency_slots slots in a row, and it may start a
        central track (it is not absorbed). A radar in front of three people walking abreast
        sees two blobs, each between two people; glued to one central track with another
        radar's view of one of them, they pull it between the two. A track taken off while
        its radar coasts it (its reported position variance grew since its last message)
        starts nothing: it is a lost track drifting off. None: no check. The count is of
        slots in which the two were given to the track (slots without the radar's track set
        neither add nor reset), so below T_s it counts radar frames. Slots longer than
        ``consistency_s`` / consistency_slots need fewer of them, the slots in
        ``consistency_s`` (0.4 s) but never fewer than ``consistency_min_slots`` (3): at T_c
        = 10 T_s 6 slots are 4 s of two people under one track, while one slot's
        disagreement after 0.67 s of propagation is weak evidence (1 slot there costs points
        of MOTA on the tuning sequences, 3 gain some). Off by default: since the radars'
        trackers cluster wide clusters finer (``TrackerConfig.refine_eps_m``) they rarely
        blur two people into one track, and the check cost 1.2 points of MOTA on the tuning
        sequences and 0.7 on the benchmark's 3-person cell (docs/results.md).
    rejoin (True): a track taken off (not coasting) first joins another central track that
        its radar does not feed, inside the gate, if none of that track's members disagrees
        with it (a radar's track that moved from one person to the next belongs to the next
        person's central track; a new one would duplicate it); only the rest start tracks.
    shared_margin_m (0.6; paper mode None): a confirmed central track that only one radar
        has ever fed is not reported further than this outside the area the radars share:
        the convex hull of the places (0.25 m cells) where two or more radars fed one
        confirmed track, learned as the run goes (in its first deletion window, keep_s,
        from every confirmed track: a warm-up). A wall reflection makes one radar see a
        person mirrored behind the wall, where no two radars ever agree on anyone; this
        drops such ghosts without being told where the walls are (``boundary``). The track
        is still tracked, and reported as soon as a second radar feeds it. None: off.
    unfed_report_s (0.3; paper mode None): a confirmed central track that no radar has fed
        for longer than this is not reported; it is kept (and reported again, with its id,
        when a radar feeds it) until the m/n logic deletes it. After 0.3 s its estimate is
        a bare prediction: a person whose radars' tracks all went to another central track,
        or who turned while no radar saw them. At T_c = 10 T_s this is any slot that no
        radar fed. None: report every confirmed track.
    mirror_s (0.5; paper mode None): a confirmed central track that has been the mirror
        image of an older track across one line for this long, with no radar that feeds
        either beyond that line, is a wall reflection's ghost: it is not reported, and a
        track counts towards the area the radars share only once it has gone this long
        without being one (:class:`~oracle_radar.fusion.ghosts.MirrorWatch`). Chosen on the
        protocol's tune split (docs/methodology.md). None: off.
    c_max (50.0): c*, the condition-number bound of the ridge regularisation (None: off).
    ridge ("correlation"): where the ridge acts: "correlation" (the correlation matrix, so
        variances are kept and the bound does not depend on units) or "raw" (the paper's
        Eq. 17-18 on the covariance itself).
    max_latency_s (0.1): a slot is processed this long after its end (fusion-center clock).
    memory_s (5.0): sensor-track memories unseen for this long are forgotten.
    max_ahead_s (10.0): a message stamped more than this ahead of the fusion center's clock
        (the latest ``until_t`` given to :meth:`FusionCenter.step`) is dropped and counted
        (``future``): a radar clock far off, or a corrupt timestamp, would otherwise hold
        the buffer and, once due, make the center step through every slot up to it. None:
        no bound (a timestamp too large for the slot arithmetic is still dropped).
    max_gap_s (5.0): after this long without any message, every central track and sensor
        memory ends (their estimates are bare predictions by then, with covariances that
        would gate anyone) and the center jumps to the next message's slot instead of
        stepping through the silence; the skipped slots produce no output. Counted in
        ``gaps``. None: every slot is stepped through.
    boundary (None): vertices ``((x, y), ...)`` of a polygon in the central frame (m), or
        several such polygons (the rooms of a floor plan): a confirmed central track outside
        it (outside every one) is not reported (it is still tracked, so a person
        who steps back inside keeps the id). Set it to the room's walls to drop the ghosts
        that wall reflections make behind them (see :mod:`oracle_radar.fusion.region`).
    """

    slot_s: float | None = None
    association: str = "gnn"
    gate: float = 80.0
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
    absorb_gate: float | None = 50.0
    skip_empty_slots: bool = True
    id_bonus: float = 0.0
    consistency_gate: float | None = None
    second_person_gate: float | None = 9.2
    consistency_slots: int = 6
    consistency_s: float = 0.4
    consistency_min_slots: int = 3
    rejoin: bool = True
    boundary: tuple[tuple[float, float], ...] | None = None
    shared_margin_m: float | None = 0.6
    unfed_report_s: float | None = 0.3
    mirror_s: float | None = 0.5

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
