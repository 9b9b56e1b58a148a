"""Calibrate one radar against another from the trajectories both tracked.

Two methods share the candidate stage (every trajectory pair of the two radars, time
aligned and rigidly fitted):

``method="paper"`` (the paper's Sec. IV-A): the association cost of Eq. (2),
``A = -rho / (1 + xi)`` with ``rho = ln(K T_c) / (1 + tau)`` and ``xi`` the sum of the fit's
residual norms, a Hungarian assignment on the ``N_1 x N_s`` cost matrix, an acceptance rule
(below), then *masking*: the cost of every non-empty subset of the (at most 5, best first)
accepted pairs, stacked; the subset of least cost gives the final fit. ``masking=False`` is
the paper's "old" variant (mmSCALE): the final fit on all accepted pairs.

``method="consensus"`` (default): RANSAC-like. Each acceptable candidate pair proposes a
transform; under each proposal every aligned sample of every candidate is an inlier when its
residual is within ``inlier_rms_m`` (each sample of either radar used once), the inliers are
refitted and collected again, and the proposal whose inliers fit best wins (a soft count:
Tukey's biweight of each inlier's residual). The final fit is a robust (Cauchy-weighted)
rigid fit on those samples, weighted by the tracks' own variances, so coasting positions and
momentary track errors pull little. A wrong pair (two different people walking similar
paths, the paper's Fig. 9) fits well on its own but with a transform that explains fewer
samples than the true one. The fit also estimates the radars' common range bias (people are
seen by their near surface; see
:func:`~oracle_radar.calibration.rigid.fit_rigid_with_range_bias`). When runner-up transforms
score nearly as well (people walking in file: a shift by one person pairs about as many
trajectory samples), each is also rated by :class:`SceneMatch`, the number of all both
radars' samples it puts next to a sample of the other radar at the same time, with no
trajectory association; a runner-up that matches clearly more (``match_margin``) replaces
the best.

Known limit: a scene that is symmetric as a whole (two people walking towards each other
along one line, watched by a radar layout with the same 180-degree symmetry) has two
equally good answers, and only small differences between the people's speeds tell them
apart.

Acceptance rule (the paper's "cost below A_self = 18" keeps every pair, since its costs are
negative; see the reading notes): a pair is acceptable when its overlap ``K T_c`` is at least
``min_overlap_s``, its RMS residual at most ``max_rms_m``, and its mean time shift at most
``T_c``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import linear_sum_assignment

from oracle_radar.calibration.candidates import Candidate, Stacked, candidates, stack_candidates
from oracle_radar.calibration.consensus import _bias_prior, _select_consensus, _with_symmetric
from oracle_radar.calibration.rigid import (
    bias_residuals,
    fit_rigid,
    kabsch_sse,
    residuals,
    robust_fit,
)
from oracle_radar.calibration.scene import SceneMatch
from oracle_radar.calibration.trajectories import Trajectory
from oracle_radar.models.pose import Pose2D


@dataclass(frozen=True)
class CalibrationConfig:
    """Settings of self-calibration (defaults in brackets).

    method ("consensus"): "consensus" or "paper".
    masking (True): the paper's masking phase ("paper" method only); False = mmSCALE.
    slot_s (None): T_c, the time-alignment tolerance; None = the radars' median frame period.
    max_pairs (5): masking keeps at most this many pairs, best first (31 subsets).
    min_overlap_s (3.0): a pair needs this much time-aligned overlap.
    max_rms_m (0.35): a pair's own rigid fit must leave at most this RMS residual.
    inlier_rms_m (0.25): consensus: RMS under a proposal for a pair to count as an inlier.
    max_hypotheses (40): consensus: proposals tried (the best candidates by cost).
    estimate_range_bias (True): consensus: estimate the common near-surface range bias.
    range_bias_prior_m (0.08), range_bias_prior_std_m (0.02): a prior ``b ~ N(b0, std^2)`` on
        the range bias (None: no prior). A pair's own estimate of ``b`` is poor: it is
        observable only when the radars see people from different sides, and other
        systematic track errors leak into it (on the simulator the per-pair estimates spread
        over 0-0.11 m while the tracker's true offset is 0.06-0.085 m). 0.08 m is about half
        a body's depth; set it for your radars' trackers (0 for trackers that report body
        centres). The prior counts one sample per ``residual_correlation_s``.
    estimate_clock (False): scan the other radar's clock offset and apply it.
    clock_search_s (0.25): scan +- this many seconds (50 ms, then 5 ms steps).
    min_total_overlap_s (5.0): below this much inlier overlap the result is "insufficient".
    min_pairs (1): a pose from fewer trajectory pairs than this is "insufficient" (nothing
        else in the walk checks that pair's association: two people on mirrored paths pair
        rigidly with each other as well as with themselves).
    max_position_std_m (0.15), max_theta_std_deg (2.0): when the pose's standard deviation
        (with the clock offset as a fourth unknown) exceeds these, the trajectories do not
        constrain the pose (e.g. a single straight walk, where a clock offset and a shift
        along the walk look the same) and the result is "insufficient".
    residual_correlation_s (1.0): residuals are correlated over about this long; the pose
        covariance counts one independent sample per this many seconds of overlap.
    check_sufficiency (True): apply the two checks above (the paper's variants in the
        benchmark turn them off to reproduce the paper, which always returns a pose).
    max_alternatives (2), alternative_ratio (0.5): consensus: keep up to this many runner-up
        transforms whose score is at least this fraction of the best, for the network solve
        to choose among when the best is inconsistent with the other radars.
    max_ambiguity (0.8): consensus: a pair whose runner-up transform scores at least this
        fraction of its best places a radar only where another path through the network
        confirms it (None: always). A runner-up whose own fit lands where the network's
        cycle check could not tell it from the best (:func:`_indistinct`) is the same
        answer, and does not count.
    match_margin (0.1): consensus: when a pair has runner-up transforms, each is also
        rated by :class:`SceneMatch`: how many of all both radars' samples it puts within
        ``match_gate_m`` of a sample of the other radar, with no trajectory association. A
        runner-up that matches more than ``1 + match_margin`` times the samples the best
        matches takes its place (a shift by one person along people walking in file pairs
        as many trajectory samples as the true pose, but leaves the head and the tail of
        the file unmatched). None: the consensus scores alone decide.
    match_gate_m (0.5): the gate of :class:`SceneMatch`, per axis.
    max_lookalike (0.4), lookalike_excess (None), lookalike_refuses (False): consensus: a
        pose that a shift by 0.6 m or more pairs at least ``max_lookalike`` of the pose's
        own same-time sample pairs (:meth:`SceneMatch.lookalike`: people walking in file
        or abreast, each of whom the shift pairs with a neighbour) and, with
        ``lookalike_excess``, that much more than a file seen whole by both radars
        explains, is ambiguous: it places a radar only where another path through the
        network confirms it (``lookalike_refuses``: refused outright instead). Chosen on
        *tune*, confirmed on *validate* (docs/methodology.md): placements off by more than
        0.5 m or 5 deg 102 -> 45 and 130 -> 80; refusing outright removes more of them but
        leaves so many radars unplaced that the self-calibrated fusion loses 3 points.
        None: no such check.
    contradiction_confirms (0.35), max_contradicted (0.2), contradiction_refutes (0.7):
        consensus: negative information on a pose made ambiguous by people in file or
        abreast (the two rules above). :meth:`SceneMatch.contradicted` measures the share
        of each radar's samples that the pose puts where the other radar looks, in no
        shadow of a nearer person, and the other did not see; and the same under the
        look-alike shift either way. A look-alike left with less than
        ``contradiction_refutes`` times the pose's share refutes the pose (refused); a
        pose left with at most ``max_contradicted`` and at most ``contradiction_confirms``
        times its look-alike's is confirmed, and is no longer ambiguous. None: no such
        rule.
    max_unseen (0.35): consensus: a pose (or runner-up) that leaves more than this share
        of what each radar should see of the other's tracks unseen
        (:meth:`SceneMatch.contradicted`) puts the radars' views on top of each other
        while their tracks disagree, and is refused. True poses on *tune* leave at most
        0.29 in 99 % of edges (docs/methodology.md). None: no such check.
    systematic_std_m (0.05), systematic_std_deg (0.7): errors that more trajectory samples
        do not average out (the range bias's uncertainty, the body-surface model, a clock
        offset left in, people's lanes mixed up by a few centimetres), added to every
        placement's covariance (x and y, theta) as independent terms. Chosen on the
        protocol's tune split so that about 95 % of placements that are not gross failures
        lie within 3 of their stated stds (docs/methodology.md).
    """

    method: str = "consensus"
    masking: bool = True
    slot_s: float | None = None
    max_pairs: int = 5
    min_overlap_s: float = 3.0
    max_rms_m: float = 0.35
    inlier_rms_m: float = 0.25
    max_hypotheses: int = 40
    estimate_range_bias: bool = True
    range_bias_prior_m: float | None = 0.08
    range_bias_prior_std_m: float = 0.02
    estimate_clock: bool = False
    clock_search_s: float = 0.25
    min_total_overlap_s: float = 5.0
    min_pairs: int = 1
    max_position_std_m: float = 0.15
    max_theta_std_deg: float = 2.0
    residual_correlation_s: float = 1.0
    check_sufficiency: bool = True
    max_alternatives: int = 2
    alternative_ratio: float = 0.5
    max_ambiguity: float | None = 0.8
    match_margin: float | None = 0.1
    match_gate_m: float = 0.5
    max_lookalike: float | None = 0.4
    lookalike_excess: float | None = None
    lookalike_refuses: bool = False
    contradiction_confirms: float | None = 0.35
    max_contradicted: float = 0.2
    contradiction_refutes: float | None = 0.7
    max_unseen: float | None = 0.35
    systematic_std_m: float = 0.05
    systematic_std_deg: float = 0.7

    def __post_init__(self) -> None:
        if self.method not in ("consensus", "paper"):
            raise ValueError("method must be 'consensus' or 'paper'")
        if not 1 <= self.max_pairs <= 12:
            raise ValueError("max_pairs must be between 1 and 12")
        if self.min_pairs < 1:
            raise ValueError("min_pairs must be at least 1")


@dataclass(frozen=True)
class PairResult:
    """Pose of radar ``other`` in the frame of radar ``reference``, and how good it is.

    status is "ok", or "insufficient" / "no-overlap" with ``reason`` saying why; for those
    ``pose`` is None.
    """

    reference: str
    other: str
    status: str
    reason: str = ""
    pose: Pose2D | None = None
    cov: np.ndarray | None = None  # 3x3 covariance of (x_m, y_m, theta_rad)
    n_pairs: int = 0
    n_points: int = 0
    overlap_s: float = 0.0
    rms_m: float = float("nan")
    range_bias_m: float = 0.0
    clock_offset_s: float = 0.0
    clock_gain_m: float = 0.0  # RMS improvement the clock offset brings
    pairs: tuple[tuple[str, str, float, float], ...] = ()  # (ref label, other label, s, rms)
    candidates: int = 0
    info: dict = field(default_factory=dict)
    #: runner-up poses from other trajectory associations nearly as well supported (e.g. a
    #: shift by one person along people walking in file): the network solve may pick one
    alternatives: tuple[PairResult, ...] = ()

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def paper_cost(K: int, slot_s: float, tau_s: float, xi_m: float) -> float:
    """The paper's Eq. (2): ``A = -ln(K T_c) / (1 + tau) / (1 + xi)``."""
    return -np.log(max(K * slot_s, 1e-9)) / (1.0 + tau_s) / (1.0 + xi_m)


def _stack(
    cands: list[Candidate], ref: list[Trajectory], oth: list[Trajectory]
) -> tuple[np.ndarray, np.ndarray]:
    p = np.vstack([oth[c.j].xy_m[c.k_other] for c in cands])
    q = np.vstack([ref[c.i].xy_m[c.k_ref] for c in cands])
    return p, q


def _biased(p: np.ndarray, b: float) -> np.ndarray:
    """Points moved ``b`` farther from their radar (``p``: (..., 2))."""
    if b == 0.0:
        return p
    return p + b * p / np.maximum(np.linalg.norm(p, axis=-1, keepdims=True), 1e-9)


def _select_paper(
    cands: list[Candidate], ref, oth, cfg: CalibrationConfig, slot_s: float
) -> list[Candidate]:
    if not cands:
        return []
    n1, ns = len(ref), len(oth)
    C = np.full((n1, ns), 1e6)
    by = {}
    for c in cands:
        C[c.i, c.j] = paper_cost(c.K, slot_s, c.tau_s, c.xi_m)
        by[(c.i, c.j)] = c
    rows, cols = linear_sum_assignment(C)
    chosen = [by[(r, k)] for r, k in zip(rows, cols, strict=True) if (r, k) in by]
    accepted = [c for c in chosen if c.rms_m <= cfg.max_rms_m and c.tau_s <= slot_s]
    accepted.sort(key=lambda c: paper_cost(c.K, slot_s, c.tau_s, c.xi_m))
    accepted = accepted[: cfg.max_pairs]
    if not cfg.masking or len(accepted) <= 1:
        return accepted
    best, best_cost = accepted, np.inf
    for r in range(1, len(accepted) + 1):
        for sub in itertools.combinations(accepted, r):
            p, q = _stack(list(sub), ref, oth)
            R, t = fit_rigid(p, q)
            xi = float(residuals(p, q, R, t).sum())
            tau = float(np.average([c.tau_s for c in sub], weights=[c.K for c in sub]))
            cost = paper_cost(len(p), slot_s, tau, xi)
            if cost < best_cost:
                best, best_cost = list(sub), cost
    return best


def _pose_cov(
    p: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    w: np.ndarray,
    overlap_s: float,
    corr_s: float,
) -> np.ndarray:
    """Gauss-Newton covariance of ``(x, y, theta, clock)`` of the fit ``q ≈ R p(t - c) + t``.

    ``v`` (k, 2) are the other radar's velocities at the samples (the clock offset's column
    is ``-R v``), ``w`` the fit's weights. The residual variance comes from the fit, and the
    information is scaled to one independent sample per ``corr_s`` seconds of overlap, since
    tracker residuals are correlated in time.
    """
    pr = p @ R.T
    J = np.zeros((2 * len(p), 4))
    J[0::2, 0] = 1.0
    J[1::2, 1] = 1.0
    J[0::2, 2] = -pr[:, 1]
    J[1::2, 2] = pr[:, 0]
    vr = v @ R.T
    J[0::2, 3] = -vr[:, 0]
    J[1::2, 3] = -vr[:, 1]
    ww = np.repeat(w / w.mean(), 2)
    r = (pr + t - q).ravel()
    s2 = float((ww * r) @ r) / max(len(r) - 4, 1)
    inflate = max(len(p) / max(overlap_s / corr_s, 1.0), 1.0)
    A = J.T @ (ww[:, None] * J)
    # a tiny ridge instead of a pseudo-inverse: an unconstrained direction (a shift along a
    # single straight walk is the same as a clock offset) must show as a huge variance
    A = A + 1e-12 * np.trace(A) * np.eye(4)
    return np.linalg.inv(A) * s2 * inflate


def calibrate_pair(
    reference: str,
    other: str,
    ref: list[Trajectory],
    oth: list[Trajectory],
    cfg: CalibrationConfig,
    slot_s: float,
    match: SceneMatch | None = None,
) -> PairResult:
    """Pose of radar ``other`` in the frame of ``reference`` from their trajectories
    (``match``: a :class:`SceneMatch` holding both radars' trajectories, to share its
    search trees between pairs; built here when None)."""
    base = {"reference": reference, "other": other}
    if not ref or not oth:
        who = reference if not ref else other
        return PairResult(
            **base, status="insufficient", reason=f"radar {who} has no usable trajectory"
        )
    cands = candidates(ref, oth, slot_s, cfg.min_overlap_s)
    if not cands:
        return PairResult(
            **base,
            status="no-overlap",
            reason=f"no trajectory pair overlaps in time for {cfg.min_overlap_s:g} s",
        )
    S = stack_candidates(cands, ref, oth, to_ref_time=cfg.method == "consensus")
    alternatives: list[np.ndarray] = []
    ambiguity = 0.0
    scores: list[float] = []
    if cfg.method == "consensus":
        found = _select_consensus(cands, S, cfg)
        if found:
            found = _with_symmetric(found, S, ref, oth, cfg, slot_s)
        # two radars cannot stand at one place: such a transform is no answer
        if match is None:
            match = SceneMatch({reference: ref, other: oth}, slot_s, cfg.match_gate_m)
        near = [match.too_close(f[2], f[3]) for f in found]
        if found and all(near):
            return PairResult(
                **base,
                status="insufficient",
                candidates=len(cands),
                reason=f"the best pose of {other} is impossible: {near[0]}",
            )
        found = [f for f, w in zip(found, near, strict=True) if not w]
        top = [
            f
            for f in found[: 1 + cfg.max_alternatives]
            if f[1] >= cfg.alternative_ratio * found[0][1]
        ]
        if len(top) > 1:
            # a runner-up goes first where the best would put one radar's tracks behind the
            # other, and it would not (a prior, not a proof: radars on tripods have people
            # behind them, so a best without a plausible runner-up is kept)
            behind = [match.behind_reason(reference, other, f[2], f[3]) for f in top]
            k = next((k for k, w in enumerate(behind) if not w), 0)
            if behind[0] and k:
                top.insert(0, top.pop(k))
        if len(top) > 1 and cfg.match_margin is not None:
            # runner-up transforms pair about as many trajectory samples (symmetric walks,
            # people in file): one that matches clearly more of all samples goes first
            scores = [float(match.matched(reference, other, f[2], f[3])) for f in top]
            k = int(np.argmax(scores))
            if k and scores[k] > (1.0 + cfg.match_margin) * scores[0]:
                top.insert(0, top.pop(k))
                scores.insert(0, scores.pop(k))
        # the runner-up's consensus score against the best's: when the two measures
        # disagree the pair stays as ambiguous as the consensus found it
        if len(found) > 1 and found[0][1] > 0:
            ambiguity = found[1][1] / found[0][1]
        mask = top[0][0] if top else np.zeros(len(S.p), dtype=bool)
        # the runner-ups are kept for the network solve to choose among
        alternatives = [f[0] for f in top[1:]]
    else:
        chosen = {id(c) for c in _select_paper(cands, ref, oth, cfg, slot_s)}
        mask = np.isin(S.c, [n for n, c in enumerate(cands) if id(c) in chosen])
    res = _finish(base, cands, S, mask, cfg, slot_s, ref, oth)
    if res.ok and alternatives:
        alts = [_finish(base, cands, S, m, cfg, slot_s, ref, oth) for m in alternatives]
        for x, sc in zip(alts, scores[1:], strict=False):
            x.info["matched_samples"] = sc
        # a runner-up whose own fit lands where no cycle could tell it from the best is the
        # same answer from a slightly different set of samples, not a second explanation
        same = [f for f, x in zip(top[1:], alts, strict=True) if x.ok and _indistinct(x, res)]
        if same:
            rest = sorted((f[1] for f in found if not any(f is g for g in same)), reverse=True)
            ambiguity = rest[1] / rest[0] if len(rest) > 1 and rest[0] > 0 else 0.0
        res = replace(res, alternatives=tuple(x for x in alts if x.ok))
    shifted = None  # the look-alike shift, when the pose is ambiguous for it
    consensus_ambiguity = ambiguity
    if res.ok and cfg.method == "consensus":
        # people in file: the pose is known only up to a shift along their path
        # (``match`` was built above: the consensus branch always builds it)
        fa, fb = match.followers(reference), match.followers(other)
        if any(x in fa or y in fb for x, y, *_ in res.pairs):
            ambiguity = 1.0
            res.info["ambiguous"] = (
                "people walk in file along one path, and a pose shifted along it by one of "
                "them explains the trajectories as well"
            )
    if res.ok and cfg.method == "consensus" and cfg.max_lookalike is not None:
        ratio, d, explained = match.lookalike(reference, other, res.pose.R, res.pose.t)
        res.info["lookalike"] = ratio
        res.info["lookalike_explained"] = explained
        excess = cfg.lookalike_excess is None or ratio >= explained + cfg.lookalike_excess
        if cfg.check_sufficiency and ratio >= cfg.max_lookalike and excess:
            why = (
                f"the pose shifted by ({d[0]:+.1f}, {d[1]:+.1f}) m pairs {100 * ratio:.0f} % "
                "as many same-time samples as the pose itself: people walking in file or "
                "abreast, each of whom the shift pairs with a neighbour, and the walk cannot "
                "tell which pose is true"
            )
            if cfg.lookalike_refuses:
                return _refused(res, why)
            ambiguity = 1.0
            res.info["ambiguous"] = why
        if "ambiguous" in res.info and ratio > 0:
            shifted = d
            # in ``reference``'s frame: the network tells whose ambiguities are one
            res.info["lookalike_shift"] = (float(d[0]), float(d[1]))
    if shifted is not None and cfg.check_sufficiency:
        # negative information: what each radar should have seen under the pose and under
        # its look-alike (the shift either way), and did not
        own, best = _contradictions(match, reference, other, res.pose, shifted)
        res.info["contradicted"] = own
        if best is not None:
            res.info["lookalike_contradicted"] = best
            if cfg.contradiction_refutes is not None and best < cfg.contradiction_refutes * own:
                return _refused(
                    res,
                    f"the pose leaves {100 * own:.0f} % of what each radar should see of the "
                    f"other's tracks unseen, and the pose shifted by ({shifted[0]:+.1f}, "
                    f"{shifted[1]:+.1f}) m only {100 * best:.0f} %: the pose is a look-alike "
                    "of people walking in file or abreast",
                )
            if (
                cfg.contradiction_confirms is not None
                and np.abs(shifted).max() >= CONFIRMABLE_SHIFT_M
                and own <= cfg.max_contradicted
                and own <= cfg.contradiction_confirms * best
            ):
                # the other radar sees nobody where the look-alike puts the file's head,
                # tail and turns: the walk does tell which pose is true
                res.info["confirmed"] = res.info.pop("ambiguous")
                ambiguity = consensus_ambiguity
    if (
        res.ok
        and cfg.method == "consensus"
        and cfg.max_unseen is not None
        and cfg.check_sufficiency
    ):
        # the two radars' views overlap under the pose, and what one sees the other does not
        own = res.info.get("contradicted")
        if own is None:
            own = res.info["contradicted"] = match.contradicted(
                reference, other, res.pose.R, res.pose.t
            ).share
        if own > cfg.max_unseen:
            return _refused(
                res,
                f"the pose leaves {100 * own:.0f} % of what each radar should see of the "
                f"other's tracks unseen (at most {100 * cfg.max_unseen:.0f} %): it puts their "
                "views on top of each other where their tracks disagree",
            )
    if res.ok and res.alternatives:
        res = replace(res, alternatives=_checked_runner_ups(res, match, cfg))
    res.info["ambiguity"] = ambiguity
    if scores:
        res.info["matched_samples"] = scores[0]
    return res


#: Negative information confirms a pose against look-alikes shifted at least this far (m, on
#: one axis): along a file (people 1.1 m apart) the head, the tail and the turns of the
#: walk fall where the other radar sees nobody. Against a row abreast (0.7 m apart) it does
#: not: on *tune* the poses it would confirm there are as often blends of two associations,
#: turned by 5-10 deg, as true (docs/methodology.md).
CONFIRMABLE_SHIFT_M = 0.9


def _refused(res: PairResult, why: str) -> PairResult:
    """``res`` refused: no pose, no runner-ups, the reason ``why``."""
    return replace(res, status="insufficient", pose=None, cov=None, alternatives=(), reason=why)


def _contradictions(
    match: SceneMatch, a: str, b: str, pose: Pose2D, shift: np.ndarray
) -> tuple[float, float | None]:
    """:meth:`SceneMatch.contradicted`'s share under ``pose`` and the least under ``pose``
    shifted by ``shift`` either way (None when both shifts take most samples out of the
    other radar's view: a shift that does is not contradicted by it)."""
    R, t = pose.R, pose.t
    own = match.contradicted(a, b, R, t)
    alts = [match.contradicted(a, b, R, t + k * shift) for k in (1.0, -1.0)]
    alts = [c.share for c in alts if c.expected >= 0.5 * own.expected]
    return own.share, (min(alts) if alts else None)


def _checked_runner_ups(
    res: PairResult, match: SceneMatch, cfg: CalibrationConfig
) -> tuple[PairResult, ...]:
    """The runner-ups of ``res`` held to the tests its best pose passed (the network solve
    would otherwise take one, unchecked, where the best is inconsistent with the other
    radars): at most ``max_unseen`` left unseen, and not refuted by their own look-alike."""
    a, b = res.reference, res.other
    capped = cfg.method == "consensus" and cfg.max_unseen is not None and cfg.check_sufficiency
    keep = []
    for x in res.alternatives:
        if capped and match.contradicted(a, b, x.pose.R, x.pose.t).share > cfg.max_unseen:
            continue
        if cfg.contradiction_refutes is not None and cfg.max_lookalike is not None:
            ratio, d, _ = match.lookalike(a, b, x.pose.R, x.pose.t)
            if ratio >= cfg.max_lookalike:
                own, best = _contradictions(match, a, b, x.pose, d)
                if best is not None and best < cfg.contradiction_refutes * own:
                    continue
        keep.append(x)
    return tuple(keep)


def _indistinct(a: PairResult, b: PairResult) -> bool:
    """Whether the network's cycle check could not tell pose ``a`` from pose ``b``: their
    difference inside its gate on both covariances plus its floor for systematic errors."""
    from oracle_radar.calibration.network import EDGE_GATE, GROUP_FLOOR, _err

    r = _err(a.pose, Pose2D(), b.pose)
    return bool(r @ np.linalg.solve(a.cov + b.cov + GROUP_FLOOR, r) <= EDGE_GATE)


def _finish(
    base: dict,
    cands: list[Candidate],
    S: Stacked,
    mask: np.ndarray,
    cfg: CalibrationConfig,
    slot_s: float,
    ref: list[Trajectory],
    oth: list[Trajectory],
) -> PairResult:
    """The pose, its covariance and the checks of one choice of samples."""
    if mask.sum() < 5:
        return PairResult(
            **base,
            status="insufficient",
            candidates=len(cands),
            reason=f"no trajectory pair fits within {cfg.max_rms_m:g} m RMS",
        )

    def fit(clock_s: float):
        p = S.p[mask] - clock_s * S.v[mask]  # the other radar's samples, clock-corrected
        if cfg.method == "consensus":
            return robust_fit(
                p,
                S.q[mask],
                S.w[mask],
                with_bias=cfg.estimate_range_bias,
                bias_prior=_bias_prior(cfg),
            )
        R, t = fit_rigid(p, S.q[mask])
        return R, t, 0.0, np.ones(len(p))

    R, t, b, w = fit(0.0)
    clock, gain = _scan_clock(S, mask, w, b, cfg)
    shift = clock if cfg.estimate_clock else 0.0
    if shift:
        R, t, b, w = fit(shift)
    p = S.p[mask] - shift * S.v[mask]
    q = S.q[mask]
    r = bias_residuals(p, q, R, t, b)
    rms_m = float(np.sqrt(np.average(r**2, weights=w)))
    overlap = float(mask.sum() * slot_s)
    cov4 = _pose_cov(
        _biased(p, b), _biased(q, b), S.v[mask], R, t, w, overlap, cfg.residual_correlation_s
    )
    pos_std = float(np.sqrt(max(np.linalg.eigvalsh(cov4[:2, :2]).max(), 0.0)))
    th_std = float(np.degrees(np.sqrt(max(cov4[2, 2], 0.0))))
    used = np.bincount(S.c[mask], minlength=len(cands))
    pairs = tuple(
        (ref[c.i].label, oth[c.j].label, round(used[n] * slot_s, 3), round(c.rms_m, 4))
        for n, c in enumerate(cands)
        if used[n] >= 0.5 * c.K
    )
    common = dict(
        **base,
        n_pairs=len(pairs),
        n_points=int(mask.sum()),
        overlap_s=overlap,
        rms_m=rms_m,
        range_bias_m=b,
        clock_offset_s=clock,
        clock_gain_m=gain,
        pairs=pairs,
        candidates=len(cands),
        info={
            "position_std_m": pos_std,
            "theta_std_deg": th_std,
            "clock_std_s": float(np.sqrt(max(cov4[3, 3], 0.0))),
            "clock_applied": bool(shift),
        },
    )
    if cfg.check_sufficiency:
        if len(pairs) < cfg.min_pairs:
            return PairResult(
                **common,
                status="insufficient",
                reason=f"only {len(pairs)} trajectory pair{'s' * (len(pairs) != 1)} "
                f"(need {cfg.min_pairs}: nothing else checks the association)",
            )
        if overlap < cfg.min_total_overlap_s:
            return PairResult(
                **common,
                status="insufficient",
                reason=f"only {overlap:.1f} s of consistent overlap "
                f"(need {cfg.min_total_overlap_s:g} s)",
            )
        if pos_std > cfg.max_position_std_m or th_std > cfg.max_theta_std_deg:
            return PairResult(
                **common,
                status="insufficient",
                reason=f"the shared trajectories do not constrain the pose "
                f"(std {pos_std:.2f} m, {th_std:.1f} deg; e.g. a single "
                "straight walk, where a clock offset and a shift along it "
                "look the same)",
            )
    return PairResult(**common, status="ok", pose=Pose2D.from_matrix(R, t), cov=cov4[:3, :3])


def _scan_clock(
    S: Stacked, mask: np.ndarray, w: np.ndarray, b: float, cfg: CalibrationConfig
) -> tuple[float, float]:
    """The other radar's clock offset (s) that minimises the weighted RMS residual of the
    chosen samples, each moved back along its velocity (``p(t - c) ≈ p(t) - c v``), with the
    final fit's weights ``w`` and range bias ``b`` held fixed: a coarse scan over
    ``+- clock_search_s`` in 50 ms steps, a fine one in 5 ms steps around its best, and a
    parabola through the best three; and the RMS gain over no offset (m)."""
    q = _biased(S.q[mask], b)
    p0, v = S.p[mask], S.v[mask]
    ws = float(w.sum())

    def rms(c: np.ndarray) -> np.ndarray:  # one rigid fit per offset, all at once
        p = _biased(p0[None] - np.asarray(c, dtype=float)[:, None, None] * v[None], b)
        return np.sqrt(kabsch_sse(p, q, w) / ws)

    coarse = np.arange(-cfg.clock_search_s, cfg.clock_search_s + 1e-9, 0.05)
    c0 = float(coarse[int(np.argmin(rms(coarse)))])
    step = 0.005
    fine = c0 + step * np.arange(-5, 6)
    errs = rms(fine)
    k = int(np.argmin(errs))
    best = float(fine[k])
    if 0 < k < len(fine) - 1:
        a, b0, c = errs[k - 1], errs[k], errs[k + 1]
        den = a - 2 * b0 + c
        if den > 0:
            best += 0.5 * (a - c) / den * step
    return best, float(max(rms([0.0])[0] - errs[k], 0.0))
