"""Per-radar people tracker (the paper's Sec. III-B, after Pegoraro et al., 2021).

Each frame:

1. predict every track with the CV model over the frame interval;
2. cluster the ground-plane point cloud with DBSCAN (optionally with scaled doppler as a
   third feature); a cluster that holds the predicted positions of two or more confirmed
   tracks is split between them, each point to the nearest prediction (the track-aided
   clustering of TI's people-tracking firmware does the same job by associating points to
   tracks); keep clusters with at least ``min_cluster_points`` points;
3. take each cluster's centroid as a position measurement with a range/azimuth-dependent
   covariance (:func:`measurement_cov`), plus ``split_sigma_m`` squared for the pieces of a
   split cluster (the cut between two people is a guess; the larger variance also
   down-weights these samples in self-calibration, which weights by precision);
4. gate measurement-track pairs by the Mahalanobis distance of the innovation and assign
   them with the Hungarian algorithm;
5. update assigned tracks (Joseph form); unassigned tracks coast on their prediction;
6. start a tentative track from each unassigned cluster that is not inside an existing
   track; confirm a track once it has been hit in ``confirm_m`` of its last ``confirm_n``
   frames; delete a confirmed track once it has fewer than ``keep_m`` hits in its last
   ``keep_n`` frames, and a tentative one once it can no longer be confirmed in time;
7. report the confirmed tracks (state, covariance, the frame's timestamp).

The tracker is a plain push object: ``tracker.step(t_s, points) -> RadarMessage``.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, replace

import numpy as np

from oracle_radar.association.assignment import assign
from oracle_radar.filters.kalman import kf_predict, kf_update
from oracle_radar.io.recording import RadarMessage
from oracle_radar.models.motion import H_POSITION, cv_process_noise, cv_transition
from oracle_radar.models.radar import polar_measurement_cov
from oracle_radar.sensor.clustering import dbscan
from oracle_radar.sensor.lifecycle import mn_decide, push_hits
from oracle_radar.sensor.static import (
    STACKED_SHARE,
    STATIC_AUTO_SHARE,
    STATIC_PROBE_CLOUDS,
    point_keys,
    repeated_share,
)

#: No radar reports a point further than this (m) in any coordinate: such a point is corrupt
#: and dropped (counted in ``TrackerStats.bad_points``) before it can overflow the clustering.
MAX_POINT_M = 1e3


@dataclass(frozen=True)
class TrackerConfig:
    """Settings of the per-radar tracker. Every value has a documented default.

    Clustering
        eps_m (0.4): DBSCAN neighbourhood radius on the ground plane, m.
        min_samples (3): DBSCAN core-point threshold.
        doppler_weight_s (0.0): doppler is added as a third feature scaled by this many
            seconds (m per m/s); 0 clusters on (x, y) only.
        min_cluster_points (4): clusters with fewer points are not measurements.
        min_snr (None): points below this SNR are dropped first (None keeps all).
        static_doppler_mps (None): points whose |doppler| is at most this (m/s) are
            dropped first: static-clutter removal in software, for radars configured
            without it, which report walls and furniture every frame (0 drops the
            zero-doppler bin only, what the radar's own removal takes out). A person who
            stands still is lost with them, as with the radar's removal. None keeps all
            (radars that remove static clutter themselves, as TI's people-tracking chains
            and the simulator do); :func:`track_messages` then sets 0 itself for a radar
            whose points are mostly at zero doppler.
        max_height_m (None): points higher than this are dropped when z is meaningful.
        split_clusters (True): a cluster that holds the predicted positions of two or more
            confirmed tracks is split between them, each point to the nearest prediction
            (people walking side by side merge into one DBSCAN cluster; the tracks know
            there are two), when the predictions are...
        split_min_separation_m (0.35): ...at least this far apart, and each lies within...
        split_radius_m (0.35): ...this distance of one of the cluster's points.
        split_sigma_m (0.15): isotropic std added to the measurement noise of a centroid
            from a split cluster (the boundary between two people is a guess, so its
            centroid is a worse measurement than a whole cluster's).
        refine_eps_m (0.25): a cluster wider than one person (std along its major axis
            above refine_std_m) is clustered again with this smaller radius, and divided
            where that gives two or more clusters of min_cluster_points: people who walk
            abreast from the start, whom the split above cannot divide (it needs a
            confirmed track for each). A single person's cluster is seldom that wide,
            so one person's tracks hardly change. A cloud that repeats most of the
            radar's previous cloud (several frames stacked into each, as some recordings
            are saved; :func:`~oracle_radar.sensor.static.repeated_share`) is not
            clustered again: its clusters are drawn out along each walk, and dividing
            them cuts people in two (``stats_.stacked_clouds`` counts such clouds). Must
            be below eps_m.
            None: off.
        refine_std_m (0.2): ...the std (m) along a cluster's major axis above which it is
            clustered again.
    Measurement model
        sigma_r_m (0.06), sigma_az_deg (2.0): noise of a cluster centroid in range and
            azimuth; the azimuth term grows as 1/cos(azimuth).
        sigma_body_m (0.10): isotropic term for where on the body the centroid falls.
    Motion model
        q_accel (1.5): white-noise acceleration PSD, m^2/s^3.
        init_speed_std_mps (1.0): velocity standard deviation of a new track.
    Association
        gate_chi2 (13.8): Mahalanobis gate on the 2-D innovation (99.9 % of chi-square 2).
        init_exclusion_m (0.6): a cluster closer than this to a track does not start a new
            one (a person split into two clusters is still one person).
    Track management (m/n)
        confirm_m, confirm_n (4, 6): hits needed among the last frames to confirm.
        keep_m, keep_n (1, 10): a confirmed track survives while it has at least keep_m hits
            in its last keep_n frames (10 frames = 0.67 s of coasting at 15 Hz).
        merge_distance_m (0.3): of two confirmed tracks closer than this, the younger one
            is deleted (duplicate tracks of one person).
        max_position_std_m (1.0): a track whose position std exceeds this is deleted.
    """

    eps_m: float = 0.4
    min_samples: int = 3
    doppler_weight_s: float = 0.0
    min_cluster_points: int = 4
    min_snr: float | None = None
    static_doppler_mps: float | None = None
    max_height_m: float | None = None
    split_clusters: bool = True
    split_min_separation_m: float = 0.35
    split_radius_m: float = 0.35
    split_sigma_m: float = 0.15
    refine_eps_m: float | None = 0.25
    refine_std_m: float = 0.2
    sigma_r_m: float = 0.06
    sigma_az_deg: float = 2.0
    sigma_body_m: float = 0.10
    q_accel: float = 1.5
    init_speed_std_mps: float = 1.0
    gate_chi2: float = 13.8
    init_exclusion_m: float = 0.6
    confirm_m: int = 4
    confirm_n: int = 6
    keep_m: int = 1
    keep_n: int = 10
    merge_distance_m: float = 0.3
    max_position_std_m: float = 1.0

    def __post_init__(self) -> None:
        if not 1 <= self.confirm_m <= self.confirm_n <= 62:
            raise ValueError("need 1 <= confirm_m <= confirm_n <= 62")
        if not 1 <= self.keep_m <= self.keep_n <= 62:
            raise ValueError("need 1 <= keep_m <= keep_n <= 62")
        if self.static_doppler_mps is not None and not self.static_doppler_mps >= 0:
            raise ValueError("static_doppler_mps must be >= 0 (None keeps every point)")
        if self.eps_m <= 0 or self.min_samples < 1:
            raise ValueError("eps_m must be > 0 and min_samples >= 1")
        if not self.split_sigma_m >= 0:
            raise ValueError("split_sigma_m must be >= 0")
        if self.refine_eps_m is not None and not 0 < self.refine_eps_m < self.eps_m:
            raise ValueError(
                f"refine_eps_m must be > 0 and < eps_m ({self.eps_m:g}), or None (off), "
                f"not {self.refine_eps_m:g}"
            )
        if not self.refine_std_m >= 0:
            raise ValueError("refine_std_m must be >= 0")


def measurement_cov(xy_m: np.ndarray, cfg: TrackerConfig) -> np.ndarray:
    """Covariance ``(n, 2, 2)`` of cluster centroids at ``xy_m`` ``(n, 2)`` (radar frame).

    ``R = J diag(sigma_r^2, sigma_az^2 / cos^2(az)) J^T + sigma_body^2 I`` (see
    :mod:`oracle_radar.models.radar` for ``J``).
    """
    xy = np.atleast_2d(xy_m)
    az = np.arctan2(xy[:, 0], xy[:, 1])
    cos_az = np.maximum(np.cos(az), 0.3)
    sigma_az = np.deg2rad(cfg.sigma_az_deg) / cos_az
    return polar_measurement_cov(xy, cfg.sigma_r_m, sigma_az) + cfg.sigma_body_m**2 * np.eye(2)


@dataclass
class TrackerStats:
    frames: int = 0
    dropped_frames: int = 0
    bad_points: int = 0  # points further than MAX_POINT_M in some coordinate (corrupt)
    clusters: int = 0
    tracks_started: int = 0
    tracks_confirmed: int = 0
    tracks_deleted: int = 0
    stacked_clouds: int = 0  # clouds that repeat most of the previous one: not refined


@dataclass
class RadarTracker:
    """Per-radar multi-person tracker (push API).

    Parameters
    ----------
    radar : the radar's name, copied into the output messages.
    config : a :class:`TrackerConfig`.
    """

    radar: str = "r1"
    config: TrackerConfig = field(default_factory=TrackerConfig)

    def __post_init__(self) -> None:
        self.x_ = np.zeros((0, 4))
        self.P_ = np.zeros((0, 4, 4))
        self.prev_keys_: set[bytes] = set()  # the previous cloud's points, for stacking
        self.ids_ = np.zeros(0, dtype=np.int64)
        self.hits_ = np.zeros(0, dtype=np.uint64)  # bit 0 = this frame
        self.age_ = np.zeros(0, dtype=np.int64)
        self.confirmed_ = np.zeros(0, dtype=bool)
        self.t_ = None
        self.next_id_ = 1
        self.stats_ = TrackerStats()

    # ------------------------------------------------------------------ helpers
    def _clusters(
        self, points: np.ndarray, seeds: np.ndarray | None = None, refine: bool = True
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Centroids, sizes and split flags of the frame's clusters; ``seeds``: the
        confirmed tracks' predicted positions, for :meth:`_split`. A flag is True for a
        piece of a cluster that :meth:`_split` divided."""
        cfg = self.config
        pts = np.asarray(points, dtype=float)
        empty = np.zeros((0, 2)), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=bool)
        if pts.size == 0:
            return empty
        keep = (np.abs(pts[:, :3]) <= MAX_POINT_M).all(axis=1)
        if not keep.all():
            self.stats_.bad_points += int((~keep).sum())
        if cfg.min_snr is not None and pts.shape[1] > 4:
            keep &= pts[:, 4] >= cfg.min_snr
        if cfg.static_doppler_mps is not None and pts.shape[1] > 3:
            keep &= np.abs(pts[:, 3]) > cfg.static_doppler_mps
        if cfg.max_height_m is not None and pts.shape[1] > 2:
            keep &= pts[:, 2] <= cfg.max_height_m
        pts = pts[keep]
        if len(pts) == 0:
            return empty
        feats = pts[:, :2]
        if cfg.doppler_weight_s > 0 and pts.shape[1] > 3:
            feats = np.column_stack([feats, cfg.doppler_weight_s * pts[:, 3]])
        labels = dbscan(feats, cfg.eps_m, cfg.min_samples)
        if refine and cfg.refine_eps_m is not None and labels.max() >= 0:
            labels = self._refine(pts[:, :2], feats, labels)
        ok = labels >= 0
        if not ok.any():
            return empty
        split = np.zeros(0, dtype=bool)
        if cfg.split_clusters and seeds is not None and len(seeds) > 1:
            labels, split = self._split(pts[:, :2], labels, seeds)
        lab = labels[ok]
        counts = np.bincount(lab)
        sums = np.zeros((len(counts), 2))
        np.add.at(sums, lab, pts[ok, :2])
        flags = np.zeros(len(counts), dtype=bool)  # labels past the last used one are empty
        n = min(len(split), len(counts))
        flags[:n] = split[:n]
        big = counts >= cfg.min_cluster_points
        return sums[big] / counts[big, None], counts[big], flags[big]

    def _refine(self, xy: np.ndarray, feats: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """Labels with every cluster wider than one person (std along its major axis above
        ``refine_std_m``) clustered again at ``refine_eps_m``, where that divides it into
        two or more clusters of ``min_cluster_points`` (new labels after the existing ones;
        points the finer clustering leaves out keep no cluster)."""
        cfg = self.config
        k = int(labels.max()) + 1
        ok = labels >= 0
        lab = labels[ok]
        n = np.bincount(lab, minlength=k)[:, None]  # DBSCAN's labels 0..k-1 are all used
        m = np.zeros((k, 2))
        np.add.at(m, lab, xy[ok])
        m /= n
        d = xy[ok] - m[lab]
        c = np.zeros((k, 3))  # xx, xy, yy
        np.add.at(c, lab, np.column_stack([d[:, 0] ** 2, d[:, 0] * d[:, 1], d[:, 1] ** 2]))
        c /= n
        half_tr, det = (c[:, 0] + c[:, 2]) / 2, c[:, 0] * c[:, 2] - c[:, 1] ** 2
        major = half_tr + np.sqrt(np.maximum(half_tr**2 - det, 0.0))
        out = labels.copy()
        nxt = k
        for j in np.flatnonzero(major > cfg.refine_std_m**2):
            idx = np.flatnonzero(labels == j)
            sub = dbscan(feats[idx], cfg.refine_eps_m, cfg.min_samples)
            counts = np.bincount(sub[sub >= 0])  # empty when all of it is noise
            if (counts >= cfg.min_cluster_points).sum() < 2:
                continue
            out[idx] = np.where(sub == 0, j, np.where(sub > 0, nxt + sub - 1, -1))
            nxt += len(counts) - 1
        return out

    def _split(
        self, xy: np.ndarray, labels: np.ndarray, seeds: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Labels with every cluster that holds two or more ``seeds`` (each within
        ``split_radius_m`` of one of its points, and ``split_min_separation_m`` apart)
        divided between them by nearest seed (new labels after the existing ones), and
        a flag per new label: True for the pieces of a divided cluster."""
        cfg = self.config
        d = np.linalg.norm(xy[:, None, :] - seeds[None, :, :], axis=-1)  # (points, seeds)
        d = np.where(labels[:, None] >= 0, d, np.inf)
        near = d.argmin(axis=0)
        inside = d[near, np.arange(len(seeds))] <= cfg.split_radius_m
        host = np.where(inside, labels[near], -1)  # the cluster each seed lies in
        hosts, n = np.unique(host[host >= 0], return_counts=True)
        out = labels.copy()
        nxt = int(labels.max()) + 1
        pieces: list[int] = []
        for c in hosts[n >= 2]:
            s = np.flatnonzero(host == c)
            sd = np.linalg.norm(seeds[s][:, None] - seeds[s][None, :], axis=-1)
            if sd[np.triu_indices(len(s), 1)].min() < cfg.split_min_separation_m:
                continue
            pts = np.flatnonzero(labels == c)
            owner = d[np.ix_(pts, s)].argmin(axis=1)
            new = range(nxt, nxt + len(s) - 1)  # labels of the pieces past the first
            out[pts] = np.where(owner == 0, c, nxt + owner - 1)
            pieces.extend([int(c), *new])
            nxt += len(new)
        split = np.zeros(nxt, dtype=bool)
        split[pieces] = True
        return out, split

    # ------------------------------------------------------------------ step
    def step(
        self, t_s: float, points: np.ndarray | None, *, frame: int | None = None, **extra
    ) -> RadarMessage:
        """Process one frame and return the message of confirmed tracks at ``t_s``.

        A frame whose timestamp is not after the previous one is dropped (counted in
        ``stats_.dropped_frames``) and the current tracks are returned unchanged.
        """
        cfg = self.config
        if self.t_ is not None and not t_s > self.t_:
            self.stats_.dropped_frames += 1
            return self._message(self.t_, frame, extra)
        dt = 0.0 if self.t_ is None else t_s - self.t_
        self.t_ = float(t_s)
        self.stats_.frames += 1

        # 3. predict
        if len(self.x_) and dt > 0:
            self.x_, self.P_ = kf_predict(
                self.x_, self.P_, cv_transition(dt), cv_process_noise(dt, cfg.q_accel)
            )
        # 2. measurements
        seeds = self.x_[self.confirmed_, :2] if self.confirmed_.sum() > 1 else None
        refine = cfg.refine_eps_m is not None
        if refine and points is not None and len(points):
            keys = point_keys(points)
            refine = repeated_share(self.prev_keys_, keys) <= STACKED_SHARE
            self.stats_.stacked_clouds += not refine
            self.prev_keys_ = keys
        z, _counts, split = self._clusters(
            points if points is not None else np.zeros((0, 5)), seeds, refine
        )
        self.stats_.clusters += len(z)
        R = measurement_cov(z, cfg) if len(z) else np.zeros((0, 2, 2))
        if split.any():
            R[split] += cfg.split_sigma_m**2 * np.eye(2)

        # 4. gate + assign: d_ij = y^T (H P_i H^T + R_j)^-1 y
        n_trk = len(self.x_)
        hit = np.zeros(n_trk, dtype=bool)
        used = np.zeros(len(z), dtype=bool)
        if n_trk and len(z):
            y = z[None, :, :] - self.x_[:, None, :2]
            S = self.P_[:, None, :2, :2] + R[None, :, :, :]
            d = np.einsum("mni,mni->mn", y, np.linalg.solve(S, y[..., None])[..., 0])
            rows, cols = assign(d, cfg.gate_chi2)
            if len(rows):
                res = kf_update(self.x_[rows], self.P_[rows], z[cols], R[cols], H_POSITION)
                self.x_[rows] = res.x
                self.P_[rows] = res.P
                hit[rows] = True
                used[cols] = True

        # history, age
        self.hits_ = push_hits(self.hits_, hit)
        self.age_ = self.age_ + 1

        # 6. new tentative tracks from unused clusters not inside a track
        new = np.flatnonzero(~used)
        if len(new) and n_trk:
            dist = np.linalg.norm(z[new, None, :] - self.x_[None, :, :2], axis=-1)
            new = new[dist.min(axis=1) >= cfg.init_exclusion_m]
        if len(new):
            # among themselves: keep clusters not within the exclusion of an earlier one
            keep: list[int] = []
            for j in new:
                if all(np.linalg.norm(z[j] - z[k]) >= cfg.init_exclusion_m for k in keep):
                    keep.append(int(j))
            new = np.array(keep, dtype=np.int64)
            m = len(new)
            x0 = np.zeros((m, 4))
            x0[:, :2] = z[new]
            P0 = np.zeros((m, 4, 4))
            P0[:, :2, :2] = R[new]
            P0[:, 2, 2] = P0[:, 3, 3] = cfg.init_speed_std_mps**2
            self.x_ = np.concatenate([self.x_, x0])
            self.P_ = np.concatenate([self.P_, P0])
            self.ids_ = np.concatenate([self.ids_, np.arange(self.next_id_, self.next_id_ + m)])
            self.next_id_ += m
            self.hits_ = np.concatenate([self.hits_, np.ones(m, dtype=np.uint64)])
            self.age_ = np.concatenate([self.age_, np.ones(m, dtype=np.int64)])
            self.confirmed_ = np.concatenate([self.confirmed_, np.zeros(m, dtype=bool)])
            self.stats_.tracks_started += m

        # 7. m/n confirmation and deletion
        newly, dead = mn_decide(
            self.hits_,
            self.age_,
            self.confirmed_,
            confirm_m=cfg.confirm_m,
            confirm_n=cfg.confirm_n,
            keep_m=cfg.keep_m,
            keep_n=cfg.keep_n,
        )
        self.stats_.tracks_confirmed += int(newly.sum())
        self.confirmed_ = self.confirmed_ | newly
        pos_var = np.maximum(self.P_[:, 0, 0], self.P_[:, 1, 1])
        dead |= pos_var > cfg.max_position_std_m**2
        # duplicates: the younger of two confirmed tracks closer than merge_distance_m
        conf = np.flatnonzero(self.confirmed_ & ~dead)
        if len(conf) > 1:
            p = self.x_[conf, :2]
            dd = np.linalg.norm(p[:, None] - p[None, :], axis=-1)
            ii, jj = np.nonzero(np.triu(dd < cfg.merge_distance_m, k=1))
            for a, b in zip(conf[ii], conf[jj], strict=True):
                dead[b if self.age_[a] >= self.age_[b] else a] = True
        if dead.any():
            self.stats_.tracks_deleted += int(dead.sum())
            keep_mask = ~dead
            self.x_, self.P_ = self.x_[keep_mask], self.P_[keep_mask]
            self.ids_, self.hits_ = self.ids_[keep_mask], self.hits_[keep_mask]
            self.age_, self.confirmed_ = self.age_[keep_mask], self.confirmed_[keep_mask]
        return self._message(self.t_, frame, extra)

    def _message(self, t_s: float, frame: int | None, extra: dict) -> RadarMessage:
        c = self.confirmed_
        return RadarMessage.with_tracks(
            self.radar, t_s, self.ids_[c], self.x_[c], self.P_[c], frame=frame, **extra
        )


def track_messages(
    messages: Iterable[RadarMessage],
    config: TrackerConfig | None = None,
    *,
    keep_points: bool = False,
    keep_static: bool = False,
    dropped_static: dict[str, float] | None = None,
) -> Iterator[RadarMessage]:
    """Run one :class:`RadarTracker` per radar over messages that carry points.

    Messages that already carry ``tracks`` pass through unchanged. Messages are processed in
    the order given (each radar's own frames must come in timestamp order; a frame out of
    order is dropped by that radar's tracker). With ``keep_points`` the output keeps the
    points beside the tracks.

    Static clutter: unless ``keep_static`` or ``config.static_doppler_mps`` is set, each
    radar's first ``STATIC_PROBE_CLOUDS`` clouds are looked at before any is tracked; when
    more than ``STATIC_AUTO_SHARE`` (:mod:`~oracle_radar.sensor.static`) of their points
    have exactly zero doppler (a radar without static-clutter removal reports walls and
    furniture every frame) that radar's zero-doppler bin is dropped
    (``static_doppler_mps = 0``), and its share is put in ``dropped_static``. Its first
    tracks come out that many frames late.
    """
    cfg = config or TrackerConfig()
    probe = not keep_static and cfg.static_doppler_mps is None
    trackers: dict[str, RadarTracker] = {}
    held: dict[str, list[RadarMessage]] = {}  # radar -> clouds not tracked yet (probe)

    def run(msg: RadarMessage) -> RadarMessage:
        out = trackers[msg.radar].step(msg.t, msg.points, frame=msg.frame)
        return out.replace(
            rx=msg.rx, points=msg.points if keep_points else None, extra=dict(msg.extra)
        )

    def start(radar: str) -> Iterator[RadarMessage]:
        clouds = held.pop(radar)
        pts = [m.points for m in clouds if len(m.points) and m.points.shape[1] >= 4]
        n = sum(len(p) for p in pts)
        share = sum(int(np.count_nonzero(p[:, 3] == 0)) for p in pts) / n if n else 0.0
        use = cfg
        if share > STATIC_AUTO_SHARE:
            use = replace(cfg, static_doppler_mps=0.0)
            if dropped_static is not None:
                dropped_static[radar] = share
        trackers[radar] = RadarTracker(radar, use)
        for m in clouds:
            yield run(m)

    for msg in messages:
        if msg.has_tracks or msg.points is None:
            yield msg
            continue
        if msg.radar not in trackers:
            if not probe:
                trackers[msg.radar] = RadarTracker(msg.radar, cfg)
            else:
                held.setdefault(msg.radar, []).append(msg)
                if len(held[msg.radar]) >= STATIC_PROBE_CLOUDS:
                    yield from start(msg.radar)
                continue
        yield run(msg)
    for radar in list(held):  # radars with fewer clouds than the probe
        yield from start(radar)
