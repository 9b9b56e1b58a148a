"""Joint solve of a radar network's poses from pairwise estimates (least squares on SE(2)).

Each pairwise result says where radar ``b`` sits in radar ``a``'s frame, ``Z_ab``, with a
3x3 covariance ``C_ab``. With unknown poses ``X_s`` in the reference frame (``X_ref`` the
identity) the residual of an edge is the pose error ``e_ab = Z_ab^-1 ∘ (X_a^-1 ∘ X_b)`` as
``(dx, dy, dtheta)``, whitened by ``C_ab^-1/2``; SciPy's ``least_squares`` minimises the sum
of their squares, started from a spanning tree of the most certain edges. A radar with no
path of edges to the reference is unreachable and reported, not guessed.

The solve is robust to wrong edges (a pair calibrated on a wrong association, e.g. two
radars facing each other along the line that two people walk towards each other on, or a
shift by one person along people walking in file), in two steps:

1. maximum consensus: edges are taken strongest first (support: consistent overlap per RMS
   residual), Kruskal-style; an edge joining two groups of radars places one group relative
   to the other, an edge inside a group is kept only if it agrees with the poses the group
   already has (chi-square gate, 3 dof, on the edge's covariance plus a floor for the
   group's own uncertainty); when it does not, its runner-up poses (``alternatives``, other
   trajectory associations) are tried in turn. Two wrong edges that agree with each other
   thus cannot outvote one stronger right edge and the cycle it closes. Ambiguous edges
   (``max_ambiguity``) are taken in the same order: taking them after the others lets a
   weaker unambiguous edge that paired the wrong people join the groups, and the ambiguous
   edges' runner-ups then agree with it (two people in file, seeds 3120 and 8120 of
   ``oracle bench calibration``). An edge that joins two groups is itself never checked,
   so where edges are rejected the draw is repeated with each such edge held back to the
   cycle checks, and a draw that rejects less support replaces it.
2. while some kept edge's whitened residual at the joint solution exceeds the gate, the
   edge whose removal lowers the total cost most is dropped (among removals that leave it
   about equally low, the edge with the least support), as long as every radar stays
   reachable.

Dropped edges are reported, and edges solved with one of their alternatives are returned.
"""

from __future__ import annotations

import heapq
from collections.abc import Sequence

import numpy as np
from scipy.optimize import least_squares

from oracle_radar.calibration.pairwise import PairResult
from oracle_radar.models.pose import Pose2D, wrap_angle


def _err(Z: Pose2D, Xa: Pose2D, Xb: Pose2D) -> np.ndarray:
    E = Z.inverse().compose(Xa.inverse().compose(Xb))
    return np.array([E.x_m, E.y_m, float(wrap_angle(E.theta_rad))])


#: chi-square 3 dof, 99.9 %: an edge farther than this from the joint solution is an outlier
EDGE_GATE = 16.27


def solve_network(
    radars: Sequence[str],
    reference: str,
    edges: Sequence[PairResult],
    *,
    robust: bool = True,
    max_drops: int = 10,
    max_ambiguity: float | None = None,
) -> tuple[
    dict[str, Pose2D], dict[str, np.ndarray], dict[str, str], list[PairResult], list[PairResult]
]:
    """Poses (reference frame), their 3x3 covariances, unreachable radars with reasons, the
    edges dropped as inconsistent, and the edges the poses rest on (an edge's alternative
    where it was chosen).

    ``max_ambiguity``: an edge whose runner-up pose scored at least this fraction of its
    best (``info["ambiguity"]``: symmetric walks, a person seen from above) is used only
    where a cycle of other edges confirms it; a radar that hangs on such an edge alone is
    not placed. An edge solved by one of its runner-up poses confirms none: that pose was
    taken because it agrees with the others (three people in file, sequence 100130 of the
    tune split: r1-r3 shifted by two people along the file and r1-r2's runner-up the same
    shift closed a cycle with r2-r3). Nor does a cycle through other edges ambiguous by
    the same shift, each along the line between its own radars (:func:`_same_shift`): the
    look-alike moves every radar beyond them alike (setup 3's in-line walk, sequence 101330
    of the tune split: r1-r2 and r3-r2 both 1.1 m off, closing a cycle with r1-r3)."""
    ok = [e for e in edges if e.ok and e.pose is not None and e.cov is not None]
    dropped: list[PairResult] = []
    if robust:
        ok, dropped = _consensus(radars, ok)
    X, covs, unreachable, _cost = _solve(radars, reference, ok, edges)
    while robust and len(dropped) < max_drops:
        chi2 = _edge_chi2(ok, X)
        if not chi2 or max(chi2) <= EDGE_GATE:
            break
        trials = []
        for k in np.argsort(chi2)[::-1][:6]:
            e = ok[int(k)]
            rest = [x for x in ok if x is not e]
            Xr, cr, ur, cost_r = _solve(radars, reference, rest, edges)
            if len(ur) > len(unreachable):
                continue  # this edge is the only link of some radar: keep it
            trials.append((cost_r, _support(e), e, Xr, cr, ur))
        if not trials:
            break
        # Removals that leave the network about equally consistent (in a single cycle with
        # one wrong edge, removing any edge does) are told apart by the evidence behind the
        # edge: the one with the least support goes.
        least = min(t[0] for t in trials)
        tied = [t for t in trials if t[0] <= least + max(1.0, 0.05 * least)]
        _, _, e, X, covs, unreachable = min(tied, key=lambda t: t[1])
        ok = [x for x in ok if x is not e]
        dropped.append(e)
    if max_ambiguity is not None:
        # a runner-up pose is taken because it agrees with the others: it confirms none
        primaries = {id(e) for e in edges}
        firm = [x for x in ok if id(x) in primaries]
        # nor does a cycle through edges ambiguous by the same shift: the look-alike moves
        # every radar beyond them alike, and the cycle closes under either pose
        weak = [
            e
            for e in ok
            if _ambiguous(e, max_ambiguity)
            and _is_bridge(
                e,
                [
                    f
                    for f in firm
                    if f is e or not (_ambiguous(f, max_ambiguity) and _same_shift(e, f, X))
                ],
            )
        ]
        if weak:
            # solved again without them: an edge that disagreed with one of them gets
            # another chance
            rest = [e for e in edges if not any(w is h for w in weak for h in (e, *e.alternatives))]
            X, covs, unreachable, dropped, ok = solve_network(
                radars,
                reference,
                rest,
                robust=robust,
                max_drops=max_drops,
                max_ambiguity=max_ambiguity,
            )
            for w in weak:
                for r in (w.reference, w.other):
                    if r in unreachable:
                        why = w.info.get("ambiguous") or (
                            f"two poses explain the trajectories about equally well (runner-up"
                            f" score {w.info['ambiguity']:.2f} of the best)"
                        )
                        unreachable[r] = (
                            f"against {w.other if r == w.reference else w.reference}: {why}, "
                            "and no other radar confirms the pose"
                        )
    return X, covs, unreachable, dropped, ok


def _ambiguous(e: PairResult, max_ambiguity: float | None) -> bool:
    """Whether ``e``'s runner-up pose scored at least ``max_ambiguity`` of its best (None:
    no edge is)."""
    return max_ambiguity is not None and e.info.get("ambiguity", 0.0) >= max_ambiguity


def _same_shift(e: PairResult, f: PairResult, X: dict[str, Pose2D]) -> bool:
    """Whether the look-alike shifts of edges ``e`` and ``f`` (``info["lookalike_shift"]``,
    each in its reference radar's frame) lie along one line of the solution ``X``'s frame
    within :data:`SAME_SHIFT_DEG`: people walking in file along it, seen by both."""
    de, df = e.info.get("lookalike_shift"), f.info.get("lookalike_shift")
    if de is None or df is None or e.reference not in X or f.reference not in X:
        return False
    # each along the line between its own radars: a file walked from one towards the other
    if not (_parallel(np.asarray(de), e.pose.t) and _parallel(np.asarray(df), f.pose.t)):
        return False
    return _parallel(X[e.reference].R @ np.asarray(de), X[f.reference].R @ np.asarray(df))


def _parallel(u: np.ndarray, v: np.ndarray) -> bool:
    """Whether the 2-D vectors ``u`` and ``v`` lie along one line within
    :data:`SAME_SHIFT_DEG` (either way; False for a zero vector)."""
    n = float(np.hypot(*u) * np.hypot(*v))
    return n > 0 and abs(float(u @ v)) >= np.cos(np.radians(SAME_SHIFT_DEG)) * n


#: two look-alike shifts within this angle (deg) of one line are one ambiguity
SAME_SHIFT_DEG = 20.0


def _is_bridge(e: PairResult, edges: Sequence[PairResult]) -> bool:
    """Whether ``e`` is the only path between its radars among ``edges``."""
    adj: dict[str, set[str]] = {}
    for x in edges:
        if x is not e:
            adj.setdefault(x.reference, set()).add(x.other)
            adj.setdefault(x.other, set()).add(x.reference)
    seen, todo = {e.reference}, [e.reference]
    while todo:
        for n in adj.get(todo.pop(), ()):
            if n not in seen:
                seen.add(n)
                todo.append(n)
    return e.other not in seen


#: the uncertainty a group of already placed radars adds to a cycle check: 0.15 m, 3 deg
#: (systematic track errors that a pair's own covariance does not count)
GROUP_FLOOR = np.diag([0.15**2, 0.15**2, np.radians(3.0) ** 2])


def _consensus(
    radars: Sequence[str], edges: Sequence[PairResult]
) -> tuple[list[PairResult], list[PairResult]]:
    """Step 1 of the module text: the edges kept (an alternative in place of its primary
    where one was chosen) and the primaries rejected.

    An edge that joins two groups is never checked, so a strong wrong edge taken early
    outvotes every cycle that would have told against it. So, while some edges are
    rejected, the consensus is drawn again with each edge that joined two groups held back
    to the cycle checks, and a draw that rejects less (summed :func:`_support` of the
    edges it rejects) replaces it, repeated while that falls (setup 2, three people
    walking in parallel, seed 7231 of ``oracle bench calibration --first-seed 7``: r1-r2
    paired the wrong people at 0.46 m / 7 deg off, the third strongest edge, and three
    right edges were rejected against it). A draw in which every edge agrees is kept as it
    is, whichever runner-up poses another draw would pick."""
    kept, rejected, joins = _kruskal(radars, edges, ())
    worst = sum(_support(e) for e in rejected)
    held: tuple[PairResult, ...] = ()
    improved = True
    while improved and worst > 0:
        improved = False
        for j in joins:
            trial = (*held, j)
            k2, r2, j2 = _kruskal(radars, edges, trial)
            lost = sum(_support(e) for e in r2)
            # (a draw that leaves some radar unplaced joins fewer groups: not taken)
            if len(j2) == len(joins) and lost < worst * (1 - 1e-9):
                kept, rejected, joins, worst, held = k2, r2, j2, lost, trial
                improved = True
                break
    return kept, rejected


def _kruskal(
    radars: Sequence[str], edges: Sequence[PairResult], held: Sequence[PairResult]
) -> tuple[list[PairResult], list[PairResult], list[PairResult]]:
    """One draw of the consensus: edges strongest first, those in ``held`` only as cycle
    checks (taken after the others); the edges kept, the primaries rejected, and the kept
    edges that joined two groups."""
    group = {r: r for r in radars}  # radar -> group id
    pose = {r: Pose2D() for r in radars}  # radar's pose in its group's frame
    for e in edges:
        for r in (e.reference, e.other):
            group.setdefault(r, r)
            pose.setdefault(r, Pose2D())
    kept, rejected, joins = [], [], []
    order = sorted(edges, key=_support, reverse=True)
    hold = {id(h) for h in held}
    for e in [e for e in order if id(e) not in hold] + [e for e in order if id(e) in hold]:
        a, b = e.reference, e.other
        if group[a] != group[b] and id(e) not in hold:
            # place b's group in a's: X_m <- X_a Z X_b^-1 X_m
            M = pose[a].compose(e.pose).compose(pose[b].inverse())
            gb = group[b]
            for r in list(group):
                if group[r] == gb:
                    group[r], pose[r] = group[a], M.compose(pose[r])
            kept.append(e)
            joins.append(e)
            continue
        if group[a] != group[b]:  # held back, and nothing else joins its radars
            rejected.append(e)
            continue
        for h in (e, *sorted(e.alternatives, key=_support, reverse=True)):
            if h.pose is None or h.cov is None:
                continue
            r = _err(h.pose, pose[a], pose[b])
            if r @ np.linalg.solve(h.cov + GROUP_FLOOR, r) <= EDGE_GATE:
                kept.append(h)
                break
        else:
            rejected.append(e)
    return kept, rejected, joins


def _support(e: PairResult) -> float:
    """Evidence behind a pairwise estimate: consistent overlap per unit of RMS residual."""
    return e.overlap_s / max(e.rms_m, 0.05)


def _edge_chi2(edges: Sequence[PairResult], X: dict[str, Pose2D]) -> list[float]:
    """Whitened squared residual of each edge at the solution (0 for unsolved ends)."""
    out = []
    for e in edges:
        if e.reference in X and e.other in X:
            r = _err(e.pose, X[e.reference], X[e.other])
            out.append(float(r @ np.linalg.solve(e.cov + 1e-12 * np.eye(3), r)))
        else:
            out.append(0.0)
    return out


def _solve(
    radars: Sequence[str], reference: str, ok: Sequence[PairResult], all_edges: Sequence[PairResult]
):
    adj: dict[str, list[tuple[float, PairResult, bool]]] = {r: [] for r in radars}
    for e in ok:
        w = float(np.trace(e.cov[:2, :2]) + np.trace(e.cov[2:, 2:]))
        adj.setdefault(e.reference, []).append((w, e, True))
        adj.setdefault(e.other, []).append((w, e, False))
    # spanning tree by the most certain path (Dijkstra on summed variance)
    init: dict[str, Pose2D] = {reference: Pose2D()}
    dist = {reference: 0.0}
    heap = [(0.0, reference)]
    while heap:
        d, a = heapq.heappop(heap)
        if d > dist.get(a, np.inf):
            continue
        for w, e, forward in adj.get(a, []):
            b = e.other if forward else e.reference
            rel = e.pose if forward else e.pose.inverse()
            nd = d + w
            if nd < dist.get(b, np.inf):
                dist[b] = nd
                init[b] = init[a].compose(rel)
                heapq.heappush(heap, (nd, b))
    unreachable = {r: _why(r, all_edges) for r in radars if r not in init}
    free = [r for r in radars if r in init and r != reference]
    if not free:
        return {reference: Pose2D()}, {reference: np.zeros((3, 3))}, unreachable, 0.0
    idx = {r: k for k, r in enumerate(free)}
    used = [e for e in ok if e.reference in init and e.other in init]
    whiten = [np.linalg.cholesky(np.linalg.inv(e.cov + 1e-12 * np.eye(3))).T for e in used]

    def poses_of(v: np.ndarray) -> dict[str, Pose2D]:
        out = {reference: Pose2D()}
        for r, k in idx.items():
            out[r] = Pose2D(v[3 * k], v[3 * k + 1], v[3 * k + 2])
        return out

    # vectorised edge errors: radar index -1 is the reference (identity pose)
    ia = np.array([idx.get(e.reference, -1) for e in used])
    ib = np.array([idx.get(e.other, -1) for e in used])
    Z = np.array([[e.pose.x_m, e.pose.y_m, e.pose.theta_rad] for e in used]).reshape(-1, 3)
    cz, sz = np.cos(Z[:, 2]), np.sin(Z[:, 2])
    Wm = np.array(whiten).reshape(-1, 3, 3)

    def fun(v: np.ndarray) -> np.ndarray:
        P = np.vstack([v.reshape(-1, 3), np.zeros((1, 3))])  # last row: the reference
        A, B = P[ia], P[ib]
        ca, sa = np.cos(A[:, 2]), np.sin(A[:, 2])
        dx, dy = B[:, 0] - A[:, 0], B[:, 1] - A[:, 1]
        rx, ry = ca * dx + sa * dy - Z[:, 0], -sa * dx + ca * dy - Z[:, 1]  # X_a^-1 X_b - t_z
        e = np.column_stack(
            [cz * rx + sz * ry, -sz * rx + cz * ry, wrap_angle(B[:, 2] - A[:, 2] - Z[:, 2])]
        )
        return np.einsum("nij,nj->ni", Wm, e).ravel()

    v0 = np.concatenate([[init[r].x_m, init[r].y_m, init[r].theta_rad] for r in free])
    sol = least_squares(
        fun, v0, method="lm" if len(used) * 3 >= len(v0) else "trf", xtol=1e-9, ftol=1e-9
    )
    X = poses_of(sol.x)
    try:
        cov_all = np.linalg.inv(sol.jac.T @ sol.jac)
    except np.linalg.LinAlgError:
        cov_all = np.linalg.pinv(sol.jac.T @ sol.jac)
    covs = {reference: np.zeros((3, 3))}
    for r, k in idx.items():
        covs[r] = cov_all[3 * k : 3 * k + 3, 3 * k : 3 * k + 3]
    X = {r: Pose2D(p.x_m, p.y_m, float(wrap_angle(p.theta_rad))) for r, p in X.items()}
    return X, covs, unreachable, float(sol.cost)


def _why(radar: str, edges: Sequence[PairResult]) -> str:
    mine = [e for e in edges if radar in (e.reference, e.other)]
    if not mine:
        return "no pair with this radar was evaluated"
    if any(e.ok for e in mine):
        return "calibrated only against radars that are themselves not connected to the reference"
    if len(mine) == 1:
        return mine[0].reason or "no usable trajectory pair"
    # say which pair each reason is of
    reasons = [
        f"against {e.other if e.reference == radar else e.reference}: {e.reason}"
        for e in mine
        if e.reason
    ]
    return "; ".join(reasons) or "no usable trajectory pair"
