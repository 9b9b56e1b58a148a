"""The consensus method's selection (``CalibrationConfig.method="consensus"``, the
default; :mod:`~oracle_radar.calibration.pairwise` has the method's outline): each
acceptable candidate pair proposes a transform, the samples of every candidate it explains
are collected and refitted, and the transforms are ranked by a soft count of the samples
they explain; runner-ups from the symmetries of either radar's own scene are added."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from oracle_radar.calibration.candidates import Candidate, Stacked, candidates
from oracle_radar.calibration.kernels import best_per_key
from oracle_radar.calibration.rigid import bias_residuals, fit_rigid, fit_rigid_with_range_bias
from oracle_radar.calibration.trajectories import Trajectory

if TYPE_CHECKING:
    from oracle_radar.calibration.pairwise import CalibrationConfig


def _unique_best(keys: np.ndarray, r: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Among masked samples, keep per key only the one of least residual (the first on a
    tie)."""
    if not mask.any():
        return np.zeros_like(mask)
    return best_per_key(keys, r, mask, int(keys.max()) + 1)


def _inliers(S: Stacked, R: np.ndarray, t: np.ndarray, b: float, gate_m: float) -> np.ndarray:
    r = bias_residuals(S.p, S.q, R, t, b, S.up, S.uq)
    m = _unique_best(S.kr, r, r <= gate_m)
    return _unique_best(S.ko, r, m)


def _select_consensus(
    cands: list[Candidate], S: Stacked, cfg: CalibrationConfig
) -> list[tuple[np.ndarray, float, np.ndarray, np.ndarray]]:
    """Masks of the stacked samples explained by the best transforms, best first: each
    ``(mask, score, R, t)``, one per distinct transform (0.3 m or 5 deg apart)."""
    good = [n for n, c in enumerate(cands) if c.rms_m <= cfg.max_rms_m]
    found: list[tuple[np.ndarray, float, np.ndarray, np.ndarray]] = []
    good.sort(key=lambda n: -cands[n].overlap_s / (1.0 + cands[n].rms_m / 0.1))
    for n in good[: cfg.max_hypotheses]:
        m = S.c == n
        for _ in range(3):  # propose, collect inliers, refit on them, collect again
            if cfg.estimate_range_bias:
                R, t, b = fit_rigid_with_range_bias(
                    S.p[m], S.q[m], S.w[m], up=S.up[m], uq=S.uq[m], **_bias_prior(cfg)
                )
            else:
                (R, t), b = fit_rigid(S.p[m], S.q[m], S.w[m]), 0.0
            new = _inliers(S, R, t, b, cfg.inlier_rms_m)
            if new.sum() < 5 or np.array_equal(new, m):
                break
            m = new
        # soft score: inliers count by how well they fit (Tukey's biweight kernel), so of two
        # transforms that explain as many samples (mirror-symmetric walkers, people walking
        # in file) the one that fits them closer wins
        r = bias_residuals(S.p[m], S.q[m], R, t, b, S.up[m], S.uq[m])
        score = float(np.sum((1.0 - (r / cfg.inlier_rms_m) ** 2).clip(0.0) ** 2))
        same = next((k for k, f in enumerate(found) if _same_transform(f[2], f[3], R, t)), None)
        if same is None:
            found.append((m, score, R, t))
        elif score > found[same][1]:
            found[same] = (m, score, R, t)
    found.sort(key=lambda f: -f[1])
    return found


def self_congruences(
    trajs: list[Trajectory], slot_s: float, cfg: CalibrationConfig
) -> list[tuple[np.ndarray, np.ndarray]]:
    """The rigid motions ``(R, t)`` that carry one of a radar's trajectories onto another
    of its own at the same times, within ``max_rms_m`` over ``min_overlap_s`` (other than
    the identity): symmetries of the scene it sees (people walking abreast: a shift by the
    lanes' spacing; two people walking towards each other at one pace: half a turn). A
    pose found from such a scene is only known up to them."""
    out: list[tuple[np.ndarray, np.ndarray]] = []
    for c in candidates(trajs, trajs, slot_s, cfg.min_overlap_s):
        if c.i == c.j or c.rms_m > cfg.max_rms_m:
            continue
        if _same_transform(c.R, c.t, np.eye(2), np.zeros(2)):
            continue  # one person tracked twice
        if not any(_same_transform(c.R, c.t, R, t) for R, t in out):
            out.append((c.R, c.t))
    return out


def _score(S: Stacked, R: np.ndarray, t: np.ndarray, b: float, cfg: CalibrationConfig):
    """The consensus stage's soft score of the transform ``(R, t)`` (range bias ``b``) and
    the samples it explains."""
    m = _inliers(S, R, t, b, cfg.inlier_rms_m)
    r = bias_residuals(S.p[m], S.q[m], R, t, b, S.up[m], S.uq[m])
    return float(np.sum((1.0 - (r / cfg.inlier_rms_m) ** 2).clip(0.0) ** 2)), m


def _with_symmetric(found, S: Stacked, ref, oth, cfg: CalibrationConfig, slot_s: float):
    """The consensus transforms with, added, the best one composed with each symmetry of
    either radar's scene (:func:`self_congruences`): ``x_a = S_a T x_b`` and ``x_a = T S_b
    x_b`` explain the tracks about as well as ``T`` when the scene is symmetric, and the
    trajectory pairs the consensus proposed may never have tried them (radars facing each
    other across two people who walk towards each other at one pace). Each is refitted on
    the samples it explains and scored as the consensus scores."""
    _, _, R0, t0 = found[0]
    sym = [(Ra @ R0, Ra @ t0 + ta) for Ra, ta in self_congruences(ref, slot_s, cfg)]
    sym += [(R0 @ Rb, R0 @ tb + t0) for Rb, tb in self_congruences(oth, slot_s, cfg)]
    out = list(found)
    b = cfg.range_bias_prior_m or 0.0 if cfg.estimate_range_bias else 0.0
    for R, t in sym:
        if any(_same_transform(f[2], f[3], R, t) for f in out):
            continue
        _, m = _score(S, R, t, b, cfg)
        if m.sum() < 5:
            continue
        R, t = fit_rigid(S.p[m], S.q[m], S.w[m])
        score, m = _score(S, R, t, b, cfg)
        if m.sum() >= 5 and not any(_same_transform(f[2], f[3], R, t) for f in out):
            out.append((m, score, R, t))
    out.sort(key=lambda f: -f[1])
    return out


def _bias_prior(cfg: CalibrationConfig) -> dict[str, float]:
    """The range-bias prior of :func:`fit_rigid_with_range_bias` (samples are correlated over
    ``residual_correlation_s``)."""
    if cfg.range_bias_prior_m is None:
        return {}
    return {
        "prior_m": cfg.range_bias_prior_m,
        "prior_std_m": cfg.range_bias_prior_std_m,
        "samples_per_independent": max(cfg.residual_correlation_s / (cfg.slot_s or 1 / 15), 1.0),
    }


def _same_transform(Ra, ta, Rb, tb, pos_m: float = 0.3, ang_deg: float = 5.0) -> bool:
    ang = abs(np.degrees(np.arctan2(Ra[1, 0], Ra[0, 0]) - np.arctan2(Rb[1, 0], Rb[0, 0])))
    ang = min(ang % 360.0, 360.0 - ang % 360.0)
    return bool(np.linalg.norm(ta - tb) < pos_m and ang < ang_deg)
