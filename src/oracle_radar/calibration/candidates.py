"""The candidate stage of pairwise calibration, shared by both methods: every trajectory
pair of two radars with enough time-aligned overlap, each with its own rigid fit
(:class:`Candidate`), and all candidates' aligned samples stacked for the selection that
follows (:class:`Stacked`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from oracle_radar.calibration.align import align_times
from oracle_radar.calibration.rigid import fit_rigid, residuals, unit_vectors
from oracle_radar.calibration.trajectories import Trajectory


@dataclass(frozen=True, eq=False)
class Candidate:
    """One time-aligned trajectory pair and its own rigid fit."""

    i: int  # index into the reference radar's trajectories
    j: int  # index into the other radar's trajectories
    k_ref: np.ndarray
    k_other: np.ndarray
    tau_s: float
    R: np.ndarray
    t: np.ndarray
    xi_m: float  # sum of residual norms (the paper's xi)
    rms_m: float
    overlap_s: float  # K * T_c

    @property
    def K(self) -> int:
        return len(self.k_ref)


def candidates(
    ref: list[Trajectory],
    oth: list[Trajectory],
    slot_s: float,
    min_overlap_s: float,
    shift_s: float = 0.0,
) -> list[Candidate]:
    """Every trajectory pair with at least ``min_overlap_s`` of aligned overlap."""
    out = []
    for i, a in enumerate(ref):
        for j, b in enumerate(oth):
            if a.t_s[-1] < b.t_s[0] - shift_s or b.t_s[-1] - shift_s < a.t_s[0]:
                continue
            kr, ko, tau = align_times(a.t_s, b.t_s, slot_s, shift_s)
            if len(kr) * slot_s < min_overlap_s or len(kr) < 5:
                continue
            p, q = b.xy_m[ko], a.xy_m[kr]
            R, t = fit_rigid(p, q)
            res = residuals(p, q, R, t)
            out.append(
                Candidate(
                    i,
                    j,
                    kr,
                    ko,
                    tau,
                    R,
                    t,
                    float(res.sum()),
                    float(np.sqrt(np.mean(res**2))),
                    len(kr) * slot_s,
                )
            )
    return out


@dataclass(frozen=True, eq=False)
class Stacked:
    """All candidates' aligned samples stacked: other-radar points ``p``, reference points
    ``q``, other-radar velocities ``v``, prior weights ``w`` (from both tracks' variances),
    candidate index ``c`` and sample keys ``kr``/``ko`` (each reference sample and each
    other-radar sample may be used once); ``up``/``uq``: the points' unit vectors."""

    p: np.ndarray
    q: np.ndarray
    v: np.ndarray
    w: np.ndarray
    c: np.ndarray
    kr: np.ndarray
    ko: np.ndarray
    up: np.ndarray = field(init=False)
    uq: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "up", unit_vectors(self.p))
        object.__setattr__(self, "uq", unit_vectors(self.q))


def stack_candidates(
    cands: list[Candidate], ref: list[Trajectory], oth: list[Trajectory], to_ref_time: bool = True
) -> Stacked:
    """The samples of all candidate pairs, stacked. With ``to_ref_time`` the other radar's
    samples are moved to their reference samples' times with their velocity (the paper's
    nearest-in-time pairing does not)."""
    P, Q, V, W, C, KR, KO = [], [], [], [], [], [], []
    offs_r = np.cumsum([0] + [len(tr.t_s) for tr in ref])
    offs_o = np.cumsum([0] + [len(tr.t_s) for tr in oth])
    vel = {}
    for n, c in enumerate(cands):
        a, b = ref[c.i], oth[c.j]
        if c.j not in vel:
            vel[c.j] = b.velocity()
        # the other radar's sample moved to the reference sample's time: two radars' frames
        # keep a constant phase, so nearest-in-time pairs are off by one constant lag (up to
        # half a frame) that would act as a clock offset
        v = vel[c.j][c.k_other]
        dt = a.t_s[c.k_ref] - b.t_s[c.k_other] if to_ref_time else np.zeros(c.K)
        P.append(b.xy_m[c.k_other] + v * dt[:, None])
        Q.append(a.xy_m[c.k_ref])
        V.append(v)
        W.append(1.0 / (a.variance()[c.k_ref] + b.variance()[c.k_other] + 1e-4))
        C.append(np.full(c.K, n))
        KR.append(offs_r[c.i] + c.k_ref)
        KO.append(offs_o[c.j] + c.k_other)
    cat = np.concatenate
    return Stacked(np.vstack(P), np.vstack(Q), np.vstack(V), cat(W), cat(C), cat(KR), cat(KO))
