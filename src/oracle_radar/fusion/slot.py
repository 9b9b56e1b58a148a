"""What a fusion slot works on and gives out: its sensor tracks as every step sees them
(:class:`SlotTracks`), the pairs fused (:class:`Pairs`), the confirmed tracks it reports
(:class:`SlotOutput`) and the center's counters (:class:`FusionStats`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class SlotTracks:
    """The sensor tracks of slot ``m``, in the central frame, propagated to ``tau``.

    keys : ``radar_index << 32 | track id``; ridx : the radar index; xs, Cs : states and
    covariances; var : the position variance (trace) each radar reported, before
    propagation. midx, found : each track's row in the sensor-track memory and whether it
    has one; ci : the central track (index) it was last fused into (-1: none); recent :
    whether that was within T_th. used : given to a central track this slot; ejected :
    taken off one by the consistency check (another person).
    """

    m: int
    tau: float
    keys: np.ndarray
    ridx: np.ndarray
    xs: np.ndarray
    Cs: np.ndarray
    var: np.ndarray
    midx: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    found: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    ci: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    recent: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    used: np.ndarray = field(init=False)
    ejected: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.used = np.zeros(len(self.keys), dtype=bool)
        self.ejected = np.zeros(len(self.keys), dtype=bool)

    def __len__(self) -> int:
        return len(self.keys)


@dataclass
class Pairs:
    """The slot's sensor-to-center pairs: central track ``pc[k]`` takes sensor track
    ``ps[k]``; ``strike[k]``: slots in a row it has disagreed with another radar's track of
    its central track."""

    pc: np.ndarray
    ps: np.ndarray
    strike: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.strike is None:
            self.strike = np.zeros(len(self.ps), dtype=np.int64)

    def __len__(self) -> int:
        return len(self.pc)

    @classmethod
    def none(cls) -> Pairs:
        return cls(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))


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
    stitched: int = 0  # new tracks reported under a lost track's id (stitch_s)
    stitch_renamed: int = 0  # tracks reported again under a new id (theirs taken up)
    mirrored: int = 0  # track-slots not reported (a mirror image of another track: mirror_s)
    bounces: int = 0  # track-slots not reported (a bounce between two people: bounce_s)
    newcomers: int = 0  # track-slots not reported (a young one-radar track: newcomer_s)
    decorrelated_fusions: int = 0
    independent_fusions: int = 0
    ci_fusions: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)
