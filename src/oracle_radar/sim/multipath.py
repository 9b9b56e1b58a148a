"""Persistent multipath ghosts: a person's mirror image in a wall that follows them for
seconds.

A radar's signal that bounces off a wall on its way to a person and back (radar -> wall ->
person -> wall -> radar) returns from the person's mirror image across that wall. The image
is a point of the floor, the same for every radar (it does not depend on where the radar
stands), it moves with its person (velocity mirrored), and it lasts as long as the geometry
and the person's posture keep the bounce strong: seconds, not a frame. A radar sees it when
the bounce's specular point lies on the wall (not on its extension), nothing blocks the two
legs of the path, and the image is inside the radar's field of view; its return is weaker
than the person's.

Episodes are drawn once per sequence for every person and wall (:func:`draw_episodes`), from
the people's motion: while a person is within ``near_wall_m`` of a wall, episodes start at
``episode_rate_hz`` and last ``min_episode_s``-``max_episode_s``; each radar takes part in an
episode with ``see_probability`` (so two radars often see one ghost at once). The simulated
radar (:class:`oracle_radar.sim.radar.RadarSimulator`) turns an episode into points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MultipathModel:
    """Settings of the persistent ghosts (see the module text).

    episode_rate_hz (0.12): rate at which a person near a wall starts a ghost episode in it.
    near_wall_m (2.5): only a person this close to a wall makes a strong bounce off it.
    min_episode_s, max_episode_s (1.0, 4.0): an episode's length, uniform between the two.
    strength (0.6): a ghost's points relative to a person's at the ghost's range.
    see_probability (0.6): the chance that a radar takes part in an episode.
    snr_loss_db (6.0): how much weaker a ghost's points are than a person's.
    """

    episode_rate_hz: float = 0.12
    near_wall_m: float = 2.5
    min_episode_s: float = 1.0
    max_episode_s: float = 4.0
    strength: float = 0.6
    see_probability: float = 0.6
    snr_loss_db: float = 6.0

    def __post_init__(self) -> None:
        if not 0 < self.min_episode_s <= self.max_episode_s:
            raise ValueError("need 0 < min_episode_s <= max_episode_s")
        if not (self.episode_rate_hz >= 0 and 0 <= self.see_probability <= 1):
            raise ValueError("need episode_rate_hz >= 0 and 0 <= see_probability <= 1")


@dataclass(frozen=True)
class GhostEpisode:
    """Person ``person``'s image in wall ``wall`` (index into ``Room.walls()``) from
    ``t0_s`` to ``t1_s`` (true time), seen by the radars named in ``radars``."""

    person: int
    wall: int
    t0_s: float
    t1_s: float
    radars: frozenset[str]


def mirror(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Points ``p`` (n, 2) mirrored across the line through ``a`` and ``b``."""
    d = (b - a) / np.linalg.norm(b - a)
    q = p - a
    return a + 2 * (q @ d)[:, None] * d - q


def wall_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances of points ``p`` (n, 2) to the segment ``a``-``b``."""
    ab = b - a
    u = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + u[:, None] * ab), axis=1)


def specular_points(s: np.ndarray, g: np.ndarray, a: np.ndarray, b: np.ndarray):
    """Where the sight lines from ``s`` (2,) to images ``g`` (n, 2) meet the wall line
    ``a``-``b``: the bounce points ``(n, 2)``, and whether each lies on the segment itself
    (a bounce off the line's extension beyond the wall's ends does not happen)."""
    ab = b - a
    sg = g - s
    den = sg[:, 0] * ab[1] - sg[:, 1] * ab[0]
    ok = np.abs(den) > 1e-12
    den = np.where(ok, den, 1.0)
    # s + v (g - s) = a + u (b - a), solved for v and u by Cramer's rule
    w = a - s
    v = (w[0] * ab[1] - w[1] * ab[0]) / den
    u = (w[0] * sg[:, 1] - w[1] * sg[:, 0]) / den
    q = s + v[:, None] * sg
    return q, ok & (u >= 0) & (u <= 1) & (v > 0) & (v < 1)


def draw_episodes(
    model: MultipathModel,
    t_s: np.ndarray,
    xy_m: np.ndarray,
    walls: list[tuple[np.ndarray, np.ndarray]],
    radars: list[str],
    rng: np.random.Generator,
) -> list[GhostEpisode]:
    """The ghost episodes of a sequence: people's positions ``xy_m`` (n, k, 2) at times
    ``t_s`` (k,), the room's ``walls``, the radars' names; draws only through ``rng``."""
    out: list[GhostEpisode] = []
    if model.episode_rate_hz <= 0 or len(t_s) < 2:
        return out
    dt = float(t_s[1] - t_s[0])
    for i in range(xy_m.shape[0]):
        for w, (a, b) in enumerate(walls):
            near = wall_distance(xy_m[i], a, b) <= model.near_wall_m
            start = near & (rng.random(len(t_s)) < model.episode_rate_hz * dt)
            busy_until = -np.inf
            for k in np.flatnonzero(start):
                t0 = float(t_s[k])
                if t0 < busy_until:
                    continue
                t1 = t0 + float(rng.uniform(model.min_episode_s, model.max_episode_s))
                see = rng.random(len(radars)) < model.see_probability
                seen_by = frozenset(r for r, y in zip(radars, see, strict=True) if y)
                out.append(GhostEpisode(i, w, t0, t1, seen_by))
                busy_until = t1
    return out
