"""The fusion center: slotted track-to-track fusion of unsynchronised radars (Sec. IV-B).

Push API for live use and an offline driver on top of it::

    center = FusionCenter(poses, FusionConfig(slot_s=1 / 15))
    center.push(message)             # any order; validated, late/duplicate/bad are counted
    for slot in center.step(until_t):  # process every slot whose deadline has passed
        slot.t, slot.ids, slot.states, slot.covs   # confirmed central tracks

Slot ``m`` covers radar timestamps in ``(tau_{m-1}, tau_m]`` with ``tau_m = tau_0 + m T_c``;
it is processed once the fusion center's clock passes ``tau_m + max_latency_s`` (messages
arriving later for it are *late*: dropped and counted, exactly as a live center would do).
Per slot:

1. each radar's most recent track set in the slot is mapped into the central frame
   (``blkdiag(R, R)``) and propagated to ``tau_m`` with the CV model (Eq. 6-7; we add the
   process noise ``Q(tau_m - tau_k)`` that Eq. 7 leaves out, so propagated covariances stay
   honest);
2. central tracks are predicted by ``T_c`` (Eq. 8-9);
3. sensor-to-center association, radar by radar, then fusion (Eq. 14-15 within ``T_th``,
   Eq. 12-13 otherwise, or covariance intersection), optionally after a consistency
   check: two radars' tracks of one central track that disagree for several slots are two
   people (``consistency_gate``, off by default). Two association methods:

   - ``"paper"`` (the paper's order): previous associations still within the Mahalanobis
     gate ``A_th`` are kept; the rest is assigned by the Hungarian algorithm on the
     Mahalanobis cost, where a pair fused within ``T_th`` is compared after removing the
     sensor's previous contribution from the central track (decorrelation); accepted if
     ``<= A_th``.
   - ``"gnn"`` (the default): each central track carries a second, *association* filter
     fed by the same sensor tracks fused as if independent. Every slot each radar's tracks
     are assigned afresh (a gated Hungarian per radar) on the association filters; the
     estimate is still fused by decorrelation. The paper's order lets a radar's track that
     swapped people keep dragging its central track, and its decorrelated cost is
     smallest for the central track the sensor built itself, so two radars that see one
     person a little apart keep two tracks. The over-confident association filter makes
     the better-supported track win every radar's track of its person.
4. sensor-to-sensor association of the leftovers, radar after radar, fusing matches
   (Eq. 12-13) into new tentative central tracks;
5. m/n management: a central track is confirmed after ``confirm_m`` associated slots of its
   last ``confirm_n``, deleted when it has fewer than ``keep_m`` in its last ``keep_s``
   seconds. No duplicate tracks of one person: with ``"paper"`` the younger of two
   confirmed tracks closer than ``merge_distance_m`` is merged into the older; with
   ``"gnn"`` the younger is not reported while they are closer than
   ``suppress_distance_m`` (merging would end a person's track whenever two people meet).

The paper's decorrelated association cost subtracts the last communicated state from both
tracks' states; we use the equivalent-in-spirit and well-defined form: the central track
with the sensor's previous information removed (in information form) against the sensor's
new estimate.

The work of a slot in the default configuration ("gnn", "decorrelation") is a dozen calls
of compiled kernels (:mod:`oracle_radar.filters.kernels`); the rarer paths (the Sec. V-A
repairs, the "paper" association, covariance intersection, the consistency check, starting
tracks) are NumPy. Both give the same results to the last bit (``tests/test_fusion.py``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import ConvexHull

from oracle_radar.association.assignment import assign
from oracle_radar.filters import kernels
from oracle_radar.filters.covariance import CovarianceRepairs, repair_segments
from oracle_radar.fusion.ghosts import MirrorWatch
from oracle_radar.fusion.region import as_polygon, inside
from oracle_radar.fusion.rules import fuse_ci, fuse_independent, precision, safe
from oracle_radar.io.errors import FormatError
from oracle_radar.io.poses import PoseChange, PoseSet
from oracle_radar.io.recording import RadarMessage, parse_message
from oracle_radar.models.pose import Pose2D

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


@dataclass(frozen=True, eq=False)
class SlotOutput:
    """The confirmed central tracks at the end of one slot (central frame)."""

    t: float
    ids: np.ndarray
    states: np.ndarray
    covs: np.ndarray


@dataclass
class FusionStats:
    """Counters of what the fusion center received, dropped and did."""

    messages: int = 0
    accepted: int = 0
    late: int = 0
    future: int = 0  # stamped more than max_ahead_s ahead of the center's clock
    duplicate: int = 0
    malformed: int = 0
    unknown_radar: int = 0
    wrong_topic: int = 0  # (a live service) a radar message on another radar's topic
    too_frequent: int = 0  # (a live service) within 1 / MAX_RATE_HZ of the radar's last set
    too_large: int = 0  # (a live service) over its limits of bytes, tracks or points
    no_tracks: int = 0
    bad_tracks: int = 0
    restarts: int = 0
    pose_changes: int = 0  # radars whose pose was changed while running (set_pose)
    slots: int = 0
    gaps: int = 0  # silences longer than max_gap_s: every track ended, slots skipped
    sc_kept: int = 0
    sc_assigned: int = 0
    ss_fused: int = 0
    started: int = 0
    confirmed: int = 0
    deleted: int = 0
    merged: int = 0
    merges_vetoed: int = 0
    absorbed: int = 0
    second_people: int = 0  # leftovers not absorbed: two radars see a second person
    ejected: int = 0  # sensor tracks taken off a central track (consistency_gate)...
    ejected_coasting: int = 0  # ...of which coasting (they start nothing)
    rejoined: int = 0  # ...of which joined another central track
    suppressed: int = 0  # track-slots not reported (suppress_distance_m)
    outside: int = 0  # track-slots not reported (outside the boundary)
    outside_shared: int = 0  # track-slots not reported (one radar, outside the shared area)
    unfed: int = 0  # track-slots not reported (no radar fed the track for unfed_report_s)
    mirrored: int = 0  # track-slots not reported (a mirror image of another track: mirror_s)
    decorrelated_fusions: int = 0
    independent_fusions: int = 0
    ci_fusions: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


class FusionCenter:
    """Slotted fusion of radar track sets into central tracks (push API).

    Parameters
    ----------
    poses : radar name -> pose in the central frame (a :class:`PoseSet` or a mapping).
    config : :class:`FusionConfig`; ``slot_s`` must be set (see :func:`fuse_messages` for
        the offline driver that infers it).
    t0 : tau_0; default: the timestamp of the first accepted message, minus a slot.
    """

    def __init__(
        self,
        poses: PoseSet | Mapping[str, Pose2D],
        config: FusionConfig | None = None,
        *,
        t0: float | None = None,
    ) -> None:
        self.config = config or FusionConfig(slot_s=1 / 15)
        kernels.warm_up()
        if self.config.slot_s is None:
            raise ValueError("FusionCenter needs config.slot_s (T_c)")
        self.poses = dict(poses.poses if isinstance(poses, PoseSet) else poses)
        self.radar_index = {name: k for k, name in enumerate(self.poses)}
        self.T = float(self.config.slot_s)
        self.scale_free = self.config.ridge == "correlation"
        self.gnn = self.config.association == "gnn"
        # the deletion window in slots (never fewer than keep_min_slots)
        self.keep_n = max(self.config.keep_min_slots, min(62, round(self.config.keep_s / self.T)))
        # slots of disagreement in a row that take a track off (consistency_gate)
        c = self.config
        self.strike_n = min(
            c.consistency_slots, max(c.consistency_min_slots, round(c.consistency_s / self.T))
        )
        # the gates, narrowed in long slots (gate_slot_s)
        f = 1.0
        if c.gate_slot_s is not None and self.T > c.gate_slot_s:
            f = max(min(1.0, c.gate_floor / c.gate), c.gate_slot_s / self.T)
        self.gate = c.gate * f
        self.absorb_gate = None if c.absorb_gate is None else c.absorb_gate * f
        b = self.config.boundary  # validated by FusionConfig
        self._boundary = boundary_polygons(b) or None
        # per radar: blkdiag(R, R) and [t, 0, 0] of its pose, for batched transforms
        self._Rb = np.array([np.kron(np.eye(2), p.R) for p in self.poses.values()]).reshape(
            -1, 4, 4
        )
        self._tb = np.array([[p.x_m, p.y_m, 0.0, 0.0] for p in self.poses.values()]).reshape(-1, 4)
        # pose changes not applied yet: slot -> [(radar, pose)], and those applied
        self._pending_poses: dict[int, list[tuple[str, Pose2D]]] = {}
        self.pose_log: list[PoseChange] = []
        self.t0 = t0
        self.m = 0  # index of the next slot to process
        self.clock: float | None = None  # the latest until_t given to step()
        self.last_busy = 0  # the last slot with a message
        # per radar, the longest a track set arrived (rx) after its slot's end, late ones
        # included: what max_latency_s must cover for none to be late
        self.waits: dict[str, float] = {}
        self.max_gap_slots = (
            None if self.config.max_gap_s is None else int(np.ceil(self.config.max_gap_s / self.T))
        )
        self.buffer: dict[int, dict[str, RadarMessage]] = {}  # slot -> radar -> latest msg
        self.last_frame: dict[str, tuple[int, float]] = {}  # radar -> (frame, t) newest
        self.seen: set[tuple[str, float]] = set()
        self.stats = FusionStats()
        self.repairs = CovarianceRepairs()
        # central tracks
        self.cx = np.zeros((0, 4))
        self.cC = np.zeros((0, 4, 4))
        # the association filter of each central track (association "gnn"): the same
        # sensor tracks fused as if independent; associations are decided on it
        self.ax = np.zeros((0, 4))
        self.aC = np.zeros((0, 4, 4))
        self.cid = np.zeros(0, dtype=np.int64)
        self.chits = np.zeros(0, dtype=np.uint64)
        self.cage = np.zeros(0, dtype=np.int64)
        self.cconf = np.zeros(0, dtype=bool)
        self.cshared = np.zeros(0, dtype=bool)  # ever fed by two radars at once (confirmed)
        # per central track and radar: the last slot that radar fed it (-1: never)
        self.cfed = np.full((0, len(self.poses)), -1, dtype=np.int64)
        self.next_id = 1
        # sensor-track memory, sorted by key = radar_index << 32 | track id
        self.mkey = np.zeros(0, dtype=np.int64)
        self.mx = np.zeros((0, 4))  # last communicated state (central frame) at mt
        self.mC = np.zeros((0, 4, 4))
        self.mt = np.zeros(0)
        self.mcentral = np.zeros(0, dtype=np.int64)  # central id it was fused into (-1: none)
        self.mfused_t = np.zeros(0)
        self.mvar = np.zeros(0)  # its reported position variance (trace), as sent
        self.mstrike = np.zeros(0, dtype=np.int64)  # slots in a row it disagreed with others
        # the area radars share: the convex hull of the cells (SHARED_CELL_M) where two or
        # more radars fed one confirmed central track (None until they first do)
        self._shared: ConvexHull | None = None
        # wall reflections' ghosts, told by geometry (mirror_s)
        c = self.config
        xy = self._tb[:, :2]
        self._mirror = None if c.mirror_s is None else MirrorWatch(xy, self.T, c.mirror_s)
        self._pending: list = []  # (slot, ids, cell corners) kept back from the shared area

    # ------------------------------------------------------------------ input
    def slot_of(self, t: float) -> int:
        """Index m of the slot ``(tau_{m-1}, tau_m]`` that contains radar time ``t``."""
        return math.ceil((t - self.t0) / self.T - 1e-9)

    def tau(self, m: int) -> float:
        return self.t0 + m * self.T

    def first_slot_not_due(self, clock: float) -> int:
        """The first slot whose deadline ``tau_m + max_latency_s`` is after ``clock``: the
        slot a change made at that clock (:meth:`set_pose`) takes effect in."""
        return int(np.floor((clock - self.config.max_latency_s - self.t0) / self.T + 1e-9)) + 1

    def push(self, message: RadarMessage | Mapping[str, Any], *, source: str = "<push>") -> bool:
        """Offer one radar message. Returns whether it was accepted; every rejection is
        counted in :attr:`stats` (malformed, unknown radar, late, duplicate, no tracks)."""
        self.stats.messages += 1
        if not isinstance(message, RadarMessage):
            try:
                message = parse_message(message, source=source, drop_bad_tracks=True)
            except FormatError:
                self.stats.malformed += 1
                return False
        else:
            message = self._validated(message)
            if message is None:
                return False
        self.stats.bad_tracks += int(message.extra.get("dropped_tracks", 0))
        if message.radar not in self.poses:
            self.stats.unknown_radar += 1
            return False
        if not message.has_tracks:
            self.stats.no_tracks += 1
            return False
        key = (message.radar, message.t)
        if key in self.seen:
            self.stats.duplicate += 1
            return False
        cfg = self.config
        if (
            self.clock is not None
            and cfg.max_ahead_s is not None
            and message.t - self.clock > cfg.max_ahead_s
        ):
            self.stats.future += 1
            return False
        if self.t0 is None:
            self.t0 = message.t - self.T
        k = (message.t - self.t0) / self.T
        if not abs(k) < 2.0**52:  # beyond the slot arithmetic (a timestamp far off)
            if k > 0:
                self.stats.future += 1
            else:
                self.stats.late += 1
            return False
        m = self.slot_of(message.t)
        if message.rx is not None:
            wait = message.rx - self.tau(m)
            if wait > self.waits.get(message.radar, -math.inf):  # (NaN: not kept)
                self.waits[message.radar] = wait
        if m < self.m:
            self.stats.late += 1
            return False
        self._check_restart(message)
        self.seen.add(key)
        slot = self.buffer.setdefault(m, {})
        old = slot.get(message.radar)
        if old is None or message.t > old.t:  # the most recent track set of the slot wins
            slot[message.radar] = message
        self.stats.accepted += 1
        return True

    def _validated(self, msg: RadarMessage) -> RadarMessage | None:
        """Cheap checks at push time; covariances are checked for PSD per slot, batched."""
        if not math.isfinite(msg.t):
            self.stats.malformed += 1
            return None
        return msg

    def _check_restart(self, msg: RadarMessage) -> None:
        """A radar has restarted when its frame counter goes back while its clock goes on
        (a message that is merely late goes back in both): its track ids now mean other
        people, so its sensor-track memories are forgotten."""
        if msg.frame is None:
            return
        last = self.last_frame.get(msg.radar)
        if last is not None and msg.frame < last[0] and msg.t > last[1]:
            self.stats.restarts += 1
            self._forget(self.radar_index[msg.radar])
        if last is None or msg.t > last[1]:
            self.last_frame[msg.radar] = (msg.frame, msg.t)

    def set_pose(self, radar: str, pose: Pose2D, slot: int | None = None) -> int:
        """Use ``pose`` (central frame) for ``radar`` from slot ``slot`` on (default: the
        next slot to process, :attr:`m`); returns that slot. The radar's track memories
        are forgotten when it takes effect (its last states were mapped with the old pose,
        and decorrelation would take out information the central tracks never had from
        it); the central tracks go on. :attr:`pose_log` lists each change applied; the
        same changes at the same slots reproduce a run offline (:func:`fuse_messages`)."""
        if radar not in self.poses:
            raise ValueError(f"set_pose: unknown radar {radar!r} (known: {sorted(self.poses)})")
        if not (np.isfinite([pose.x_m, pose.y_m, pose.theta_rad]).all()):
            raise ValueError(f"set_pose: the pose of {radar!r} is not finite: {pose}")
        m = self.m if slot is None else max(int(slot), self.m)
        self._pending_poses.setdefault(m, []).append((radar, pose))
        return m

    def _apply_poses(self) -> None:
        """Apply the pose changes due by slot :attr:`m`, in the order they were set."""
        for m in sorted(k for k in self._pending_poses if k <= self.m):
            for radar, pose in self._pending_poses.pop(m):
                r = self.radar_index[radar]
                self.poses[radar] = pose
                self._Rb[r] = np.kron(np.eye(2), pose.R)
                self._tb[r] = [pose.x_m, pose.y_m, 0.0, 0.0]
                self._forget(r)
                if self._mirror is not None:
                    self._mirror.set_radars(self._tb[:, :2])
                self.stats.pose_changes += 1
                self.pose_log.append(PoseChange(self.m, radar, pose))

    # ------------------------------------------------------------------ stepping
    def step(self, until_t: float) -> list[SlotOutput]:
        """Process every slot whose deadline ``tau_m + max_latency_s`` is ``<= until_t``
        (fusion-center clock) and return their outputs."""
        out: list[SlotOutput] = []
        if self.clock is None or until_t > self.clock:
            self.clock = float(until_t)
        if self.t0 is None:
            return out
        lat = self.config.max_latency_s
        while self.tau(self.m) + lat <= until_t:
            if self._pending_poses:
                self._apply_poses()
            if self.m in self.buffer:
                self.last_busy = self.m
            elif self.max_gap_slots is not None and self.m - self.last_busy > self.max_gap_slots:
                self._jump(until_t)
                continue
            out.append(self._process_slot(self.m))
            self.m += 1
        return out

    def _jump(self, until_t: float) -> None:
        """A silence of more than ``max_gap_s``: end every central track and memory, then
        move to the next buffered slot or the last slot due by ``until_t``, whichever
        comes first, without processing the empty slots between. The silence goes on
        until a slot holds a message (``last_busy`` is left as it is): a live center whose
        timer steps it through the silence skips the same slots as an offline one stepped
        once, at the next message's arrival."""
        if len(self.cx) or len(self.mkey):
            self.stats.gaps += 1
            self.stats.deleted += len(self.cx)
            self._keep_tracks(np.zeros(len(self.cx), dtype=bool))
            self._mem_keep(np.zeros(len(self.mkey), dtype=bool))
        due = self.first_slot_not_due(until_t)
        nxt = min(self.buffer) if self.buffer else due
        self.m = max(self.m + 1, min(nxt, due))

    def flush(self) -> list[SlotOutput]:
        """Process every slot up to the last buffered message."""
        if not self.buffer:
            return []
        last = max(self.buffer)
        return self.step(self.tau(last) + self.config.max_latency_s)

    # ------------------------------------------------------------------ memory
    #: The sensor-track memory's parallel arrays, row k of each for key ``mkey[k]``.
    _MEM = ("mkey", "mx", "mC", "mt", "mcentral", "mfused_t", "mvar", "mstrike")

    def _mem_keep(self, keep: np.ndarray) -> None:
        for f in self._MEM:
            setattr(self, f, getattr(self, f)[keep])

    def _forget(self, r: int) -> None:
        """Forget every sensor-track memory of radar index ``r``."""
        self._mem_keep((self.mkey >> 32) != r)

    def _mem_lookup(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        idx = np.searchsorted(self.mkey, keys)
        found = idx < len(self.mkey)
        found[found] = self.mkey[idx[found]] == keys[found]
        return idx, found

    def _mem_store(self, keys, x, C, t, central, fused_t, var, strike=None, found_at=None) -> None:
        """Remember each sensor track's last fused state; ``found_at``: the
        :meth:`_mem_lookup` of ``keys``, when the memory has not changed since."""
        if strike is None:
            strike = np.zeros(len(keys), dtype=np.int64)
        idx, found = self._mem_lookup(keys) if found_at is None else found_at
        if found.all():  # the common slot: every track is known
            self.mx[idx], self.mC[idx], self.mt[idx] = x, C, t
            self.mcentral[idx], self.mfused_t[idx] = central, fused_t
            self.mvar[idx], self.mstrike[idx] = var, strike
            return
        if np.ndim(fused_t) == 0:
            fused_t = np.full(len(keys), fused_t)
        rows = dict(
            zip(
                self._MEM,
                (keys, x, C, np.full(len(keys), t), central, fused_t, var, strike),
                strict=True,
            )
        )
        fi = idx[found]
        for f in self._MEM[1:]:
            getattr(self, f)[fi] = rows[f][found]
        new = ~found
        if new.any():
            for f in self._MEM:
                setattr(self, f, np.concatenate([getattr(self, f), rows[f][new]]))
            o = np.argsort(self.mkey, kind="stable")
            self._mem_keep(o)

    # ------------------------------------------------------------------ the slot
    def _sensor_tracks(self, m: int, tau: float):
        """All radars' track sets of slot ``m``, in the central frame, propagated to ``tau``
        (Eq. 6-7 plus process noise): keys (n,), radar index (n,), x (n, 4), C (n, 4, 4),
        and the position variance (trace) each radar reported (n,), before propagation."""
        cfg = self.config
        msgs = list(self.buffer.pop(m, {}).values())
        msgs = [msg for msg in msgs if msg.n_tracks]
        if not msgs:
            return (
                np.zeros(0, dtype=np.int64),
                np.zeros(0, dtype=np.int64),
                np.zeros((0, 4)),
                np.zeros((0, 4, 4)),
                np.zeros(0),
            )
        x = np.concatenate([msg.states for msg in msgs])
        C = np.concatenate([msg.covs for msg in msgs])
        tids = np.concatenate([msg.track_ids for msg in msgs]).astype(np.int64)
        # bad input (NaN, infinite, not symmetric PSD, beyond MAX_STATE, an id that does not
        # fit the 32 bits of the memory key) is dropped and counted, never fused; the rest
        # move by blkdiag(R, R) and [t, 0, 0] of their radar and are propagated to tau
        c = np.ascontiguousarray
        ok, ridx, keys, x, C, var, n_bad = kernels.sensor_tracks(
            c(x, dtype=float),
            c(C, dtype=float),
            tids,
            np.array([self.radar_index[msg.radar] for msg in msgs], dtype=np.int64),
            np.array([tau - msg.t for msg in msgs], dtype=float),
            np.array([msg.n_tracks for msg in msgs], dtype=np.int64),
            self._Rb,
            self._tb,
            float(cfg.q_accel),
            MAX_STATE,
            1e-9,
            -1.0 if cfg.c_max is None else float(cfg.c_max),
            self.scale_free,
            1e-9,
        )
        if len(ridx) < len(ok):
            self.stats.bad_tracks += len(ok) - len(ridx)
        if n_bad:
            C = safe(C, self.repairs, "sensor", cfg.c_max, self.scale_free)
        else:
            self.repairs.checked += len(C)
        return keys, ridx, x, C, var

    def _process_slot(self, m: int) -> SlotOutput:
        cfg = self.config
        tau = self.tau(m)
        T = self.T
        gnn = self.gnn
        t_th = cfg.t_th_slots * T
        self.stats.slots += 1
        empty = not self.buffer.get(m)  # no radar reported in this slot: no evidence
        keys, ridx, xs, Cs, var = self._sensor_tracks(m, tau)
        if len(self.seen) > 4096:
            self.seen = {k for k in self.seen if k[1] > tau - 4 * T - cfg.max_latency_s}

        # 2. predict central tracks (Eq. 8-9) and sensor memories to tau
        if len(self.cx) or len(self.mkey):
            c = np.ascontiguousarray
            ax, aC = (self.ax, self.aC) if gnn else (self.cx[:0], self.cC[:0])
            self.cx, self.cC, ax, aC, self.mx, self.mC = kernels.predict_tracks(
                self.cx, self.cC, c(ax), c(aC), self.mx, self.mC, self.mt, T, tau, cfg.q_accel
            )
            if gnn:
                self.ax, self.aC = ax, aC
            self.mt = np.full(len(self.mkey), tau)
        ax, aC = (self.ax, self.aC) if gnn else (self.cx, self.cC)  # what associates
        M, N = len(self.cx), len(keys)
        hit = np.zeros(M, dtype=bool)
        used_s = np.zeros(N, dtype=bool)
        ejected = np.zeros(N, dtype=bool)  # taken off a central track: another person
        pc = np.zeros(0, dtype=np.int64)
        ps = np.zeros(0, dtype=np.int64)
        # each sensor track's memory row, the central track (index) it was last fused
        # into (-1: none) and whether that was within T_th
        midx, found, ci, recent = kernels.previous_associations(
            self.cid, self.mkey, self.mcentral, self.mfused_t, keys, tau, t_th
        )
        if M and N and gnn:
            # 3. Mahalanobis costs on the association filters, gated; one Hungarian per
            # radar (a central track takes at most one track of each radar)
            pc, ps = kernels.gnn_assign(
                ax, aC, xs, Cs, ridx, ci, len(self.poses), self.gate, cfg.id_bonus
            )
            used_s[ps] = True
            self.stats.sc_assigned += len(ps)
        elif M and N:
            # 3a. (paper) previous associations still inside the gate are kept
            js = np.flatnonzero(ci >= 0)
            kept_c = kept_s = np.zeros(0, dtype=np.int64)
            if len(js):
                d = self._pair_mahalanobis(self.cx[ci[js]], self.cC[ci[js]], xs[js], Cs[js])
                js = js[d <= self.gate]
                # one track of each radar per central track: keep the first
                _, first = np.unique(ci[js] * 4096 + ridx[js], return_index=True)
                kept_s, kept_c = js[first], ci[js[first]]
                used_s[kept_s] = True
                self.stats.sc_kept += len(kept_s)
            # 3b. the rest: Mahalanobis costs (decorrelated for pairs fused within T_th with
            # the "decorrelation" rule), Hungarian per radar (a central track takes at most
            # one track of each radar), the gate on the cost itself
            rs = np.flatnonzero(~used_s)
            new_c = new_s = np.zeros(0, dtype=np.int64)
            if len(rs):
                D = self._gated_costs(ax, aC, xs[rs], Cs[rs], self.gate)
                if cfg.rule == "decorrelation":
                    D = self._decorrelated_costs(D, rs, ci, recent, midx, xs, Cs)
                taken = np.zeros((M, len(self.poses)), dtype=bool)
                taken[kept_c, ridx[kept_s]] = True
                # a track with one feasible central track that no other track of its radar
                # can take is assigned as is; one Hungarian per radar solves the contested
                # rest (compiled: kernels.assign_per_radar)
                c, j = kernels.assign_per_radar(D, taken, ridx[rs], ci[rs], self.gate, 0.0)
                if len(c):
                    new_c, new_s = c, rs[j]
                    used_s[new_s] = True
                    self.stats.sc_assigned += len(new_s)
            pc = np.concatenate([kept_c, new_c])
            ps = np.concatenate([kept_s, new_s])
        if len(pc):
            strike = np.zeros(len(ps), dtype=np.int64)
            if cfg.consistency_gate is not None and len(pc) > 1:
                pc, ps, strike, free, moved = self._check_consistency(
                    pc, ps, ridx, xs, Cs, var, ax, aC, midx, found
                )
                used_s[free] = False
                ejected[moved] = True
            if len(pc):
                self._fuse_sc(pc, ps, keys, xs, Cs, var, strike, midx, found, recent, tau)
                hit[pc] = True
                self.cfed[pc, ridx[ps]] = m

        # 4. sensor-to-sensor association of the leftovers, radar after radar
        rest = np.flatnonzero(~used_s)
        if len(rest) and self.absorb_gate is not None and self.cconf.any():
            # a leftover inside the gate of a confirmed central track is that person seen
            # twice (a radar's duplicate, or a track its radar already gave to another
            # central track): it starts nothing
            conf = np.flatnonzero(self.cconf)
            D = self._gated_costs(ax[conf], aC[conf], xs[rest], Cs[rest], self.absorb_gate)
            if cfg.second_person_gate is not None:
                D = self._second_person(D, conf, rest, ridx, xs, Cs, m)
            # (one taken off a central track by the consistency check is another person)
            near = (D.min(axis=0) <= self.absorb_gate) & ~ejected[rest]
            self.stats.absorbed += int(near.sum())
            rest = rest[~near]
        if len(rest):
            hit = self._start_tracks(rest, keys, ridx, xs, Cs, var, tau, hit)

        # 5. m/n management, merging; forget stale memories
        if not (empty and cfg.skip_empty_slots):
            self._manage(hit, tau)
        if len(self.mkey):
            stale = tau - self.mfused_t > cfg.memory_s
            if stale.any():
                self._mem_keep(~stale)
        # not reported: a track no radar fed for unfed_report_s, the younger of two closer
        # than suppress_distance_m that no radar fed both of (most likely one person)
        c, n_unfed, n_shadow = kernels.report_mask(
            self.cconf,
            self.cfed,
            self.cage,
            np.ascontiguousarray(self.cx[:, :2]),
            m,
            T,
            -1.0 if cfg.unfed_report_s is None else float(cfg.unfed_report_s),
            max(0, self.m - self.keep_n),
            float(cfg.suppress_distance_m or 0.0),
            bool(cfg.merge_veto),
        )
        self.stats.unfed += n_unfed
        self.stats.suppressed += n_shadow
        since = max(0, self.m - self.keep_n)
        if self._mirror is not None and c.any():
            ghost = self._mirror.update(
                m, self.cid, self.cx, self.cC, self.cage, self.cconf, self.cfed, since
            )
            if ghost.any():
                self.stats.mirrored += int((ghost & c).sum())
                c = c & ~ghost
        if cfg.shared_margin_m is not None and c.any():
            lone = self._outside_shared(c, cfg.shared_margin_m)
            self.stats.outside_shared += int(lone.sum())
            c = c & ~lone
        if self._boundary is not None and c.any():
            shown = np.flatnonzero(c)
            xy = self.cx[shown, :2]
            out = shown[~np.any([inside(xy, p) for p in self._boundary], axis=0)]
            self.stats.outside += len(out)
            c = c.copy()  # c may be self.cconf itself
            c[out] = False
        return SlotOutput(tau, self.cid[c], self.cx[c], self.cC[c])  # (copies: c is a mask)

    def _check_consistency(self, pc, ps, ridx, xs, Cs, var, ax, aC, midx, found):
        """The consistency check (:meth:`_eject`) and the join of the tracks it takes off
        (:meth:`_rejoin`, with ``rejoin``). Returns the slot's pairs ``(pc, ps)`` after both,
        their strike counts, the sensor tracks left free (taken off and not joined) and,
        of those, the ones not coasting (they may start central tracks)."""
        pc, ps, strike, gone, gone_c, coasting = self._eject(
            pc, ps, xs, Cs, var, ax, aC, midx, found
        )
        moved, moved_c = gone[~coasting], gone_c[~coasting]
        if len(moved) and self.config.rejoin:
            jc, js = self._rejoin(pc, ps, moved, moved_c, ridx, xs, Cs, ax, aC)
            if len(js):
                pc, ps = np.concatenate([pc, jc]), np.concatenate([ps, js])
                strike = np.concatenate([strike, np.zeros(len(js), dtype=np.int64)])
                gone, moved = np.setdiff1d(gone, js), np.setdiff1d(moved, js)
        return pc, ps, strike, gone, moved

    def _eject(self, pc, ps, xs, Cs, var, ax, aC, midx, found):
        """The consistency check of the slot's sensor-to-center pairs ``(pc, ps)``: a
        sensor track that has disagreed with another radar's track of its central track for
        ``strike_n`` slots in a row is taken off it. Returns the pairs kept, their
        strike counts (slots in a row of disagreement, kept in the sensor-track memory), the
        sensor tracks taken off and which of those are coasting: a track whose reported
        position variance grew by :data:`COAST_GROWTH` since its last message is one its
        radar predicts without detections (a lost track drifting off): it starts nothing."""
        cfg = self.config
        out = self._disagreeing(pc, ps, xs, Cs, ax, aC, cfg.consistency_gate)
        strike = np.zeros(len(ps), dtype=np.int64)
        if not out.any():  # the common slot: nobody disagrees, every strike count resets
            none = np.zeros(0, dtype=np.int64)
            return pc, ps, strike, none, none, np.zeros(0, dtype=bool)
        f = out & found[ps]
        strike[f] = self.mstrike[midx[ps[f]]]
        strike[out] += 1
        out &= strike >= self.strike_n
        gone = ps[out]
        coasting = found[gone].copy()
        coasting[coasting] = var[gone[coasting]] > self.mvar[midx[gone[coasting]]] * COAST_GROWTH
        self.stats.ejected += len(gone)
        self.stats.ejected_coasting += int(coasting.sum())
        return pc[~out], ps[~out], strike[~out], gone, pc[out], coasting

    def _rejoin(self, pc, ps, moved, moved_c, ridx, xs, Cs, ax, aC):
        """Central tracks for the sensor tracks ``moved`` just taken off the central tracks
        ``moved_c`` (not coasting): a radar's track that moved from one person to the next
        belongs to the next person's central track, if there is one. It joins a central
        track inside the gate (association filters ``(ax, aC)``, one Hungarian) that its
        radar does not feed this slot and none of whose members (this slot's tracks of other
        radars, pairs ``(pc, ps)``) disagrees with it at ``consistency_gate``; the rest
        start tracks of their own (a person no central track holds yet, as when a radar
        resolves a third person its neighbours blur into two). Returns the new pairs."""
        cfg = self.config
        empty = np.zeros(0, dtype=np.int64)
        M, G = len(ax), len(moved)
        if not (M and G):
            return empty, empty
        D = self._gated_costs(ax, aC, xs[moved], Cs[moved], self.gate)
        D[moved_c, np.arange(G)] = np.inf
        feeds = np.zeros((M, len(self.poses)), dtype=bool)
        feeds[pc, ridx[ps]] = True
        D[feeds[:, ridx[moved]]] = np.inf
        k, g = np.nonzero(np.isfinite(D[pc]))  # member k of a candidate central track
        if len(k):
            sk, sg = ps[k], moved[g]
            d2 = self._pair_mahalanobis(xs[sk, :2], Cs[sk, :2, :2], xs[sg, :2], Cs[sg, :2, :2])
            veto = np.zeros((M, G), dtype=bool)
            np.logical_or.at(veto, (pc[k], g), d2 > cfg.consistency_gate)
            D[veto] = np.inf
        a, b = assign(D, self.gate)
        self.stats.rejoined += len(b)
        return a.astype(np.int64), moved[b]

    def _second_person(self, D, conf, rest, ridx, xs, Cs, m: int) -> np.ndarray:
        """The absorb costs ``D`` (confirmed central tracks ``conf`` x leftovers ``rest``)
        with the leftovers that are a second person set to ``inf``: leftovers of two
        radars, within ``second_person_gate`` of each other, beside the same central track
        that both radars feed this slot with another track. Each radar then sees two people
        there, and the two agree on where the second one is (two people who start side by
        side are one cluster for every radar, so one central track holds both; later the
        radars resolve them, and absorbing the second person's tracks would keep them
        under one track for good)."""
        fed = (self.cfed[conf][:, ridx[rest]] == m) & (D <= self.absorb_gate)
        cand = np.flatnonzero(fed.any(axis=0))
        if len(cand) < 2:
            return D
        host = np.where(fed[:, cand], D[:, cand], np.inf).argmin(axis=0)
        i, j = np.triu_indices(len(cand), 1)
        i_s, j_s = rest[cand[i]], rest[cand[j]]
        pair = (host[i] == host[j]) & (ridx[i_s] != ridx[j_s])
        if not pair.any():
            return D
        i, j, i_s, j_s = i[pair], j[pair], i_s[pair], j_s[pair]
        d2 = self._pair_mahalanobis(xs[i_s, :2], Cs[i_s, :2, :2], xs[j_s, :2], Cs[j_s, :2, :2])
        agree = d2 <= self.config.second_person_gate
        if agree.any():
            second = np.unique(cand[np.concatenate([i[agree], j[agree]])])
            D = D.copy()
            D[:, second] = np.inf
            self.stats.second_people += len(second)
        return D

    def _disagreeing(self, pc, ps, xs, Cs, ax, aC, gate: float) -> np.ndarray:
        """Which sensor-to-center pairs ``(pc, ps)`` to take off their central track because
        two radars' tracks given to it disagree: of every two tracks of one central track
        whose positions are further apart than ``gate`` (squared Mahalanobis distance on
        their own covariances), the one further from the central track's prediction
        ``(ax, aC)``. One track per radar goes to a central track, so two such tracks are
        two radars' views; when they disagree they see two people (three people walking
        abreast blur into two clusters for a radar in front of them, and each of its two
        tracks sits between two people)."""
        n = len(pc)
        out = np.zeros(n, dtype=bool)
        o = np.argsort(pc, kind="stable")
        g = pc[o]
        ii, jj = [], []
        for k in range(1, n):
            same = np.flatnonzero(g[k:] == g[:-k])
            if not len(same):
                break
            ii.append(o[same])
            jj.append(o[same + k])
        if not ii:
            return out
        i, j = np.concatenate(ii), np.concatenate(jj)
        si, sj = ps[i], ps[j]
        d2 = self._pair_mahalanobis(xs[si, :2], Cs[si, :2, :2], xs[sj, :2], Cs[sj, :2, :2])
        bad = d2 > gate
        if not bad.any():
            return out
        i, j = i[bad], j[bad]
        # the distance of each pair's two tracks to the prediction of their central track
        u = np.unique(np.concatenate([i, j]))
        dpred = np.zeros(n)
        dpred[u] = self._pair_mahalanobis(
            xs[ps[u], :2], Cs[ps[u], :2, :2], ax[pc[u], :2], aC[pc[u], :2, :2]
        )
        out[np.where(dpred[i] >= dpred[j], i, j)] = True
        return out

    def _outside_shared(self, c: np.ndarray, margin_m: float) -> np.ndarray:
        """Confirmed central tracks ``c`` that only one radar has ever fed (in the deletion
        window of every slot) and that lie further than ``margin_m`` outside the area the
        radars share (the convex hull of where two or more radars fed one confirmed track,
        learned as the run goes, from every confirmed track in the run's first deletion
        window).
        One radar alone sees a wall reflection's ghost behind the wall, where no two radars
        ever agree on anyone."""
        # (cfed is -1 for a radar that never fed the track: not recent in the first slots)
        # warm-up: in the first deletion window nothing is learned yet, and every confirmed
        # track counts as shared (where people are at the start seeds the area)
        warm = self.m < self.keep_n and len(self.poses) >= 2
        hull = self._shared
        shared, lone, pts = kernels.shared_cells(
            np.ascontiguousarray(self.cx[:, :2]),
            c,
            self.cfed,
            max(0, self.m - self.keep_n),
            warm,
            SHARED_CELL_M,
            np.zeros((0, 3)) if hull is None else hull.equations,
        )
        if self._mirror is not None and not warm:
            # a track's places widen the area, and the track counts as shared, only once it
            # has gone mirror_s without being a mirror image: two radars may see an image
            # at once before it is recognised
            pts, shared = self._delayed_cells(shared)
        if len(pts):  # a cell's corners always span an area; only those outside widen it
            if hull is not None:
                pts = np.concatenate([hull.points[hull.vertices], pts])
            self._shared = ConvexHull(pts)
        self.cshared |= shared
        lone &= ~self.cshared
        if self._shared is None or not lone.any():
            return np.zeros(len(c), dtype=bool)
        idx = np.flatnonzero(lone)
        out = np.zeros(len(c), dtype=bool)
        xy = np.ascontiguousarray(self.cx[idx, :2])
        out[idx] = kernels.outside_by(self._shared.equations, xy) > margin_m
        return out

    def _delayed_cells(self, shared: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The shared tracks ``shared`` of this slot kept back for ``mirror_s``: returns the
        corners of the grid cells (SHARED_CELL_M) of those kept back that long whose track
        has not been a mirror image since and that lie outside the shared area, and which
        of the current tracks have been kept back that long (they count as shared)."""
        mw = self._mirror
        idx = np.flatnonzero(shared)
        if len(idx):
            self._pending.append((self.m, self.cid[idx].tolist(), self.cx[idx, :2].copy()))
        xy, done = [], set()
        while self._pending and self._pending[0][0] <= self.m - mw.need:
            _, ids, pos = self._pending.pop(0)
            ok = [k for k, i in enumerate(ids) if i not in mw.ever_]
            if ok:
                xy.append(pos[ok])
                done.update(ids[k] for k in ok)
        now = np.zeros(len(shared), dtype=bool)
        if not done:
            return np.zeros((0, 2)), now
        for k, i in enumerate(self.cid.tolist()):
            now[k] = i in done
        c = np.floor(np.concatenate(xy) / SHARED_CELL_M)
        pts = np.concatenate([c + o for o in ((0, 0), (1, 0), (0, 1), (1, 1))]) * SHARED_CELL_M
        if self._shared is not None:  # only corners outside the area widen it
            pts = pts[kernels.outside_by(self._shared.equations, pts) > 1e-9]
        return pts, now

    def _start_tracks(self, rest, keys, ridx, xs, Cs, var, tau, hit):
        cfg = self.config
        gx = np.zeros((0, 4))
        gC = np.zeros((0, 4, 4))
        owner_of = np.full(len(keys), -1, dtype=np.int64)  # group of each leftover track
        for r in np.unique(ridx[rest]):
            js = rest[ridx[rest] == r]
            take = np.zeros(len(js), dtype=bool)
            if len(gx):
                a, b = assign(self._gated_costs(gx, gC, xs[js], Cs[js], self.gate), self.gate)
                if len(a):
                    gx[a], gC[a] = fuse_independent(
                        gx[a],
                        gC[a],
                        xs[js[b]],
                        Cs[js[b]],
                        counters=self.repairs,
                        c_max=cfg.c_max,
                        site="ss",
                        scale_free=self.scale_free,
                    )
                    owner_of[js[b]] = a
                    take[b] = True
                    self.stats.ss_fused += len(a)
            new = js[~take]
            owner_of[new] = len(gx) + np.arange(len(new))
            gx = np.concatenate([gx, xs[new]])
            gC = np.concatenate([gC, Cs[new]])
        n_new = len(gx)
        ids = np.arange(self.next_id, self.next_id + n_new, dtype=np.int64)
        self.next_id += n_new
        self.cx = np.concatenate([self.cx, gx])
        self.cC = np.concatenate([self.cC, gC])
        if self.gnn:
            self.ax = np.concatenate([self.ax, gx])
            self.aC = np.concatenate([self.aC, gC])
        self.cid = np.concatenate([self.cid, ids])
        self.chits = np.concatenate([self.chits, np.zeros(n_new, dtype=np.uint64)])
        self.cage = np.concatenate([self.cage, np.zeros(n_new, dtype=np.int64)])
        self.cconf = np.concatenate([self.cconf, np.zeros(n_new, dtype=bool)])
        self.cshared = np.concatenate([self.cshared, np.zeros(n_new, dtype=bool)])
        fed = np.full((n_new, len(self.poses)), -1, dtype=np.int64)
        fed[owner_of[rest], ridx[rest]] = self.m
        self.cfed = np.concatenate([self.cfed, fed])
        self.stats.started += n_new
        self._mem_store(
            keys[rest],
            xs[rest],
            Cs[rest],
            tau,
            ids[owner_of[rest]],
            np.full(len(rest), tau),
            var[rest],
        )
        return np.concatenate([hit, np.ones(n_new, dtype=bool)])

    def _close_pairs(
        self, idx: np.ndarray, dist_m: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The pairs ``(a, b)`` of tracks ``idx`` closer than ``dist_m`` (in index order),
        and whether each is vetoed as a duplicate: a radar fed both in one slot of the
        deletion window, so it sees two people there (``merge_veto``)."""
        empty = np.zeros(0, dtype=np.int64)
        if len(idx) < 2:
            return empty, empty, np.zeros(0, dtype=bool)
        a, b, both = kernels.close_pairs(
            np.ascontiguousarray(self.cx[idx, :2]),
            np.ascontiguousarray(self.cfed[idx]),
            max(0, self.m - self.keep_n),
            float(dist_m),
        )
        return idx[a], idx[b], both & self.config.merge_veto

    def _gated_costs(self, xa, Ca, xb, Cb, gate: float) -> np.ndarray:
        """The (M, N) squared Mahalanobis distances, computed only for pairs that can be
        inside ``gate`` (``inf`` elsewhere): a pair's distance is at least
        ``|dp|^2 / (tr Ca_p + tr Cb_p)`` (``p``: the position block), a cheap bound that
        prunes most pairs of a large scene before any 4x4 solve."""
        c = np.ascontiguousarray
        return kernels.gated_costs(c(xa), c(Ca), c(xb), c(Cb), float(gate))

    def _pair_mahalanobis(self, xa, Ca, xb, Cb) -> np.ndarray:
        c = np.ascontiguousarray
        return kernels.pair_mahalanobis(c(xa), c(Ca), c(xb), c(Cb))

    def _decorrelated_costs(self, D, rs, ci, recent, midx, xs, Cs) -> np.ndarray:
        """Replace the cost of pairs fused within T_th by the distance between the central
        track without the sensor's previous information and the sensor's new estimate."""
        k = np.flatnonzero(recent[rs] & (ci[rs] >= 0))
        if not len(k):
            return D
        js = rs[k]
        rows = ci[js]
        mi = midx[js]
        Pc, Pbar = precision(self.cC[rows]), precision(self.mC[mi])
        Pdec = safe(
            Pc - Pbar, self.repairs, "decorrelated-cost", self.config.c_max, self.scale_free
        )
        y = (Pc @ self.cx[rows][..., None])[..., 0] - (Pbar @ self.mx[mi][..., None])[..., 0]
        Cdec = precision(Pdec)
        xdec = (Cdec @ y[..., None])[..., 0]
        D = D.copy()
        D[rows, k] = self._pair_mahalanobis(xdec, Cdec, xs[js], Cs[js])
        return D

    def _fuse_sc(self, pc, ps, keys, xs, Cs, var, strike, midx, found, recent, tau) -> None:
        """Fuse every sensor-to-center pair of the slot. In information form the paper's
        sequential fusion of one radar after another is a sum, so all pairs are fused at
        once: ``P = P_c + sum_s (P_s - P_bar_s)``, ``y = P_c x_c + sum_s (P_s x_s - P_bar_s
        x_bar_s)`` (``P_bar`` only for pairs fused into this central track within T_th).
        Compiled (:meth:`_fuse_compiled`) unless a repair is due."""
        cfg = self.config
        args = (pc, ps, keys, xs, Cs, var, strike, midx, found)
        if cfg.rule != "ci" and self._fuse_compiled(*args, recent, tau):
            return
        xs_, Cs_ = xs[ps], Cs[ps]
        jobs = []
        if cfg.rule == "ci":
            self._fuse_ci_rounds(pc, xs_, Cs_)
            Ps = precision(Cs_) if self.gnn else None
        else:
            same = np.zeros(len(pc), dtype=bool)
            fm = found[ps] & recent[ps]
            same[fm] = self.mcentral[midx[ps[fm]]] == self.cid[pc[fm]]
            self.stats.decorrelated_fusions += int(same.sum())
            self.stats.independent_fusions += int((~same).sum())
            mi = midx[ps[same]]
            Ps = precision(Cs_)
            dP = Ps.copy()
            dy = kernels.matvec(Ps, xs_)
            if same.any():
                Pbar = precision(self.mC[mi])
                dP[same] -= Pbar
                dy[same] -= kernels.matvec(Pbar, self.mx[mi])
            jobs.append((self.cx, self.cC, dP, dy, "sc"))
        if self.gnn:
            # the association filters: every pair fused as if independent
            jobs.append((self.ax, self.aC, Ps, kernels.matvec(Ps, xs_), None))
        if jobs:
            self._add_information(pc, jobs)
        self._remember_fused(pc, ps, keys, xs_, Cs_, var, strike, midx, found, tau)

    def _remember_fused(self, pc, ps, keys, xs_, Cs_, var, strike, midx, found, tau) -> None:
        """Each fused sensor track's memory: its state and covariance now, its central
        track, its reported variance and strike count (the memory is as the slot looked it
        up: the fusion is its first change)."""
        self._mem_store(
            keys[ps],
            xs_,
            Cs_,
            tau,
            self.cid[pc],
            tau,
            var[ps],
            strike,
            found_at=(midx[ps], found[ps]),
        )

    def _fuse_compiled(self, pc, ps, keys, xs, Cs, var, strike, midx, found, recent, tau) -> bool:
        """The "decorrelation" rule's fusion and memory (:func:`kernels.fuse_and_remember`),
        the arithmetic of the NumPy path in the same order. False (nothing changed) when a
        precision or covariance needs a Sec. V-A repair: the NumPy path then repairs and
        counts it."""
        cfg = self.config
        ax, aC = (self.ax, self.aC) if self.gnn else (self.cx[:0], self.cC[:0])
        n, n_same, stored = kernels.fuse_and_remember(
            self.cx,
            self.cC,
            ax,
            aC,
            self.cid,
            pc,
            ps,
            xs,
            Cs,
            var,
            strike,
            midx,
            found,
            recent,
            self.mx,
            self.mC,
            self.mt,
            self.mcentral,
            self.mfused_t,
            self.mvar,
            self.mstrike,
            tau,
            -1.0 if cfg.c_max is None else float(cfg.c_max),
            self.scale_free,
            1e-9,
        )
        if n < 0:
            return False
        self.repairs.checked += (3 if self.gnn else 2) * n  # as safe(), repair_segments()
        self.stats.decorrelated_fusions += n_same
        self.stats.independent_fusions += len(pc) - n_same
        if not stored:  # a sensor track new to the memory: rows are added
            self._remember_fused(pc, ps, keys, xs[ps], Cs[ps], var, strike, midx, found, tau)
        return True

    def _add_information(self, pc, jobs) -> None:
        """In place, for each job ``(x, C, dP, dy, site)``: rows ``pc`` of the tracks
        ``(x, C)`` gain the information ``(dP, dy)`` (summed per track). ``site``: the repair
        counters' name, the precision repaired too; None: only the covariance (``dP`` is a
        sum of positive definite precisions). The jobs share ``pc`` and are solved as one
        batch."""
        cfg = self.config
        u = np.unique(pc)
        n = len(u)
        Pu = precision(np.concatenate([C[u] for _x, C, *_ in jobs]))
        P = Pu.copy()
        y = kernels.matvec(Pu, np.concatenate([x[u] for x, *_ in jobs]))
        pos = np.searchsorted(u, pc)
        for k, (_x, _C, dP, dy, _site) in enumerate(jobs):
            kernels.scatter_add(P, y, pos + k * n, np.ascontiguousarray(dP), dy)
        for k, (*_, site) in enumerate(jobs):
            if site is not None:
                seg = slice(k * n, (k + 1) * n)
                P[seg] = safe(P[seg], self.repairs, f"{site}:precision", cfg.c_max, self.scale_free)
        Cn = repair_segments(
            precision(P),
            [(f"{site or 'assoc'}:covariance", n) for *_, site in jobs],
            cfg.c_max,
            scale_free=self.scale_free,
            counters=self.repairs,
        )
        for k, (x, C, *_) in enumerate(jobs):
            Ck = Cn[k * n : (k + 1) * n]
            x[u] = kernels.matvec(Ck, y[k * n : (k + 1) * n])
            C[u] = Ck

    def _fuse_ci_rounds(self, pc, xs_, Cs_) -> None:
        """Covariance intersection is pairwise: fuse each central track with its matched
        sensor tracks one round at a time (round k takes every central's k-th match)."""
        order = np.argsort(pc, kind="stable")
        pcs = pc[order]
        rank = np.arange(len(pcs)) - np.searchsorted(pcs, pcs)
        for k in range(int(rank.max()) + 1 if len(rank) else 0):
            sel = order[rank == k]
            c = pc[sel]
            self.cx[c], self.cC[c] = fuse_ci(
                self.cx[c],
                self.cC[c],
                xs_[sel],
                Cs_[sel],
                counters=self.repairs,
                c_max=self.config.c_max,
                scale_free=self.scale_free,
            )
            self.stats.ci_fusions += len(sel)

    def _manage(self, hit: np.ndarray, tau: float) -> None:
        cfg = self.config
        self.chits, self.cage, newly, dead = kernels.manage_tracks(
            self.chits,
            hit,
            self.cage,
            self.cconf,
            cfg.confirm_m,
            cfg.confirm_n,
            cfg.keep_m,
            self.keep_n,
        )
        self.stats.confirmed += int(newly.sum())
        self.cconf |= newly
        # merge duplicates: the younger of two confirmed tracks closer than merge_distance_m
        pa = pb = vetoed = ()
        if cfg.merge_distance_m:
            pa, pb, vetoed = self._close_pairs(
                np.flatnonzero(self.cconf & ~dead), cfg.merge_distance_m
            )
        for a, b, v in zip(pa, pb, vetoed, strict=True):
            if dead[a] or dead[b]:
                continue
            if v:
                self.stats.merges_vetoed += 1
                continue
            old, young = (a, b) if self.cage[a] >= self.cage[b] else (b, a)
            dead[young] = True
            self.chits[old] |= self.chits[young]
            self.cshared[old] |= self.cshared[young]
            self.mcentral[self.mcentral == self.cid[young]] = self.cid[old]
            self.stats.merged += 1
        if dead.any():
            self.stats.deleted += int(dead.sum())
            self._keep_tracks(~dead)

    def _keep_tracks(self, k: np.ndarray) -> None:
        """Keep the central tracks ``k`` (a mask), drop the rest."""
        self.cx, self.cC, self.cid = self.cx[k], self.cC[k], self.cid[k]
        if self.gnn:
            self.ax, self.aC = self.ax[k], self.aC[k]
        self.chits, self.cage, self.cconf = self.chits[k], self.cage[k], self.cconf[k]
        self.cfed, self.cshared = self.cfed[k], self.cshared[k]


#: The grid (m) on which the area the radars share is remembered.
SHARED_CELL_M = 0.25


def fuse_messages(
    messages: Iterable[RadarMessage],
    poses: PoseSet | Mapping[str, Pose2D],
    config: FusionConfig | None = None,
    *,
    t0: float | None = None,
    until: float | None = None,
    since_rx: float | None = None,
    pose_changes: Iterable[PoseChange] = (),
) -> tuple[list[SlotOutput], FusionCenter]:
    """Offline fusion of a recording, exactly as the live center would see it.

    With arrival times (``rx``) the messages are pushed in arrival order and the center's
    clock is ``rx``: before each message every slot whose deadline has passed is processed,
    so a message arriving after its slot closed is late, as it would be live. Without
    ``rx`` the messages are taken in timestamp order with no latency. ``t0`` (tau_0, the
    slot grid's origin) defaults to one slot before the earliest timestamp; ``until``
    (a fusion-center clock) processes the slots due by then after the last message, as a
    live center does until it stops. A live service's tau_0 and last clock reproduce its
    output exactly from its recording. ``since_rx`` leaves out the messages that arrived
    before it (those a self-calibrating service let go while it waited). ``pose_changes``:
    radars' poses changed from a slot on, as a live service that adopted them logged them
    (:meth:`FusionCenter.set_pose`).
    """
    msgs = [
        m
        for m in messages
        if m.has_tracks and (since_rx is None or (m.rx is not None and m.rx >= since_rx))
    ]
    cfg = config or FusionConfig()
    if cfg.slot_s is None:
        from oracle_radar.calibration.calibrator import median_frame_period

        cfg = FusionConfig(**{**cfg.__dict__, "slot_s": median_frame_period(msgs)})
    live = bool(msgs) and all(m.rx is not None for m in msgs)
    order = sorted(msgs, key=(lambda m: m.rx) if live else (lambda m: m.t))
    # tau_0: one slot before the earliest timestamp, whatever order the messages come in
    if t0 is None and msgs:
        t0 = min(m.t for m in msgs) - cfg.slot_s
    center = FusionCenter(poses, cfg, t0=t0)
    for change in pose_changes:
        center.set_pose(change.radar, change.pose, change.slot)
    out: list[SlotOutput] = []
    for msg in order:
        if live:
            out += center.step(msg.rx)
        center.push(msg)
    if until is not None:
        out += center.step(until)
    out += center.flush()
    return out, center


def slots_to_table(slots: list[SlotOutput]):
    """Fused-track table (``t,track_id,x,y,vx,vy``) of slot outputs."""
    from oracle_radar.io.tables import TrackTable

    rows = [s for s in slots if len(s.ids)]
    if not rows:
        return TrackTable.empty(with_velocity=True)
    return TrackTable(
        np.concatenate([np.full(len(s.ids), s.t) for s in rows]),
        np.concatenate([s.ids for s in rows]),
        np.vstack([s.states[:, :2] for s in rows]),
        np.vstack([s.states[:, 2:4] for s in rows]),
    )
