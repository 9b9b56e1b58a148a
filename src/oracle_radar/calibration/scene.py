"""What tells two radars' true relative pose from a look-alike, beyond the fit of the
trajectories it pairs: :class:`SceneMatch` counts the track samples a candidate transform
puts next to the other radar's (no trajectory association), finds people walking in file
along a radar's line of sight (a pose shifted by one person's spacing pairs them as well),
and refuses poses that put one radar on the other or its tracks behind a radar that looks
forward. :mod:`~oracle_radar.calibration.pairwise` uses it to pick among runner-ups and to
refuse ambiguous edges."""

from __future__ import annotations

import itertools
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from oracle_radar.calibration.trajectories import Trajectory
from oracle_radar.models.pose import wrap_angle


class Lookalike(NamedTuple):
    """:meth:`SceneMatch.lookalike`: the best shift's share of the pose's same-time pairs,
    the shift (m), and the share a file seen whole explains."""

    ratio: float
    shift: np.ndarray
    explained: float


class Contradiction(NamedTuple):
    """:meth:`SceneMatch.contradicted`: the share of the samples that a radar should have
    seen and did not, and how many it should have seen."""

    share: float
    expected: int


class SceneMatch:
    """How many of two radars' track samples agree under a candidate transform, without
    any trajectory association (scan matching on tracks).

    Under ``x_a = R x_b + t`` a sample of ``b`` is *matched* when ``a`` has a sample within
    ``gate_m`` (per axis) and 1.5 slots of it; ``a``'s samples are mapped into ``b`` the same
    way. A shift by one person along people walking in file matches the middle of the file
    as well as the true pose does, but not its head and tail.

    ``trajs``: radar -> its trajectories; per-radar search trees are built once, on demand.
    """

    def __init__(
        self, trajs: dict[str, list[Trajectory]], slot_s: float, gate_m: float = 0.5
    ) -> None:
        self.trajs = trajs
        self.scale = np.array([1.0 / gate_m, 1.0 / gate_m, 1.0 / (1.5 * slot_s)])
        self.slot_s = slot_s
        self._cache: dict[str, tuple] = {}
        self._followers: dict[str, set[str]] = {}
        self._views: dict[str, tuple[float, float, float]] = {}
        self._times: dict[str, cKDTree] = {}

    def _radar(self, name: str) -> tuple[np.ndarray, cKDTree | None]:
        if name not in self._cache:
            trs = self.trajs.get(name, [])
            txy = (
                np.column_stack(
                    [np.vstack([tr.xy_m for tr in trs]), np.concatenate([tr.t_s for tr in trs])]
                )
                if trs
                else np.zeros((0, 3))
            )
            self._cache[name] = (txy, cKDTree(txy * self.scale) if len(txy) else None)
        return self._cache[name]

    def _one_way(self, into: str, frm: str, R: np.ndarray, t: np.ndarray) -> int:
        _, tree = self._radar(into)
        txy, _ = self._radar(frm)
        if tree is None or len(txy) == 0:
            return 0
        q = np.column_stack([txy[:, :2] @ R.T + t, txy[:, 2]]) * self.scale
        d, _ = tree.query(q, p=np.inf, distance_upper_bound=1.0)
        return int(np.isfinite(d).sum())

    def matched(self, a: str, b: str, R: np.ndarray, t: np.ndarray) -> int:
        """Samples of either radar matched by the other, under ``x_a = R x_b + t``."""
        return self._one_way(a, b, R, t) + self._one_way(b, a, R.T, -R.T @ t)

    def lookalike(self, a: str, b: str, R: np.ndarray, t: np.ndarray) -> Lookalike:
        """The strongest look-alike of the transform ``x_a = R x_b + t``: the shift ``d`` (in
        ``a``'s frame, at least :data:`LOOKALIKE_MIN_SHIFT_M` on one axis) such that ``x_a =
        R x_b + t + d`` pairs the most same-time samples of the two radars within
        :data:`LOOKALIKE_GATE_M` per axis, and that count over the count the transform
        itself pairs (0 when it pairs none, or nothing else does). People walking in file
        or abreast make such shifts (one person's spacing) nearly as good as the pose: each
        person of radar ``b`` lands on a neighbour of radar ``a``. One person walking alone,
        or people walking freely, leave every shift far behind the pose.

        ``explained``: the ratio a file or a row seen whole by both radars gives at its true
        pose, ``1 - moments / pairs`` (a shift by one person pairs all but one of the
        people the pose pairs at each moment); a ratio beyond it means the shift pairs
        people the pose leaves unpaired: the radars see different parts of the file."""
        ta, _ = self._radar(a)
        tb, _ = self._radar(b)
        none = Lookalike(0.0, np.zeros(2), 0.0)
        if not (len(ta) and len(tb)):
            return none
        pairs = self._time_tree(a).sparse_distance_matrix(
            self._time_tree(b), 0.75 * self.slot_s, p=np.inf, output_type="ndarray"
        )
        if not len(pairs):
            return none
        i, j = pairs["i"], pairs["j"]
        d = ta[i, :2] - (tb[j, :2] @ R.T + t)
        g = LOOKALIKE_GATE_M
        near = np.abs(d).max(axis=1) <= g
        at0 = int(near.sum())
        far = d[np.abs(d).max(axis=1) >= LOOKALIKE_MIN_SHIFT_M]
        if not at0 or not len(far):
            return none
        counts = cKDTree(d).query_ball_point(far, g, p=np.inf, return_length=True)
        k = int(np.argmax(counts))
        moments = len(np.unique(np.round(ta[i[near], 2] / self.slot_s)))
        return Lookalike(float(counts[k] / at0), far[k], 1.0 - moments / at0)

    def _time_tree(self, name: str) -> cKDTree:
        """A search tree on radar ``name``'s sample times (its samples must exist)."""
        if name not in self._times:
            self._times[name] = cKDTree(self._radar(name)[0][:, 2:3])
        return self._times[name]

    def _view(self, name: str) -> tuple[float, float, float]:
        """Where radar ``name`` sees people, from its own samples: the azimuths (deg, from
        its boresight +y towards +x) and the range (m) that hold all but
        :data:`VIEW_PERCENTILE` % of them on either side, narrowed by
        :data:`VIEW_MARGIN_DEG` and :data:`VIEW_MARGIN_M`."""
        if name not in self._views:
            own, _ = self._radar(name)
            if len(own) < 20:
                self._views[name] = (0.0, 0.0, 0.0)
            else:
                az = np.degrees(np.arctan2(own[:, 0], own[:, 1]))
                lo, hi = np.percentile(az, [VIEW_PERCENTILE, 100 - VIEW_PERCENTILE])
                rng = np.percentile(np.hypot(own[:, 0], own[:, 1]), 100 - VIEW_PERCENTILE)
                self._views[name] = (
                    float(lo + VIEW_MARGIN_DEG),
                    float(hi - VIEW_MARGIN_DEG),
                    float(rng - VIEW_MARGIN_M),
                )
        return self._views[name]

    def _unseen(self, into: str, frm: str, R: np.ndarray, t: np.ndarray) -> tuple[int, int]:
        """``frm``'s samples that, mapped into ``into``'s frame, ``into`` should have seen
        (inside its view, :meth:`_view`, and not in the shadow of one of its own samples
        nearer to it at that time) and that no sample of ``into`` matches; and how many it
        should have seen."""
        own, tree = self._radar(into)
        other, _ = self._radar(frm)
        lo, hi, far = self._view(into)
        if tree is None or not len(other) or hi <= lo or far <= 0:
            return 0, 0
        m = np.column_stack([other[:, :2] @ R.T + t, other[:, 2]])
        az = np.degrees(np.arctan2(m[:, 0], m[:, 1]))
        r = np.hypot(m[:, 0], m[:, 1])
        inside = (m[:, 1] > 0) & (az > lo) & (az < hi) & (r > VIEW_MIN_RANGE_M) & (r < far)
        d, _ = tree.query(m[inside] * self.scale, p=np.inf, distance_upper_bound=1.0)
        miss = m[inside][~np.isfinite(d)]
        if not len(miss):
            return 0, int(inside.sum())
        # in the shadow: a sample of ``into`` at the same time, nearer to it, that covers
        # the direction of the missed sample with a body's width
        pairs = cKDTree(miss[:, 2:3]).sparse_distance_matrix(
            self._time_tree(into), 0.75 * self.slot_s, p=np.inf, output_type="ndarray"
        )
        i, j = pairs["i"], pairs["j"]
        r_miss = np.hypot(miss[i, 0], miss[i, 1])
        r_own = np.hypot(own[j, 0], own[j, 1])
        da = np.abs(
            wrap_angle(np.arctan2(miss[i, 0], miss[i, 1]) - np.arctan2(own[j, 0], own[j, 1]))
        )
        covers = (r_own < r_miss - SHADOW_DEPTH_M) & (da < np.arctan2(SHADOW_HALF_WIDTH_M, r_own))
        shadowed = int((np.bincount(i[covers], minlength=len(miss)) > 0).sum())
        return len(miss) - shadowed, int(inside.sum()) - shadowed

    def contradicted(self, a: str, b: str, R: np.ndarray, t: np.ndarray) -> Contradiction:
        """Negative information on ``x_a = R x_b + t``: of the samples of either radar that
        the transform puts where the other radar looks (its own samples show where that
        is), in no shadow of a person nearer to it, the share that radar did not see
        (no sample of its own within the gate and 1.5 slots). At the true pose that is
        what a tracker misses; a pose shifted by one person along a file leaves the file's
        head, its tail and the turns of its walk where the other radar sees nobody."""
        c1, n1 = self._unseen(a, b, R, t)
        c2, n2 = self._unseen(b, a, R.T, -R.T @ t)
        n = n1 + n2
        return Contradiction((c1 + c2) / n if n else 0.0, n)

    def followers(self, radar: str) -> set[str]:
        """Labels of ``radar``'s trajectories that another of its trajectories follows
        along the same path :data:`FOLLOW_LAG_S` later, along the radar's line of sight
        (people walking in file towards or away from it): the scene repeats itself shifted
        along the path, and each such radar sees mostly the person of the file nearest to
        it, so two radars that look along the file may see different people of it, and a
        pose shifted by a person's spacing pairs them perfectly."""
        if radar not in self._followers:
            self._followers[radar] = _followers(self.trajs.get(radar, []), self.slot_s)
        return self._followers[radar]

    def too_close(self, R: np.ndarray, t: np.ndarray) -> str:
        """Why radar ``b`` cannot stand at ``x_a = R x_b + t`` because it would stand at
        radar ``a``'s place (:data:`MIN_SEPARATION_M`), "" otherwise."""
        if float(np.hypot(*t)) < MIN_SEPARATION_M:
            return (
                f"it would stand within {MIN_SEPARATION_M:g} m of the other radar: two radars "
                "at one place see the same scene, whatever pose the walk suggests"
            )
        return ""

    def behind_reason(self, a: str, b: str, R: np.ndarray, t: np.ndarray) -> str:
        """Whether, under ``x_a = R x_b + t``, more than :data:`MAX_BEHIND_SHARE` of one
        radar's track samples would lie more than :data:`BEHIND_MARGIN_M` behind the other,
        where nobody stands for a radar mounted on a wall or in a corner, and are no mirror
        images (across that radar's wall, the line through it across its boresight) of
        samples in front of it at the same time: a person's image in the wall a radar hangs
        on lies behind that radar, and other radars see it. Only a radar that looks forward
        (next to none of its own samples lies behind it) is held to this: one on the
        ceiling sees all round. Returns why ("" when neither does)."""
        for into, frm, R_, t_ in ((a, b, R, t), (b, a, R.T, -R.T @ t)):
            own, _ = self._radar(into)
            if not len(own) or (own[:, 1] < -BEHIND_MARGIN_M).mean() > MAX_BEHIND_SHARE:
                continue  # a radar that sees behind itself (one on the ceiling, say)
            share = self._behind(into, frm, R_, t_)
            if share > MAX_BEHIND_SHARE:
                return f"{100 * share:.0f} % of {frm}'s tracks would lie behind {into}"
        return ""

    def _behind(self, into: str, frm: str, R: np.ndarray, t: np.ndarray) -> float:
        """The share of ``frm``'s samples that, mapped into ``into``'s frame, lie behind it
        and are no mirror image of a sample of either radar in front of it."""
        own, _ = self._radar(into)
        other, _ = self._radar(frm)
        if not (len(own) and len(other)):
            return 0.0
        moved = np.column_stack([other[:, :2] @ R.T + t, other[:, 2]])
        back = moved[moved[:, 1] < -BEHIND_MARGIN_M]
        if not len(back):
            return 0.0
        both = np.vstack([own, moved]) * self.scale
        d, _ = cKDTree(both).query(
            back * np.array([1.0, -1.0, 1.0]) * self.scale, p=np.inf, distance_upper_bound=1.0
        )
        return float((~np.isfinite(d)).sum() / len(other))


#: :meth:`SceneMatch.lookalike`: same-time samples within this (m, per axis) pair, and
#: look-alike shifts are at least this long (m, per axis): twice the gate, so that a shift's
#: samples are never the pose's own (people abreast walk 0.7 m apart, in file 1.1 m).
LOOKALIKE_GATE_M = 0.3
LOOKALIKE_MIN_SHIFT_M = 0.6

#: :meth:`SceneMatch.contradicted`: a radar's view holds its own samples but this percentage
#: on either side, in azimuth and in range, narrowed by these margins (deg, m); samples
#: nearer than VIEW_MIN_RANGE_M are not expected. A sample of the radar at the same time
#: shadows a direction within SHADOW_HALF_WIDTH_M of it (m, a body and a half) from
#: SHADOW_DEPTH_M behind it on.
VIEW_PERCENTILE = 3.0
VIEW_MARGIN_DEG = 3.0
VIEW_MARGIN_M = 0.3
VIEW_MIN_RANGE_M = 0.5
SHADOW_HALF_WIDTH_M = 0.45
SHADOW_DEPTH_M = 0.2

#: A trajectory that repeats another's path this long later (s), over at least
#: FOLLOW_OVERLAP_S within FOLLOW_RMS_M while moving FOLLOW_SPAN_M or more, follows it.
FOLLOW_LAG_S = (0.4, 3.0)
FOLLOW_OVERLAP_S = 3.0
FOLLOW_RMS_M = 0.3
FOLLOW_SPAN_M = 1.5
#: ...walking within this angle (deg) of the radar's line of sight.
FOLLOW_SIGHT_DEG = 35.0


def _maybe_follows(a: Trajectory, b: Trajectory, lags: np.ndarray, slot_s: float) -> np.ndarray:
    """The lags at which ``b`` may repeat ``a``'s path, every lag at once: the overlap and
    the span exactly (the same samples, the same floats), the RMS a little looser than the
    test :func:`_followers` makes after it (its sums run in another order), so that no lag
    that passes that test is left out and most that fail it are."""
    tb = b.t_s[None, :] - lags[:, None]  # (lags, samples of b): the same floats as below
    inside = (tb >= a.t_s[0]) & (tb <= a.t_s[-1])
    n = inside.sum(axis=1)
    ex = np.interp(tb, a.t_s, a.xy_m[:, 0]) - b.xy_m[None, :, 0]
    ey = np.interp(tb, a.t_s, a.xy_m[:, 1]) - b.xy_m[None, :, 1]
    rms = np.sqrt(np.where(inside, ex * ex + ey * ey, 0.0).sum(axis=1) / np.maximum(n, 1))
    span = np.zeros(len(lags))
    for k in range(2):
        v = b.xy_m[None, :, k]
        hi = np.where(inside, v, -np.inf).max(axis=1)
        lo = np.where(inside, v, np.inf).min(axis=1)
        span = np.maximum(span, np.where(n > 0, hi - lo, 0.0))
    return (
        (n * slot_s >= FOLLOW_OVERLAP_S)
        & (span >= FOLLOW_SPAN_M)
        & (rms <= FOLLOW_RMS_M * (1 + 1e-6) + 1e-9)
    )


def _followers(trajs: list[Trajectory], slot_s: float) -> set[str]:
    """:meth:`SceneMatch.followers` of one radar's trajectories."""
    lags = np.arange(FOLLOW_LAG_S[0], FOLLOW_LAG_S[1] + 1e-9, 0.1)
    out: set[str] = set()
    # no part of a trajectory spans more than the whole of it
    spans = [float(np.ptp(tr.xy_m, axis=0).max()) if len(tr.t_s) else 0.0 for tr in trajs]
    for (_, a), (ib, b) in itertools.permutations(enumerate(trajs), 2):
        if spans[ib] < FOLLOW_SPAN_M or not len(a.t_s):
            continue
        for d in lags[_maybe_follows(a, b, lags, slot_s)]:
            ok = (b.t_s - d >= a.t_s[0]) & (b.t_s - d <= a.t_s[-1])
            t = b.t_s[ok] - d
            xa = np.column_stack(
                [np.interp(t, a.t_s, a.xy_m[:, 0]), np.interp(t, a.t_s, a.xy_m[:, 1])]
            )
            if np.sqrt(np.mean(np.sum((xa - b.xy_m[ok]) ** 2, axis=1))) > FOLLOW_RMS_M:
                continue
            # only a file along the radar's line of sight hides its people from it (a file
            # seen from the side is seen whole, and its pose is no guess)
            step = b.xy_m[ok][-1] - b.xy_m[ok][0]
            if abs(step[1]) >= np.cos(np.radians(FOLLOW_SIGHT_DEG)) * np.hypot(*step):
                out |= {a.label, b.label}
                break
    return out


#: Two radars' poses this close (m) are not believed; a pose that puts more than this share
#: of a radar's track samples more than this far (m) behind the other radar (unless they
#: are mirror images of samples in front of it) yields to a runner-up that does not
#: (:meth:`SceneMatch.behind_reason`).
MIN_SEPARATION_M = 0.3
MAX_BEHIND_SHARE = 0.01
BEHIND_MARGIN_M = 0.5
