"""Compiled kernels of the reporting filters (Numba): the duplicates' close pairs and the
report mask, the shared area (its cells, convex hull and what lies outside it) and the wall
images' mirror pairs (:mod:`oracle_radar.fusion.report`, :mod:`~oracle_radar.fusion.ghosts`)."""

from __future__ import annotations

import numpy as np
from numba import njit

from oracle_radar.filters.linalg import _stable_order


@njit(cache=True)
def close_pairs(xy, fed, since, dist):
    """Pairs ``(a, b)``, ``a < b``, of points ``xy`` (n, 2) closer than ``dist`` (row-major
    order), and whether some column of ``fed`` (n, radars) holds one slot ``>= since`` for
    both (a radar fed both tracks in one slot of the window)."""
    n = xy.shape[0]
    a = np.empty(n * (n - 1) // 2 if n > 1 else 0, dtype=np.int64)
    b = np.empty_like(a)
    both = np.zeros(a.shape[0], dtype=np.bool_)
    k = 0
    for i in range(n):
        for j in range(i + 1, n):
            dx = xy[i, 0] - xy[j, 0]
            dy = xy[i, 1] - xy[j, 1]
            if np.sqrt(dx * dx + dy * dy) < dist:
                a[k], b[k] = i, j
                for r in range(fed.shape[1]):
                    if fed[i, r] == fed[j, r] and fed[i, r] >= since:
                        both[k] = True
                k += 1
    return a[:k], b[:k], both[:k]


@njit(cache=True)
def _outside_one(eq, x, y):
    """:func:`outside_by` of the one point ``(x, y)``."""
    out = -np.inf
    for f in range(eq.shape[0]):
        out = max(out, x * eq[f, 0] + y * eq[f, 1] + eq[f, 2])
    return out


@njit(cache=True)
def outside_by(eq, xy):
    """How far each point ``xy`` (n, 2) lies outside a convex hull with facet equations
    ``eq`` (F, 3), rows ``(nx, ny, c)`` with ``n . p + c <= 0`` inside (SciPy's
    ``ConvexHull.equations``): the largest ``n . p + c`` (m; <= 0 inside; exact off the
    corners)."""
    out = np.empty(xy.shape[0])
    for i in range(xy.shape[0]):
        out[i] = _outside_one(eq, xy[i, 0], xy[i, 1])
    return out


@njit(cache=True)
def _turn(a, b, c):
    """The z of (b - a) x (c - a): > 0 where a, b, c turn counter-clockwise."""
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


@njit(cache=True)
def convex_hull(pts):
    """The convex hull of the points ``pts`` (n, 2), by Andrew's monotone chain: its
    vertices counter-clockwise from the lowest-leftmost (k, 2; points on an edge, and
    repeated points, are no vertices) and its facet equations (k, 3) as SciPy's
    ``ConvexHull.equations``: row ``i`` the edge from vertex ``i`` to ``i + 1``, its unit
    normal pointing out and ``n . p + c <= 0`` inside. Points all on one line give the
    segment's two ends (and its two sides as facets)."""
    n = pts.shape[0]
    by_y = np.argsort(pts[:, 1], kind="mergesort")
    P = pts[by_y[np.argsort(pts[by_y, 0], kind="mergesort")]]  # by x, then y
    H = np.empty((2 * n + 1, 2))
    k = 0
    for i in range(n):  # the lower chain, left to right
        while k >= 2 and _turn(H[k - 2], H[k - 1], P[i]) <= 0:
            k -= 1
        H[k] = P[i]
        k += 1
    low = k + 1
    for i in range(n - 2, -1, -1):  # the upper chain, right to left
        while k >= low and _turn(H[k - 2], H[k - 1], P[i]) <= 0:
            k -= 1
        H[k] = P[i]
        k += 1
    m = max(k - 1, min(n, 1))
    V = H[:m].copy()
    eq = np.empty((m if m >= 2 else 0, 3))
    for i in range(eq.shape[0]):
        a, b = V[i], V[(i + 1) % m]
        nx, ny = b[1] - a[1], a[0] - b[0]
        norm = np.sqrt(nx * nx + ny * ny)
        nx, ny = nx / norm, ny / norm
        eq[i, 0], eq[i, 1], eq[i, 2] = nx, ny, -(nx * a[0] + ny * a[1])
    return V, eq


@njit(cache=True)
def shared_cells(xy, c, fed, since, warm, cell, eq):
    """The fusion center's shared area, one slot: of the tracks ``c`` (mask), those two or
    more radars fed in a slot ``>= since`` (columns of ``fed``; every one of them when
    ``warm``) are ``shared``, those exactly one radar fed are ``lone``. Returns both masks
    and the corners of the ``cell`` m grid cells of the shared tracks' positions ``xy``
    that lie outside the hull ``eq`` (:func:`outside_by` ``> 1e-9``; no rows: every
    corner)."""
    n = xy.shape[0]
    shared = np.zeros(n, dtype=np.bool_)
    lone = np.zeros(n, dtype=np.bool_)
    pts = np.empty((4 * n, 2))
    k = 0
    for i in range(n):
        if not c[i]:
            continue
        recent = 0
        for r in range(fed.shape[1]):
            if fed[i, r] >= since:
                recent += 1
        lone[i] = recent == 1
        if not (recent >= 2 or warm):
            continue
        shared[i] = True
        k = _corners_outside(xy[i, 0], xy[i, 1], cell, eq, pts, k)
    return shared, lone, pts[:k]


@njit(cache=True)
def _corners_outside(x, y, cell, eq, pts, k):
    """Writes the corners of the ``cell`` m grid cell of ``(x, y)`` that lie outside the
    hull ``eq`` (:func:`outside_by` ``> 1e-9``; no rows: every corner) into ``pts`` from
    row ``k``; returns the next free row."""
    cx = np.floor(x / cell)
    cy = np.floor(y / cell)
    for q in range(4):
        px, py = (cx + (q % 2)) * cell, (cy + (q // 2)) * cell
        if eq.shape[0] == 0 or _outside_one(eq, px, py) > 1e-9:
            pts[k, 0], pts[k, 1] = px, py
            k += 1
    return k


@njit(cache=True)
def cells_outside(xy, cell, eq):
    """The corners of the ``cell`` m grid cells of the points ``xy`` (n, 2) that lie
    outside the hull ``eq`` (as :func:`shared_cells` gives them for its shared tracks)."""
    pts = np.empty((4 * xy.shape[0], 2))
    k = 0
    for i in range(xy.shape[0]):
        k = _corners_outside(xy[i, 0], xy[i, 1], cell, eq, pts, k)
    return pts[:k]


@njit(cache=True)
def report_mask(conf, fed, age, xy, m, T, unfed_s, since, dist, veto):
    """Which confirmed tracks (``conf``) a slot reports, before the shared-area rule:
    not those no radar fed (``fed``: the last slot each radar fed each track, -1 never)
    for more than ``unfed_s`` (< 0: no such rule), nor the younger (``age``) of two
    confirmed tracks closer than ``dist`` (<= 0: no such rule) in ``xy`` that no radar fed
    both of in one slot ``>= since`` (with ``veto``; without, any two), taken in order of
    the older one's age, so that a chain of three reports only its oldest. Returns the mask
    and how many tracks each rule held back (the second of all confirmed tracks)."""
    n = conf.shape[0]
    c = conf.copy()
    n_unfed = 0
    if unfed_s >= 0.0:
        for i in range(n):
            if c[i]:
                last = fed[i, 0]
                for r in range(1, fed.shape[1]):
                    last = max(last, fed[i, r])
                if (m - last) * T > unfed_s:
                    c[i] = False
                    n_unfed += 1
    n_shadow = 0
    if dist > 0.0:
        idx = np.flatnonzero(conf)
        a, b, both = close_pairs(
            np.ascontiguousarray(xy[idx]), np.ascontiguousarray(fed[idx]), since, dist
        )
        old = np.empty(a.shape[0], dtype=np.int64)
        young = np.empty(a.shape[0], dtype=np.int64)
        k = 0
        for t in range(a.shape[0]):
            if both[t] and veto:
                continue
            i, j = idx[a[t]], idx[b[t]]
            if age[i] >= age[j]:
                old[k], young[k] = i, j
            else:
                old[k], young[k] = j, i
            k += 1
        old, young = old[:k], young[:k]
        shadow = np.zeros(n, dtype=np.bool_)
        for t in _stable_order(-age[old]):  # pair order on ties
            if not shadow[old[t]]:
                shadow[young[t]] = True
        for i in range(n):
            if shadow[i]:
                n_shadow += 1
                c[i] = False
    return c, n_unfed, n_shadow


@njit(cache=True)
def mirror_pairs(x, P, age, idx, feeds, radar_xy, d_min, d_max, side_m, younger, chi2_max):
    """The fusion center's mirror-image candidates (:class:`~oracle_radar.fusion.ghosts.
    MirrorWatch`) among the tracks ``idx`` (states ``x`` (n, 4), covariances ``P``, ages in
    slots, ``feeds`` (n, R) which radars fed each lately, radars at ``radar_xy`` (R, 2)):
    every pair ``d_min``-``d_max`` m apart such that no radar that feeds either stands more
    than ``side_m`` beyond their perpendicular bisector on one track's side while one
    stands further than that on the other's (that one is the person ``p``, the other the
    image ``g``), the image at least ``younger`` slots younger, and the image's velocity
    within ``chi2_max`` (squared Mahalanobis, ``M P_p M + P_g``) of the person's mirrored
    in the line (``M = I - 2 n n^T``). Returns ``p``, ``g``, the unit normal ``n`` (k, 2)
    from person to image, the line's offset ``c = n . (x_p + x_g) / 2`` and the standard
    deviations of that offset and of the line's angle (rad)."""
    K = idx.shape[0]
    R = radar_xy.shape[0]
    cap = K * (K - 1) // 2 if K > 1 else 0
    po = np.empty(cap, dtype=np.int64)
    go = np.empty(cap, dtype=np.int64)
    no = np.empty((cap, 2))
    co = np.empty(cap)
    sc = np.empty(cap)
    st = np.empty(cap)
    k = 0
    for u in range(K):
        for w in range(u + 1, K):
            a, b = idx[u], idx[w]
            dx, dy = x[b, 0] - x[a, 0], x[b, 1] - x[a, 1]
            dist = np.sqrt(dx * dx + dy * dy)
            if dist < d_min or dist > d_max:
                continue
            nx, ny = dx / dist, dy / dist  # from a to b
            c = nx * (x[a, 0] + x[b, 0]) / 2 + ny * (x[a, 1] + x[b, 1]) / 2
            seen_a = seen_b = False
            a_side = b_side = False  # a radar clearly on a's / b's side
            a_far = b_far = False  # a radar beyond the margin on a's / b's side
            for r in range(R):
                if feeds[a, r]:
                    seen_a = True
                if feeds[b, r]:
                    seen_b = True
                if not (feeds[a, r] or feeds[b, r]):
                    continue
                side = nx * radar_xy[r, 0] + ny * radar_xy[r, 1] - c  # > 0: b's side
                if side < -side_m:
                    a_side = True
                    a_far = True
                if side > side_m:
                    b_side = True
                    b_far = True
            if not (seen_a and seen_b):
                continue
            if a_side and not b_far:
                p, g, sgn = a, b, 1.0
            elif b_side and not a_far:
                p, g, sgn = b, a, -1.0
            else:
                continue
            if age[g] > age[p] - younger:
                continue
            mx, my = sgn * nx, sgn * ny  # from the person to the image
            M00, M01, M11 = 1 - 2 * mx * mx, -2 * mx * my, 1 - 2 * my * my
            dvx = x[g, 2] - (M00 * x[p, 2] + M01 * x[p, 3])
            dvy = x[g, 3] - (M01 * x[p, 2] + M11 * x[p, 3])
            # S = M P_p M + P_g (velocity blocks)
            A00, A01, A11 = P[p, 2, 2], P[p, 2, 3], P[p, 3, 3]
            B00 = M00 * (M00 * A00 + M01 * A01) + M01 * (M00 * A01 + M01 * A11)
            B01 = M00 * (M01 * A00 + M11 * A01) + M01 * (M01 * A01 + M11 * A11)
            B11 = M01 * (M01 * A00 + M11 * A01) + M11 * (M01 * A01 + M11 * A11)
            S00, S01, S11 = B00 + P[g, 2, 2], B01 + P[g, 2, 3], B11 + P[g, 3, 3]
            det = S00 * S11 - S01 * S01
            if det <= 0:
                continue
            chi2 = (S11 * dvx * dvx - 2 * S01 * dvx * dvy + S00 * dvy * dvy) / det
            if chi2 > chi2_max:
                continue
            Q00 = P[p, 0, 0] + P[g, 0, 0]
            Q01 = P[p, 0, 1] + P[g, 0, 1]
            Q11 = P[p, 1, 1] + P[g, 1, 1]
            vn = mx * mx * Q00 + 2 * mx * my * Q01 + my * my * Q11
            vt = my * my * Q00 - 2 * mx * my * Q01 + mx * mx * Q11
            po[k], go[k] = p, g
            no[k, 0], no[k, 1] = mx, my
            co[k] = sgn * c
            sc[k] = 0.5 * np.sqrt(max(vn, 0.0))
            st[k] = np.sqrt(max(vt, 0.0)) / dist
            k += 1
    return po[:k], go[:k], no[:k], co[:k], sc[:k], st[:k]


@njit(cache=True)
def bounce_images(xy, age, feeds, radar_xy, pair_max, tol):
    """The fusion center's pair-bounce candidates (:class:`~oracle_radar.fusion.report.
    PairBounces`) among tracks at ``xy`` (n, 2) with ages in slots, ``feeds`` (n, R) which
    radars fed each lately, radars at ``radar_xy`` (R, 2): each track that exactly one
    radar feeds and that lies, within ``tol`` m, where the path from that radar to one of
    two older tracks it also feeds, on to the other (closer than ``pair_max``) and back
    returns from: at half the path's length from the radar, between the two's directions.
    Returns which tracks (n,) do."""
    n = xy.shape[0]
    R = radar_xy.shape[0]
    out = np.zeros(n, dtype=np.bool_)
    reach = pair_max + tol
    cand = np.empty(n, dtype=np.int64)
    for k in range(n):
        r = -1
        for q in range(R):
            if feeds[k, q]:
                if r >= 0:
                    r = -2
                    break
                r = q
        if r < 0:
            continue
        ax, ay = radar_xy[r, 0], radar_xy[r, 1]
        yx, yy = xy[k, 0] - ax, xy[k, 1] - ay
        ry = np.hypot(yx, yy)
        if ry <= 1e-9:
            continue
        ux, uy = yx / ry, yy / ry
        margin = np.arctan2(tol, ry)
        # the pair's candidates: fed by radar r, older, within reach, nearer to the radar
        nc = 0
        for i in range(n):
            if i == k or not feeds[i, r] or age[i] <= age[k]:
                continue
            dx, dy = xy[i, 0] - xy[k, 0], xy[i, 1] - xy[k, 1]
            if dx * dx + dy * dy >= reach * reach:
                continue
            if np.hypot(xy[i, 0] - ax, xy[i, 1] - ay) >= ry + tol:
                continue
            cand[nc] = i
            nc += 1
        for a in range(nc):
            i = cand[a]
            vx, vy = xy[i, 0] - ax, xy[i, 1] - ay
            ri = np.hypot(vx, vy)
            # signed angle from the track's direction to i's
            ai = np.arctan2(ux * vy - uy * vx, ux * vx + uy * vy)
            for b in range(a + 1, nc):
                j = cand[b]
                d = np.hypot(xy[i, 0] - xy[j, 0], xy[i, 1] - xy[j, 1])
                if d >= pair_max:
                    continue
                wx, wy = xy[j, 0] - ax, xy[j, 1] - ay
                rj = np.hypot(wx, wy)
                if abs(ry - (ri + d + rj) / 2) > tol:
                    continue
                aj = np.arctan2(ux * wy - uy * wx, ux * wx + uy * wy)
                if min(ai, aj) - margin <= 0.0 <= max(ai, aj) + margin:
                    out[k] = True
                    break
            if out[k]:
                break
    return out
