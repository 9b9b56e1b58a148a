"""The fusion center: slotted track-to-track fusion of unsynchronised radars (Sec. IV-B).

Push API for live use (:func:`~oracle_radar.fusion.offline.fuse_messages` drives it over a
recording)::

    center = FusionCenter(poses, FusionConfig(slot_s=1 / 15))
    center.push(message)             # any order; validated, late/duplicate/bad are counted
    for slot in center.step(until_t):  # process every slot whose deadline has passed
        slot.t, slot.ids, slot.states, slot.covs   # confirmed central tracks

Slot ``m`` covers radar timestamps in ``(tau_{m-1}, tau_m]`` with ``tau_m = tau_0 + m T_c``;
it is processed once the fusion center's clock passes ``tau_m + max_latency_s`` (messages
arriving later for it are *late*: dropped and counted, exactly as a live center would do).
:class:`FusionCenter` is the slot scheduler (input, validation, lateness, silences, pose
changes); a slot (:meth:`FusionCenter._process_slot`) is a pipeline of parts, each in its
own module and holding its own few settings:

1. the radars' track sets of the slot, mapped into the central frame (``blkdiag(R, R)``)
   and propagated to ``tau_m`` with the CV model (Eq. 6-7, with the process noise
   ``Q(tau_m - tau_k)`` that Eq. 7 leaves out, so propagated covariances stay honest);
2. central tracks and sensor-track memories predicted to ``tau_m`` (Eq. 8-9);
3. sensor-to-center association (:mod:`~oracle_radar.fusion.associate`: global nearest
   neighbour on association filters, the default, or the paper's order), optionally the
   consistency check (:mod:`~oracle_radar.fusion.consistency`), then the update
   (:mod:`~oracle_radar.fusion.update`: information decorrelation, Eq. 14-15 within
   ``T_th`` and Eq. 12-13 otherwise, or covariance intersection);
4. the leftovers (:mod:`~oracle_radar.fusion.initiate`): absorbed into a confirmed track
   they duplicate, or grouped across radars into new tentative central tracks;
5. m/n management and merging (:mod:`~oracle_radar.fusion.manage`);
6. the report filters (:mod:`~oracle_radar.fusion.report`): tracks no radar feeds,
   duplicates, mirror images, lone tracks outside the shared area, the boundary.

The state is two structures of arrays (:mod:`~oracle_radar.fusion.store`): the central
tracks and each sensor track's memory. The paper's decorrelated association cost subtracts
the last communicated state from both tracks' states; we use the equivalent-in-spirit and
well-defined form: the central track with the sensor's previous information removed (in
information form) against the sensor's new estimate.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from oracle_radar.filters.covariance import CovarianceRepairs
from oracle_radar.fusion import kernels
from oracle_radar.fusion.associate import GnnAssociation, PaperAssociation
from oracle_radar.fusion.config import (
    ASSOCIATIONS,
    CONSISTENCY_GATE,
    MAX_STATE,
    PAPER_SETTINGS,
    RULES,
    FusionConfig,
    boundary_polygons,
)
from oracle_radar.fusion.consistency import ConsistencyCheck
from oracle_radar.fusion.ghosts import MirrorWatch
from oracle_radar.fusion.initiate import Absorb, start_tracks
from oracle_radar.fusion.manage import TrackManagement
from oracle_radar.fusion.report import (
    Boundary,
    MirrorImages,
    Newcomers,
    PairBounces,
    SharedArea,
    Stitch,
    Unfed,
)
from oracle_radar.fusion.rules import safe
from oracle_radar.fusion.slot import FusionStats, Pairs, SlotOutput, SlotTracks
from oracle_radar.fusion.store import Memory, Tracks
from oracle_radar.fusion.update import fuse_pairs
from oracle_radar.io.errors import FormatError
from oracle_radar.io.poses import PoseChange, PoseSet
from oracle_radar.io.recording import RadarMessage, parse_message
from oracle_radar.models.pose import Pose2D

__all__ = [
    "ASSOCIATIONS",
    "CONSISTENCY_GATE",
    "PAPER_SETTINGS",
    "RULES",
    "FusionCenter",
    "FusionConfig",
    "FusionStats",
    "SlotOutput",
    "boundary_polygons",
]


class FusionCenter:
    """Slotted fusion of radar track sets into central tracks (push API).

    Parameters
    ----------
    poses : radar name -> pose in the central frame (a :class:`PoseSet` or a mapping).
    config : :class:`FusionConfig`; ``slot_s`` must be set (see :func:`fuse_messages` for
        the offline driver that infers it).
    t0 : tau_0; default: the timestamp of the first accepted message, minus a slot.
    aligned : with no ``t0``, put the slots' ends on whole multiples of the slot length
        (tau_0 the multiple at or before the first message, minus a slot): every center
        that does so, on any machine, steps the same slots, so the areas of a building
        can be joined slot by slot.
    """

    def __init__(
        self,
        poses: PoseSet | Mapping[str, Pose2D],
        config: FusionConfig | None = None,
        *,
        t0: float | None = None,
        aligned: bool = False,
    ) -> None:
        self.config = c = config or FusionConfig(slot_s=1 / 15)
        self.aligned = bool(aligned)
        kernels.warm_up()
        if c.slot_s is None:
            raise ValueError("FusionCenter needs config.slot_s (T_c)")
        self.poses = dict(poses.poses if isinstance(poses, PoseSet) else poses)
        self.radar_index = {name: k for k, name in enumerate(self.poses)}
        self.T = float(c.slot_s)
        self.scale_free = c.ridge == "correlation"
        # the deletion window in slots (never fewer than keep_min_slots)
        self.keep_n = max(c.keep_min_slots, min(62, round(c.keep_s / self.T)))
        # the gates, narrowed in long slots (gate_slot_s)
        f = 1.0
        if c.gate_slot_s is not None and self.T > c.gate_slot_s:
            f = max(min(1.0, c.gate_floor / c.gate), c.gate_slot_s / self.T)
        self.gate = c.gate * f
        self.absorb_gate = None if c.absorb_gate is None else c.absorb_gate * f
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
        self.max_gap_slots = None if c.max_gap_s is None else int(np.ceil(c.max_gap_s / self.T))
        self.buffer: dict[int, dict[str, RadarMessage]] = {}  # slot -> radar -> latest msg
        self.last_frame: dict[str, tuple[int, float]] = {}  # radar -> (frame, t) newest
        self.seen: set[tuple[str, float]] = set()
        self.stats = FusionStats()
        self.repairs = CovarianceRepairs()
        self.next_id = 1
        # the central ids of the tracks the last slot reported, in its order (it reports
        # them under other ids where Stitch gave a track a lost one's)
        self.reported = np.zeros(0, dtype=np.int64)
        self.tracks = Tracks(len(self.poses), association_filters=c.association == "gnn")
        self.memory = Memory()
        # the slot's parts
        if c.association == "gnn":
            self.associate = GnnAssociation(self.gate)
        else:
            self.associate = PaperAssociation(self.gate, c.rule == "decorrelation")
        self.consistency = None
        if c.consistency_gate is not None:
            # slots of disagreement in a row that take a track off
            strike_n = min(
                c.consistency_slots, max(c.consistency_min_slots, round(c.consistency_s / self.T))
            )
            self.consistency = ConsistencyCheck(c.consistency_gate, strike_n, self.gate)
        self.absorb = (
            None if self.absorb_gate is None else Absorb(self.absorb_gate, c.second_person_gate)
        )
        self.manage = TrackManagement(
            c.confirm_m, c.confirm_n, c.keep_m, self.keep_n, c.merge_distance_m, c.merge_veto
        )
        # wall reflections' ghosts, told by geometry (mirror_s)
        self.mirror = None if c.mirror_s is None else MirrorWatch(self.radar_xy, self.T, c.mirror_s)
        self.shared_area = (
            None if c.shared_margin_m is None else SharedArea(c.shared_margin_m, self.mirror)
        )
        polygons = boundary_polygons(c.boundary)
        self.report = [Unfed(c.unfed_report_s, c.suppress_distance_m, c.merge_veto)]
        if c.newcomer_s is not None:
            self.report.append(Newcomers(c.newcomer_s, c.newcomer_distance_m, c.newcomer_witnesses))
        if self.mirror is not None:
            self.report.append(MirrorImages(self.mirror))
        if c.bounce_s is not None:
            self.report.append(PairBounces(c.bounce_s, self.T))
        if self.shared_area is not None:
            self.report.append(self.shared_area)
        if polygons:
            self.report.append(Boundary(polygons))
        self.stitch = (
            None
            if c.stitch_s is None
            else Stitch(c.stitch_s, c.stitch_m, c.stitch_walk_m_s, not c.stitch_hidden)
        )

    # ------------------------------------------------------------------ input
    def slot_of(self, t: float) -> int:
        """Index m of the slot ``(tau_{m-1}, tau_m]`` that contains radar time ``t``."""
        return math.ceil((t - self.t0) / self.T - 1e-9)

    @property
    def radar_xy(self) -> np.ndarray:
        """The radars' positions ``(R, 2)`` in the central frame, in radar index order."""
        return self._tb[:, :2]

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
            start = math.floor(message.t / self.T) * self.T if self.aligned else message.t
            self.t0 = start - self.T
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
            self.memory.forget(self.radar_index[msg.radar])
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
                self.memory.forget(r)
                if self.mirror is not None:
                    self.mirror.set_radars(self.radar_xy)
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
        if len(self.tracks) or len(self.memory):
            self.stats.gaps += 1
            self.stats.deleted += len(self.tracks)
            self.tracks.keep(np.zeros(len(self.tracks), dtype=bool))
            self.memory.keep(np.zeros(len(self.memory), dtype=bool))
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
    # ------------------------------------------------------------------ the slot
    def _sensor_tracks(self, m: int, tau: float) -> SlotTracks:
        """All radars' track sets of slot ``m``, in the central frame, propagated to ``tau``
        (Eq. 6-7 plus process noise), with the position variance (trace) each radar
        reported, before propagation."""
        cfg = self.config
        msgs = list(self.buffer.pop(m, {}).values())
        msgs = [msg for msg in msgs if msg.n_tracks]
        if not msgs:
            i0 = np.zeros(0, dtype=np.int64)
            return SlotTracks(m, tau, i0, i0, np.zeros((0, 4)), np.zeros((0, 4, 4)), np.zeros(0))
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
        return SlotTracks(m, tau, keys, ridx, x, C, var)

    def _process_slot(self, m: int) -> SlotOutput:
        cfg, tr = self.config, self.tracks
        tau = self.tau(m)
        self.stats.slots += 1
        empty = not self.buffer.get(m)  # no radar reported in this slot: no evidence
        s = self._sensor_tracks(m, tau)
        if len(self.seen) > 4096:
            self.seen = {k for k in self.seen if k[1] > tau - 4 * self.T - cfg.max_latency_s}
        self._predict(tau)
        s.midx, s.found, s.ci, s.recent = kernels.previous_associations(
            tr.id,
            self.memory.key,
            self.memory.central,
            self.memory.fused_t,
            s.keys,
            tau,
            cfg.t_th_slots * self.T,
        )
        hit = np.zeros(len(tr), dtype=bool)
        pairs = self.associate(self, s) if len(tr) and len(s) else Pairs.none()
        if len(pairs) and self.consistency is not None:
            pairs = self.consistency(self, s, pairs)
        if len(pairs):
            fuse_pairs(self, s, pairs)
            hit[pairs.pc] = True
            tr.fed[pairs.pc, s.ridx[pairs.ps]] = m
        rest = np.flatnonzero(~s.used)
        if self.absorb is not None:
            rest = self.absorb(self, s, rest)
        if len(rest):
            n_new = start_tracks(self, s, rest, self.gate)
            hit = np.concatenate([hit, np.ones(n_new, dtype=bool)])
        if not (empty and cfg.skip_empty_slots):
            self.manage(self, hit)
        if len(self.memory):  # forget stale memories
            stale = tau - self.memory.fused_t > cfg.memory_s
            if stale.any():
                self.memory.keep(~stale)
        c = self.report[0](self, m, None)
        for f in self.report[1:]:
            if c.any():
                c = f(self, m, c)
        x = tr.x[c]  # (copies: c is a mask)
        self.reported = tr.id[c]
        ids = self.reported if self.stitch is None else self.stitch(self, tau, self.reported, x)
        return SlotOutput(tau, ids, x, tr.C[c])

    def _predict(self, tau: float) -> None:
        """Predict the central tracks (and their association filters) and the sensor-track
        memories to ``tau`` (Eq. 8-9)."""
        tr, mem = self.tracks, self.memory
        if not (len(tr) or len(mem)):
            return
        c = np.ascontiguousarray
        ax, aC = tr.filters()
        tr.x, tr.C, ax, aC, mem.x, mem.C = kernels.predict_tracks(
            tr.x, tr.C, c(ax), c(aC), mem.x, mem.C, mem.t, self.T, tau, self.config.q_accel
        )
        if tr.assoc:
            tr.ax, tr.aC = ax, aC
        mem.t = np.full(len(mem), tau)
