"""A point-cloud model of a TI IWR1843-class radar looking at people in a room.

Per frame and person (all quantities in the radar's frame):

- **Field of view**: +-60 deg azimuth and +-15 deg elevation. The azimuth edge is soft (a
  few degrees), the range edge too: detection falls off around ``max_range_m`` (7 m) with a
  width of 0.4 m.
- **Extended bodies**: a person is a vertical cylinder (radius ``body_radius_m``, height
  0.1-1.75 m). Points come from the half facing the radar; their number is Poisson with a
  mean that falls with range (``(ref_range / r)^1.5``) and with the part of the body inside
  the elevation beam (little of it is seen at short range).
- **Fading and static-clutter removal**: each person's return fades slowly (log-normal,
  correlated over ``fading_time_s``), and a person who slows down loses points because the
  radar's static-clutter removal cancels zero-doppler returns (``static_floor`` of the
  points survive when standing still).
- **Noise**: range std ``sigma_r_m``, azimuth std ``sigma_az_deg / cos(azimuth)`` (the MIMO
  array resolution degrades off boresight) growing slowly with range; doppler is the radial
  speed plus limb micro-doppler.
- **Angular resolution**: people at nearly the same range (within ``merge_range_m``) and
  closer in azimuth than the array's resolution (``az_resolution_deg``, ~15 deg for the
  IWR1843's 8 virtual antennas) are not resolved: their points are pulled towards a common
  azimuth, so their clusters blur into one: fully (a single peak) while both differences
  are below ``merge_full`` times their limits, less and less from there to the limits (0:
  the pull falls linearly from coincident people to the limits).
- **Occlusion**: a point behind a nearer person (inside that person's angular shadow, widened
  by the shoulder width) is lost with probability ``occlusion_loss``.
- **Multipath**: mirror images of people in the room's walls produce weak ghost clusters,
  frame by frame (``ghost_probability`` per wall and frame); with a
  :class:`~oracle_radar.sim.multipath.MultipathModel`, also persistent ghosts that follow
  their person for seconds, at the same point of the floor for every radar.
- **Bounces between people** (``pair_ghost_strength``, 0: none): the path radar -> one
  person -> another -> radar of two people closer than ``pair_ghost_range_m`` returns from
  beyond both, at half the path's length and between their azimuths (a MIMO radar's angle
  estimate averages the departure and arrival directions), as long as they stay close.
- **Walls**: in an L-shaped room the inner corner hides people (and bounces) behind it.
- **Clutter**: a few random points per frame anywhere in the field of view, and static
  reflectors (furniture) that leak a point now and then despite static-clutter removal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import expit

from oracle_radar.sim.multipath import GhostEpisode, MultipathModel, mirror, specular_points
from oracle_radar.sim.scenario import RadarSite, Room


@dataclass(frozen=True)
class RadarModel:
    """Settings of the simulated radar (defaults: an IWR1843 people-tracking chirp)."""

    frame_rate_hz: float = 15.0
    fov_az_deg: float = 60.0
    fov_el_deg: float = 15.0
    az_edge_deg: float = 4.0
    max_range_m: float = 7.0
    range_edge_m: float = 0.4
    min_range_m: float = 0.3
    body_radius_m: float = 0.18
    body_bottom_m: float = 0.1
    body_top_m: float = 1.75
    shoulder_halfwidth_m: float = 0.35
    points_at_ref: float = 16.0
    ref_range_m: float = 2.5
    range_exponent: float = 1.5
    sigma_r_m: float = 0.04
    sigma_az_deg: float = 2.5
    sigma_az_per_m_deg: float = 0.15
    micro_doppler_mps: float = 0.3
    occlusion_loss: float = 0.95
    ghost_strength: float = 0.3
    ghost_probability: float = 0.5
    pair_ghost_strength: float = 0.0
    pair_ghost_range_m: float = 1.5
    clutter_rate: float = 1.5
    n_static_reflectors: int = 3
    static_probability: float = 0.25
    frame_miss_probability: float = 0.01
    az_resolution_deg: float = 18.0
    merge_range_m: float = 0.8
    merge_full: float = 0.0
    fading_db: float = 3.0
    fading_time_s: float = 1.0
    static_floor: float = 0.3
    static_speed_mps: float = 0.4
    limb_fraction: float = 0.25
    limb_reach_m: float = 0.45


@dataclass
class RadarSimulator:
    """Makes the point clouds of one radar site; random draws only through ``rng``."""

    site: RadarSite
    room: Room
    model: RadarModel
    rng: np.random.Generator
    multipath: MultipathModel | None = None
    episodes: tuple[GhostEpisode, ...] = ()  # this radar's persistent ghosts

    def __post_init__(self) -> None:
        m = self.model
        # static reflectors: fixed points in the field of view (furniture, radiators)
        r = self.rng.uniform(1.0, m.max_range_m - 0.5, m.n_static_reflectors)
        a = np.deg2rad(self.rng.uniform(-m.fov_az_deg, m.fov_az_deg, m.n_static_reflectors))
        self.static_ = np.column_stack([r * np.sin(a), r * np.cos(a)])
        inv = self.site.pose.inverse()
        walls = [(inv.apply_points(a_), inv.apply_points(b_)) for a_, b_ in self.room.walls()]
        self.walls_local_ = walls
        self.fade_db_ = np.zeros(0)

    def _fading(self, n: int) -> np.ndarray:
        """Linear gains of ``n`` people's slow fading (AR(1) in dB), advanced by a frame."""
        m = self.model
        if len(self.fade_db_) != n:
            self.fade_db_ = self.rng.normal(0, m.fading_db, n)
        a = np.exp(-1.0 / (m.frame_rate_hz * m.fading_time_s))
        self.fade_db_ = a * self.fade_db_ + np.sqrt(1 - a * a) * self.rng.normal(0, m.fading_db, n)
        return 10 ** (self.fade_db_ / 10)

    def _expected_points(self, r: np.ndarray) -> np.ndarray:
        m = self.model
        h = self.site.height_m
        span = np.tan(np.deg2rad(m.fov_el_deg)) * r
        lo = np.maximum(m.body_bottom_m, h - span)
        hi = np.minimum(m.body_top_m, h + span)
        frac = np.clip(hi - lo, 0, None) / (m.body_top_m - m.body_bottom_m)
        fall = (m.ref_range_m / np.maximum(r, m.ref_range_m * 0.6)) ** m.range_exponent
        edge = expit(-(r - m.max_range_m) / (m.range_edge_m / 4))  # soft range edge
        return m.points_at_ref * frac * fall * edge

    def _az_gain(self, az: np.ndarray) -> np.ndarray:
        m = self.model
        return expit(-(np.abs(np.rad2deg(az)) - m.fov_az_deg) / (m.az_edge_deg / 4))

    def _body_points(self, c: np.ndarray, v: np.ndarray, lam: float) -> np.ndarray:
        """Points on the radar-facing half of a body at ``c`` moving with ``v``."""
        m = self.model
        rng = self.rng
        n = rng.poisson(lam)
        if n == 0:
            return np.zeros((0, 5))
        to_radar = -c / max(np.linalg.norm(c), 1e-6)
        base = np.arctan2(to_radar[1], to_radar[0])
        phi = base + rng.uniform(-np.pi / 2, np.pi / 2, n)
        rad = m.body_radius_m * np.sqrt(rng.uniform(0.15, 1.0, n))
        limb = rng.random(n) < m.limb_fraction  # arms and legs reach farther out
        rad[limb] = rng.uniform(m.body_radius_m, m.limb_reach_m, int(limb.sum()))
        phi[limb] = base + rng.uniform(-np.pi, np.pi, int(limb.sum()))
        xy = c + rad[:, None] * np.column_stack([np.cos(phi), np.sin(phi)])
        h = self.site.height_m
        r = np.linalg.norm(xy, axis=1)
        span = np.tan(np.deg2rad(m.fov_el_deg)) * r
        z = rng.uniform(np.maximum(m.body_bottom_m, h - span), np.minimum(m.body_top_m, h + span))
        radial = xy / np.maximum(r, 1e-6)[:, None]
        dop = radial @ v + rng.normal(0, m.micro_doppler_mps, n)
        snr = 10 + 20 * np.log10(m.ref_range_m / np.maximum(r, 0.3)) + rng.normal(8, 3, n)
        return np.column_stack([xy, z, dop, snr])

    def _noisy(self, pts: np.ndarray) -> np.ndarray:
        """Add polar measurement noise to points (n, 5)."""
        if len(pts) == 0:
            return pts
        m = self.model
        rng = self.rng
        r = np.linalg.norm(pts[:, :2], axis=1)
        az = np.arctan2(pts[:, 0], pts[:, 1])
        s_az = np.deg2rad(m.sigma_az_deg + m.sigma_az_per_m_deg * r) / np.maximum(np.cos(az), 0.3)
        r2 = r + rng.normal(0, m.sigma_r_m, len(r))
        az2 = az + rng.normal(0, 1, len(r)) * s_az
        out = pts.copy()
        out[:, 0] = r2 * np.sin(az2)
        out[:, 1] = r2 * np.cos(az2)
        return out

    def _unresolved(
        self, body: np.ndarray, own: np.ndarray, r: np.ndarray, az: np.ndarray, lam: np.ndarray
    ) -> np.ndarray:
        """Pull the azimuths of unresolved people's points towards their common peak."""
        m = self.model
        res = np.deg2rad(m.az_resolution_deg)
        dr = np.abs(r[:, None] - r[None, :])
        da = np.abs((az[:, None] - az[None, :] + np.pi) % (2 * np.pi) - np.pi)
        # overlap weight: 1 when coincident, 0 at the resolution / range limit
        # (1 below merge_full times the limits: a single peak, as for coincident people)
        f = 1.0 - m.merge_full
        w = np.clip((1 - da / res) / f, 0, 1) * np.clip((1 - dr / m.merge_range_m) / f, 0, 1)
        np.fill_diagonal(w, 0.0)
        if not w.any():
            return body
        out = body.copy()
        pr = np.linalg.norm(body[:, :2], axis=1)
        paz = np.arctan2(body[:, 0], body[:, 1])
        for i in np.flatnonzero(w.any(axis=1)):
            sel = own == i
            j = int(np.argmax(w[i]))
            # the merged peak lies between the two, weighted by their strengths
            peak = (lam[i] * az[i] + lam[j] * az[j]) / max(lam[i] + lam[j], 1e-9)
            paz[sel] = paz[sel] + w[i, j] * (peak - az[i])
        out[:, 0] = pr * np.sin(paz)
        out[:, 1] = pr * np.cos(paz)
        return out

    def _bounces(self, xy: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Whether this radar's signal can bounce off the wall ``a``-``b`` (world) to people
        at ``xy`` (n, 2) and back: the specular point lies on the wall itself, and in an
        L-shaped room the inner corner blocks neither leg of the path. (In a rectangle every
        bounce to a person inside happens.)"""
        s = self.site.pose.t
        q, ok = specular_points(s, mirror(xy, a, b), a, b)
        if self.room.cut is not None:
            for i in np.flatnonzero(ok):
                ok[i] = not (self.room.blocked(s, q[i : i + 1])[0]
                             or self.room.blocked(xy[i], q[i : i + 1])[0])  # fmt: skip
        return ok

    def _persistent_ghosts(
        self, t_s: float, xy: np.ndarray, v: np.ndarray, gain: np.ndarray
    ) -> list[np.ndarray]:
        """Points of the persistent ghosts active at true time ``t_s``: people at world
        positions ``xy`` (n, 2) moving with ``v``, their return's ``gain`` (n,)."""
        mp = self.multipath
        if mp is None:
            return []
        active = [e for e in self.episodes if e.t0_s <= t_s < e.t1_s]
        if not active:
            return []
        m = self.model
        pose = self.site.pose
        inv = pose.inverse()
        walls = self.room.walls()
        out = []
        for e in active:
            a, b = walls[e.wall]
            if not self._bounces(xy[e.person : e.person + 1], a, b)[0]:
                continue
            g = mirror(xy[e.person : e.person + 1], a, b)
            d = (b - a) / np.linalg.norm(b - a)
            gv = 2 * (v[e.person] @ d) * d - v[e.person]
            g_loc = inv.apply_points(g)[0]
            gr = float(np.linalg.norm(g_loc))
            lam = (
                mp.strength
                * gain[e.person]
                * float(self._expected_points(np.array([gr]))[0])
                * float(self._az_gain(np.array([np.arctan2(g_loc[0], g_loc[1])]))[0])
                * (gr > m.min_range_m)
            )
            if lam > 0.05:
                p = self._body_points(g_loc, gv @ inv.R.T, lam)
                p[:, 4] -= mp.snr_loss_db
                out.append(p)
        return out

    def _pair_ghosts(self, c: np.ndarray, v: np.ndarray, r: np.ndarray, gain: np.ndarray):
        """Points of the bounces between people (radar frame: positions ``c``, velocities
        ``v``, ranges ``r``, return gains ``gain``) closer than ``pair_ghost_range_m``."""
        m = self.model
        out = []
        for i in range(len(c)):
            for j in range(i + 1, len(c)):
                d = float(np.linalg.norm(c[i] - c[j]))
                if d >= m.pair_ghost_range_m or min(gain[i], gain[j]) <= 0:
                    continue
                R = (r[i] + d + r[j]) / 2
                u = c[i] / max(r[i], 1e-6) + c[j] / max(r[j], 1e-6)
                g = R * u / max(float(np.linalg.norm(u)), 1e-6)
                lam = (
                    m.pair_ghost_strength
                    * np.sqrt(gain[i] * gain[j])
                    * float(self._expected_points(np.array([R]))[0])
                    * float(self._az_gain(np.array([np.arctan2(g[0], g[1])]))[0])
                )
                if lam > 0.05:
                    p = self._body_points(g, (v[i] + v[j]) / 2, lam)
                    p[:, 4] -= 6.0
                    out.append(p)
        return out

    def frame(
        self, people_xy_world: np.ndarray, people_v_world: np.ndarray, t_s: float | None = None
    ) -> np.ndarray:
        """The point cloud ``(k, 5)`` ``[x, y, z, doppler, snr]`` of one frame, radar frame;
        ``t_s``: the frame's true time (for the persistent ghosts)."""
        m = self.model
        rng = self.rng
        if rng.random() < m.frame_miss_probability:
            return np.zeros((0, 5))
        inv = self.site.pose.inverse()
        c = inv.apply_points(people_xy_world) if len(people_xy_world) else np.zeros((0, 2))
        v = (people_v_world @ inv.R.T) if len(people_v_world) else np.zeros((0, 2))
        r = np.linalg.norm(c, axis=1)
        az = np.arctan2(c[:, 0], c[:, 1]) if len(c) else np.zeros(0)
        lam = self._expected_points(r) * self._az_gain(az) * (r > m.min_range_m)
        speed = np.linalg.norm(v, axis=1) if len(v) else np.zeros(0)
        moving = m.static_floor + (1 - m.static_floor) * np.minimum(1.0, speed / m.static_speed_mps)
        gain = moving * self._fading(len(c))
        lam = lam * gain
        if self.room.cut is not None and len(c):  # hidden behind the inner corner
            lam = lam * ~self.room.blocked(self.site.pose.t, people_xy_world)
        chunks = []
        owner = []
        for i in range(len(c)):
            if lam[i] > 0.05:
                chunks.append(self._body_points(c[i], v[i], lam[i]))
                owner.append(np.full(len(chunks[-1]), i))
        body = np.vstack(chunks) if chunks else np.zeros((0, 5))
        own = np.concatenate(owner) if owner else np.zeros(0, dtype=int)
        if len(body) and len(c) > 1:
            body = self._unresolved(body, own, r, az, lam)
        if t_s is not None and self.episodes:
            body = np.vstack(
                [body, *self._persistent_ghosts(t_s, people_xy_world, people_v_world, gain)]
            )
        if m.pair_ghost_strength > 0 and len(c) > 1:
            seen = gain * (lam > 0.05)
            body = np.vstack([body, *self._pair_ghosts(c, v, r, seen)])
        # occlusion: drop points in the shadow of a nearer person
        if len(body) and len(c) > 1:
            pr = np.linalg.norm(body[:, :2], axis=1)
            paz = np.arctan2(body[:, 0], body[:, 1])
            half = np.arctan2(m.shoulder_halfwidth_m, np.maximum(r, 0.1))
            behind = pr[:, None] > r[None, :] + 0.25
            dang = np.abs((paz[:, None] - az[None, :] + np.pi) % (2 * np.pi) - np.pi)
            shadow = (behind & (dang < half[None, :])).any(axis=1)
            lost = shadow & (rng.random(len(body)) < m.occlusion_loss)
            body = body[~lost]
        # multipath ghosts: mirror images of people in the walls
        ghosts = []
        for (a, b), (aw, bw) in zip(self.walls_local_, self.room.walls(), strict=True):
            if rng.random() >= m.ghost_probability or len(c) == 0:
                continue
            g = mirror(c, a, b)
            gr = np.linalg.norm(g, axis=1)
            gaz = np.arctan2(g[:, 0], g[:, 1])
            glam = (
                m.ghost_strength
                * self._expected_points(gr)
                * self._az_gain(gaz)
                * (gr > m.min_range_m)
                * self._bounces(people_xy_world, aw, bw)
            )
            d = (b - a) / np.linalg.norm(b - a)
            gv = 2 * (v @ d)[:, None] * d - v  # velocity mirrored with the image
            for i in range(len(g)):
                if glam[i] > 0.05:
                    p = self._body_points(g[i], gv[i], glam[i])
                    p[:, 4] -= 6.0
                    ghosts.append(p)
        # clutter: random points in the field of view + leaking static reflectors
        n_cl = rng.poisson(m.clutter_rate)
        cr = rng.uniform(0.5, m.max_range_m, n_cl)
        ca = np.deg2rad(rng.uniform(-m.fov_az_deg, m.fov_az_deg, n_cl))
        clutter = np.column_stack(
            [
                cr * np.sin(ca),
                cr * np.cos(ca),
                rng.uniform(0, 2, n_cl),
                rng.normal(0, 0.2, n_cl),
                rng.normal(6, 2, n_cl),
            ]
        )
        st = self.static_[rng.random(len(self.static_)) < m.static_probability]
        static = np.column_stack(
            [st, np.full(len(st), 0.8), rng.normal(0, 0.05, len(st)), rng.normal(10, 2, len(st))]
        )
        pts = np.vstack([body, *ghosts, clutter, static])
        pts = self._noisy(pts)
        keep = (np.abs(np.arctan2(pts[:, 0], pts[:, 1])) <= np.deg2rad(m.fov_az_deg + 5)) & (
            np.linalg.norm(pts[:, :2], axis=1) <= m.max_range_m + 1.0
        )
        return pts[keep]
