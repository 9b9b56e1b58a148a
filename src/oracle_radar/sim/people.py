"""People's trajectories: the paper's six kinds of walk (Sec. V-B, Fig. 7).

- ``in-line``: one after the other along the same straight line, back and forth; at each end
  the file turns as a queue, so the walk back is 0.5 m to the side of the walk out (people
  in file do not walk through each other);
- ``parallel``: abreast on parallel lines, back and forth;
- ``circular``: on concentric circles around the room's centre;
- ``free``: each person between random waypoints, keeping a personal distance;
- ``paral-diag``: on parallel diagonal lines, staggered along the direction of walking;
- ``vs-in-line``: towards each other along one line, passing shoulder to shoulder.

Each trajectory is a path walked at a person's own speed (0.8-1.2 m/s), smoothed so that
turns take about a second, plus a small lateral sway at the step frequency. Positions are
produced on a fine time grid and interpolated at any time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oracle_radar.sim.kinds import TRAJECTORY_KINDS
from oracle_radar.sim.scenario import Room


@dataclass(frozen=True)
class PeopleMotion:
    """Positions of ``n`` people on a common time grid.

    Attributes
    ----------
    t_s : (k,) uniform time grid.  xy_m : (n, k, 2) positions.  v_mps : (n, k, 2) velocities.
    """

    t_s: np.ndarray
    xy_m: np.ndarray
    v_mps: np.ndarray

    @property
    def n_people(self) -> int:
        return self.xy_m.shape[0]

    def at(self, t_s: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities of all people at time(s) ``t_s``: ``(n, 2)`` each (or
        ``(n, m, 2)`` for an array of times), linearly interpolated."""
        t = np.clip(np.asarray(t_s, dtype=float), self.t_s[0], self.t_s[-1])
        dt = self.t_s[1] - self.t_s[0]
        f = (t - self.t_s[0]) / dt
        i0 = np.clip(np.floor(f).astype(int), 0, len(self.t_s) - 2)
        w = (f - i0)[..., None]
        xy = self.xy_m[:, i0] * (1 - w) + self.xy_m[:, i0 + 1] * w
        v = self.v_mps[:, i0] * (1 - w) + self.v_mps[:, i0 + 1] * w
        return xy, v


def _walk_polyline(
    points: np.ndarray, speed: float, t: np.ndarray, offset_m: float = 0.0, loop: bool = False
) -> np.ndarray:
    """Positions at times ``t`` walking along a polyline (back and forth, or around a loop)
    at constant speed, starting ``offset_m`` along it."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    cum = np.r_[0.0, np.cumsum(seg)]
    L = cum[-1]
    s = offset_m + speed * t
    if loop:
        s = np.mod(s, L)
    else:  # ping-pong
        s = np.mod(s, 2 * L)
        s = np.where(s > L, 2 * L - s, s)
    x = np.interp(s, cum, points[:, 0])
    y = np.interp(s, cum, points[:, 1])
    return np.column_stack([x, y])


def _queue_lap(W: float, cy: float, out_side_m: float) -> np.ndarray:
    """The closed walk of people in file along the room's middle line (``y = cy``, x from
    1 m to ``W - 1`` m): out along +x ``out_side_m`` off the line, back along -x on the other
    side, so that a file turns at the ends like a queue instead of walking into itself."""
    h = out_side_m
    return np.array(
        [[1.0, cy + h], [W - 1.0, cy + h], [W - 1.0, cy - h], [1.0, cy - h], [1.0, cy + h]]
    )


def _free_paths(
    n: int,
    t: np.ndarray,
    room: Room,
    rng: np.random.Generator,
    speeds: np.ndarray,
    margin: float = 0.6,
    personal_m: float = 0.7,
) -> np.ndarray:
    """Waypoint walks with a simple social force keeping people apart (0.7 m)."""
    dt = t[1] - t[0]
    lo = np.array([margin, margin])
    hi = np.array([room.width_m - margin, room.depth_m - margin])
    bent = room.cut is not None  # an L-shaped room: places and routes inside it

    def draw(k: int) -> np.ndarray:  # k places inside the room, at least margin from walls
        p = rng.uniform(lo, hi, size=(k, 2))
        while bent and not (ok := room.contains(p, margin)).all():
            p[~ok] = rng.uniform(lo, hi, size=(int((~ok).sum()), 2))
        return p

    pos = np.empty((n, 2))
    for i in range(n):  # start apart
        for _ in range(200):
            p = draw(1)[0] if bent else rng.uniform(lo, hi)
            if i == 0 or np.min(np.linalg.norm(pos[:i] - p, axis=1)) > 1.2:
                break
        pos[i] = p
    goal = draw(n)
    # in an L-shaped room a walk from one arm to the other goes through the corner square
    hub = None if not bent else np.asarray(room.cut) / 2
    final = goal.copy()
    vel = np.zeros((n, 2))
    out = np.empty((n, len(t), 2))
    pause = np.zeros(n)
    for k in range(len(t)):
        out[:, k] = pos
        to_goal = goal - pos
        dist = np.linalg.norm(to_goal, axis=1)
        reached = dist < 0.3
        if bent and reached.any():  # a person at the hub walks on to the place beyond it
            via = reached & np.any(goal != final, axis=1)
            goal[via] = final[via]
            reached &= ~via
        if reached.any():
            goal[reached] = draw(int(reached.sum()))
            if bent:
                final[reached] = goal[reached]
                for i in np.flatnonzero(reached):
                    line = pos[i] + np.linspace(0, 1, 12)[:, None] * (goal[i] - pos[i])
                    if not room.contains(line, 0.3).all():
                        goal[i] = hub
            pause[reached] = rng.uniform(0.0, 1.0, size=int(reached.sum())) * (
                rng.random(int(reached.sum())) < 0.3
            )
            to_goal = goal - pos
            dist = np.linalg.norm(to_goal, axis=1)
        desired = speeds[:, None] * to_goal / np.maximum(dist, 1e-9)[:, None]
        desired[pause > 0] = 0.0
        pause = np.maximum(pause - dt, 0.0)
        # repulsion between people
        d = pos[:, None, :] - pos[None, :, :]
        r = np.linalg.norm(d, axis=-1) + np.eye(n) * 1e9
        push = (np.exp(-(r - personal_m) / 0.2)[..., None] * d / r[..., None]).sum(axis=1)
        desired = desired + 0.8 * push
        vel = vel + (desired - vel) * min(1.0, dt / 0.5)  # relax to desired in ~0.5 s
        sp = np.linalg.norm(vel, axis=1)
        vel = vel * np.minimum(1.0, 1.5 / np.maximum(sp, 1e-9))[:, None]
        nxt = np.clip(pos + vel * dt, lo - 0.3, hi + 0.3)
        if bent:  # the inner corner's walls stop a person pushed against them
            stuck = ~room.contains(nxt, margin - 0.3)
            nxt[stuck] = pos[stuck]
            vel[stuck] = 0.0
        pos = nxt
    return out


def _offset_polyline(points: np.ndarray, d: float) -> np.ndarray:
    """An open polyline moved ``d`` to its left (mitred corners)."""
    seg = np.diff(points, axis=0)
    seg /= np.linalg.norm(seg, axis=1, keepdims=True)
    nrm = np.column_stack([-seg[:, 1], seg[:, 0]])
    out = points.astype(float).copy()
    out[0] += d * nrm[0]
    out[-1] += d * nrm[-1]
    for k in range(1, len(points) - 1):
        a, b = nrm[k - 1], nrm[k]
        out[k] += d * (a + b) / (1.0 + a @ b)
    return out


def _bent_walks(
    kind: str,
    n: int,
    t: np.ndarray,
    room: Room,
    rng: np.random.Generator,
    base_speed: float,
    lanes: np.ndarray,
) -> np.ndarray:
    """The walks of an L-shaped room (``room.cut``), along the line through the middle of
    both arms (from the far end of the long arm, round the corner, to the far end of the
    short arm), as the rectangle's walks are along its middle line: ``in-line`` in file on
    a lap out on one side and back on the other, ``parallel`` and ``paral-diag`` abreast
    (staggered), ``vs-in-line`` from opposite ends, ``circular`` spread along one lap round
    the room."""
    W, D = room.width_m, room.depth_m
    cx, cy = room.cut
    mid = np.array([[W - 1.0, cy / 2], [cx / 2, cy / 2], [cx / 2, D - 1.0]])
    xy = np.empty((n, len(t), 2))

    def lap(h: float) -> np.ndarray:  # out h to the left of the middle line, back h right
        out = _offset_polyline(mid, h)
        back = _offset_polyline(mid, -h)[::-1]
        return np.vstack([out, back, out[:1]])

    jitters = rng.uniform(0.95, 1.05, n)
    for i in range(n):
        if kind == "in-line":
            xy[i] = _walk_polyline(lap(-0.25), base_speed, t, offset_m=1.1 * i, loop=True)
        elif kind in ("parallel", "paral-diag"):
            line = _offset_polyline(mid, lanes[i])
            off = 1.0 * i if kind == "paral-diag" else 0.0
            xy[i] = _walk_polyline(line, base_speed * jitters[i], t, offset_m=off)
        elif kind == "circular":
            d = 0.9  # one lap round the room, the walkers spread along it
            ring = np.array(
                [[d, d], [W - d, d], [W - d, cy - d], [cx - d, cy - d], [cx - d, D - d],
                 [d, D - d], [d, d]]
            )  # fmt: skip
            L = np.linalg.norm(np.diff(ring, axis=0), axis=1).sum()
            xy[i] = _walk_polyline(ring, base_speed, t, offset_m=i * L / n, loop=True)
        else:  # vs-in-line
            loop = lap(0.25)
            L = np.linalg.norm(np.diff(loop, axis=0), axis=1).sum()
            off = (0.0 if i % 2 == 0 else L / 2) - 1.2 * (i // 2)
            xy[i] = _walk_polyline(loop, base_speed * jitters[i % 2], t, offset_m=off, loop=True)
    return xy


def make_motion(
    kind: str,
    n_people: int,
    duration_s: float = 40.0,
    *,
    room: Room | None = None,
    rng: np.random.Generator,
    dt_s: float = 0.01,
) -> PeopleMotion:
    """People's motion of one trajectory kind.

    Parameters
    ----------
    kind : one of :data:`TRAJECTORY_KINDS`.
    n_people : number of people (1 or more).
    duration_s : length of the sequence.
    rng : the random generator (speeds, start phases, free-walk waypoints).
    dt_s : the internal time grid.
    """
    if kind not in TRAJECTORY_KINDS:
        raise ValueError(f"unknown trajectory kind {kind!r}; one of {', '.join(TRAJECTORY_KINDS)}")
    if n_people < 1:
        raise ValueError("n_people must be >= 1")
    room = room or Room()
    W, D = room.width_m, room.depth_m
    cx, cy = W / 2, D / 2
    t = np.arange(0.0, duration_s + 1.0 + dt_s / 2, dt_s)  # 1 s of margin at the end
    base_speed = rng.uniform(0.85, 1.15)
    xy = np.empty((n_people, len(t), 2))
    spacing = 0.7  # lateral distance between abreast walkers
    lanes = (np.arange(n_people) - (n_people - 1) / 2) * spacing

    if kind == "free":
        speeds = rng.uniform(0.7, 1.2, n_people)
        xy = _free_paths(n_people, t, room, rng, speeds)
    elif room.cut is not None:
        xy = _bent_walks(kind, n_people, t, room, rng, base_speed, lanes)
    else:
        jitters = []
        for i in range(n_people):
            jitter = rng.uniform(0.95, 1.05)
            jitters.append(jitter)
            if kind == "in-line":
                lap = _queue_lap(W, cy, -0.25)
                xy[i] = _walk_polyline(lap, base_speed, t, offset_m=1.1 * i, loop=True)
            elif kind == "parallel":
                line = np.array([[1.0, cy + lanes[i]], [W - 1.0, cy + lanes[i]]])
                xy[i] = _walk_polyline(line, base_speed * jitter, t)
            elif kind == "circular":
                step = 0.5 if n_people < 3 else 1.0 / (n_people - 1)
                radius = 0.6 + step * i  # the outer circle stays 0.4 m off the walls
                ang = np.linspace(0, 2 * np.pi, 73)
                circle = np.column_stack(
                    [cx + 1.3 * radius * np.cos(ang), cy + radius * np.sin(ang)]
                )
                xy[i] = _walk_polyline(circle, base_speed * jitter, t, loop=True)
            elif kind == "paral-diag":
                d = np.array([W - 2.0, D - 1.6])
                d /= np.linalg.norm(d)
                nrm = np.array([-d[1], d[0]])
                a = np.array([1.3, 1.2]) + nrm * lanes[i]
                b = np.array([W - 1.3, D - 1.2]) + nrm * lanes[i]
                xy[i] = _walk_polyline(np.array([a, b]), base_speed * jitter, t, offset_m=1.0 * i)
            elif kind == "vs-in-line":
                # one line walked both ways, 0.25 m either side of it: every walker goes out
                # on one side and back on the other, so two walkers coming towards each
                # other pass shoulder to shoulder, and a third who follows one of them turns
                # at the end like a queue instead of walking into the one ahead
                lap = _queue_lap(W, cy, 0.25)
                L = np.linalg.norm(np.diff(lap, axis=0), axis=1).sum()
                off = 0.0 if i % 2 == 0 else L / 2  # start at opposite ends
                off -= 1.2 * (i // 2)  # the followers 1.2 m behind
                # each direction at its own pace (a follower keeps its leader's), so that the
                # two directions are not the same walk turned by half a turn about the
                # room's centre (which no calibration could tell from the truth)
                speed = base_speed * jitters[i % 2]
                xy[i] = _walk_polyline(lap, speed, t, offset_m=off, loop=True)
    # round the corners of the walk (turns take ~1 s) and add a lateral sway
    if kind != "free":
        from scipy.ndimage import gaussian_filter1d  # here: SciPy's ndimage is slow to load

        xy = gaussian_filter1d(xy, sigma=0.25 / dt_s, axis=1, mode="nearest")
    v = np.gradient(xy, dt_s, axis=1)
    speed = np.linalg.norm(v, axis=-1, keepdims=True)
    lateral = np.stack([-v[..., 1], v[..., 0]], axis=-1) / np.maximum(speed, 1e-6)
    phase = rng.uniform(0, 2 * np.pi, size=(n_people, 1, 1))
    sway = 0.03 * np.sin(2 * np.pi * 1.0 * t[None, :, None] + phase) * np.minimum(speed, 1.0)
    xy = xy + lateral * sway
    v = np.gradient(xy, dt_s, axis=1)
    return PeopleMotion(t, xy, v)
