"""Two per-radar trackers that are not ours, so that the fusion is judged on tracks it did
not make: a deliberately plain textbook tracker, and tracks as TI's people-tracking
firmware reports them.

- :class:`PlainTracker`: DBSCAN clusters (no split of a cluster that holds two people, no
  finer re-clustering), each centroid a position measurement with one isotropic std, a CV
  Kalman filter, global nearest neighbour (SciPy's Hungarian on gated squared Mahalanobis
  distances), 3-of-5 confirmation, deletion after a number of frames without a hit.
- :func:`firmware_tracks`: tracks re-reported as a TI board does: a state covariance the
  firmware does not give (a user sets one fixed position and velocity std, as
  ``oracle import-ti`` does), and ids drawn from a small pool and reused once free (TI's
  gtrack keeps a fixed number of track units, 0..N-1, in a free list).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from oracle_radar.filters.kalman import kf_predict, kf_update
from oracle_radar.io.recording import RadarMessage
from oracle_radar.models.motion import H_POSITION, cv_process_noise, cv_transition
from oracle_radar.sensor.clustering import dbscan

#: The per-radar trackers a simulation can run (``Scenario.tracker_kind``).
TRACKER_KINDS = ("ours", "plain", "firmware")


@dataclass(frozen=True)
class PlainConfig:
    """Settings of :class:`PlainTracker` (textbook values, not tuned on our data).

    eps_m (0.5), min_samples (3), min_cluster_points (4): DBSCAN on (x, y).
    sigma_m (0.15): the std of a cluster centroid in x and y.
    q_accel (2.0): white-noise acceleration PSD of the CV model, m^2/s^3.
    init_speed_std_mps (1.5): velocity std of a new track.
    gate_chi2 (9.21): gate on the innovation's squared Mahalanobis distance (chi-square 2
        at 99 %).
    confirm_m, confirm_n (3, 5): a track is confirmed when hit in 3 of its first 5 frames,
        else deleted.
    max_misses (8): a confirmed track is deleted after this many frames in a row without
        a hit.
    """

    eps_m: float = 0.5
    min_samples: int = 3
    min_cluster_points: int = 4
    sigma_m: float = 0.15
    q_accel: float = 2.0
    init_speed_std_mps: float = 1.5
    gate_chi2: float = 9.21
    confirm_m: int = 3
    confirm_n: int = 5
    max_misses: int = 8


@dataclass
class PlainTracker:
    """The plain per-radar tracker (see the module text); push API like
    :class:`~oracle_radar.sensor.tracker.RadarTracker`."""

    radar: str = "r1"
    config: PlainConfig = field(default_factory=PlainConfig)

    def __post_init__(self) -> None:
        self.x_ = np.zeros((0, 4))
        self.P_ = np.zeros((0, 4, 4))
        self.ids_ = np.zeros(0, dtype=np.int64)
        self.hits_ = np.zeros(0, dtype=np.int64)  # frames with a hit, while tentative
        self.age_ = np.zeros(0, dtype=np.int64)
        self.misses_ = np.zeros(0, dtype=np.int64)  # frames in a row without a hit
        self.confirmed_ = np.zeros(0, dtype=bool)
        self.t_: float | None = None
        self.next_id_ = 1

    def _centroids(self, points: np.ndarray | None) -> np.ndarray:
        cfg = self.config
        if points is None or len(points) == 0:
            return np.zeros((0, 2))
        xy = np.asarray(points, dtype=float)[:, :2]
        xy = xy[np.isfinite(xy).all(axis=1) & (np.abs(xy) < 1e3).all(axis=1)]
        if len(xy) == 0:
            return np.zeros((0, 2))
        labels = dbscan(xy, cfg.eps_m, cfg.min_samples)
        k = labels.max() + 1
        sizes = np.bincount(labels[labels >= 0], minlength=k)
        sums = np.zeros((k, 2))
        np.add.at(sums, labels[labels >= 0], xy[labels >= 0])
        big = sizes >= cfg.min_cluster_points
        return sums[big] / sizes[big, None]

    def step(self, t_s: float, points: np.ndarray | None, *, frame: int | None = None):
        """Process one frame; returns the message of confirmed tracks at ``t_s`` (a frame
        not after the previous one changes nothing)."""
        cfg = self.config
        if self.t_ is not None and not t_s > self.t_:
            return self._message(self.t_, frame)
        dt = 0.0 if self.t_ is None else t_s - self.t_
        self.t_ = float(t_s)
        if len(self.x_) and dt > 0:
            self.x_, self.P_ = kf_predict(
                self.x_, self.P_, cv_transition(dt), cv_process_noise(dt, cfg.q_accel)
            )
        z = self._centroids(points)
        R = cfg.sigma_m**2 * np.eye(2)
        hit = np.zeros(len(self.x_), dtype=bool)
        used = np.zeros(len(z), dtype=bool)
        if len(self.x_) and len(z):
            y = z[None, :, :] - self.x_[:, None, :2]
            S = self.P_[:, None, :2, :2] + R
            d2 = np.einsum("mni,mni->mn", y, np.linalg.solve(S, y[..., None])[..., 0])
            cost = np.where(d2 <= cfg.gate_chi2, d2, 1e6)
            rows, cols = linear_sum_assignment(cost)
            ok = cost[rows, cols] <= cfg.gate_chi2
            rows, cols = rows[ok], cols[ok]
            if len(rows):
                res = kf_update(self.x_[rows], self.P_[rows], z[cols], R, H_POSITION)
                self.x_[rows], self.P_[rows] = res.x, res.P
                hit[rows] = used[cols] = True
        self.age_ += 1
        self.hits_ += hit
        self.misses_ = np.where(hit, 0, self.misses_ + 1)
        newly = ~self.confirmed_ & (self.hits_ >= cfg.confirm_m)
        self.confirmed_ |= newly
        dead = (~self.confirmed_ & (self.age_ >= cfg.confirm_n)) | (
            self.confirmed_ & (self.misses_ >= cfg.max_misses)
        )
        keep = ~dead
        self.x_, self.P_, self.ids_ = self.x_[keep], self.P_[keep], self.ids_[keep]
        self.hits_, self.age_ = self.hits_[keep], self.age_[keep]
        self.misses_, self.confirmed_ = self.misses_[keep], self.confirmed_[keep]
        new = z[~used]
        if len(new):  # every unused cluster starts a tentative track
            m = len(new)
            P0 = np.zeros((m, 4, 4))
            P0[:, :2, :2] = R
            P0[:, 2, 2] = P0[:, 3, 3] = cfg.init_speed_std_mps**2
            self.x_ = np.concatenate([self.x_, np.column_stack([new, np.zeros((m, 2))])])
            self.P_ = np.concatenate([self.P_, P0])
            self.ids_ = np.concatenate([self.ids_, np.arange(self.next_id_, self.next_id_ + m)])
            self.next_id_ += m
            self.hits_ = np.concatenate([self.hits_, np.ones(m, dtype=np.int64)])
            self.age_ = np.concatenate([self.age_, np.ones(m, dtype=np.int64)])
            self.misses_ = np.concatenate([self.misses_, np.zeros(m, dtype=np.int64)])
            self.confirmed_ = np.concatenate([self.confirmed_, np.zeros(m, dtype=bool)])
        return self._message(self.t_, frame)

    def _message(self, t_s: float, frame: int | None) -> RadarMessage:
        c = self.confirmed_
        return RadarMessage.with_tracks(
            self.radar, t_s, self.ids_[c], self.x_[c], self.P_[c], frame=frame
        )


@dataclass(frozen=True)
class FirmwareConfig:
    """How :func:`firmware_tracks` re-reports tracks.

    position_std_m (0.15), velocity_std_mps (0.4): the fixed state std (radar frame).
    id_pool (20): track ids 0..id_pool-1, each reused once its track has ended (TI's
        people-tracking demos allocate 20 or 25 track units).
    """

    position_std_m: float = 0.15
    velocity_std_mps: float = 0.4
    id_pool: int = 20


def firmware_tracks(
    messages: Iterable[RadarMessage], config: FirmwareConfig | None = None
) -> Iterator[RadarMessage]:
    """Messages with tracks re-reported as TI's firmware would (module text): the same
    states, a fixed covariance, ids from a pool of ``id_pool`` reused in the order they
    were freed. Tracks beyond the pool are not reported (the firmware has no unit for
    them). Per radar, in the order given."""
    cfg = config or FirmwareConfig()
    cov = np.diag([cfg.position_std_m**2] * 2 + [cfg.velocity_std_mps**2] * 2)
    free: dict[str, deque[int]] = {}
    units: dict[str, dict[int, int]] = {}  # radar -> own id -> firmware id
    for msg in messages:
        if not msg.has_tracks:
            yield msg
            continue
        pool = free.setdefault(msg.radar, deque(range(cfg.id_pool)))
        held = units.setdefault(msg.radar, {})
        ids = [int(i) for i in msg.track_ids]
        for gone in sorted(set(held) - set(ids)):  # ended tracks free their units
            pool.append(held.pop(gone))
        rows = []
        for k, i in enumerate(ids):
            if i not in held and pool:
                held[i] = pool.popleft()
            if i in held:
                rows.append(k)
        yield RadarMessage.with_tracks(
            msg.radar,
            msg.t,
            np.array([held[ids[k]] for k in rows], dtype=np.int64),
            msg.states[rows],
            np.repeat(cov[None], len(rows), axis=0),
            frame=msg.frame,
            points=msg.points,
            rx=msg.rx,
        )
