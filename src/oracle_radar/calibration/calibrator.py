"""``Calibrator``: self-calibration of a whole radar network, scikit-learn style.

``Calibrator(reference="r1").fit(recording).poses_`` returns every radar's pose in the frame
of the reference radar. Internally: per-radar tracking of point-only recordings, trajectory
extraction, a pairwise calibration of every radar pair that shares people, and a joint
least-squares solve over the graph of pairs, so that a radar that never sees the same
people as the reference is still placed through the radars it does overlap with.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from oracle_radar.calibration.pairwise import CalibrationConfig, PairResult, calibrate_pair
from oracle_radar.calibration.scene import SceneMatch
from oracle_radar.calibration.trajectories import Trajectory, extract_trajectories
from oracle_radar.io.poses import PoseSet
from oracle_radar.io.recording import RadarMessage, iter_recording, median_frame_period
from oracle_radar.sensor.tracker import TrackerConfig, track_messages


class CalibrationError(ValueError):
    """The data cannot support a calibration (says why)."""


#: A radar is reported as mirrored when its trajectories with x flipped are matched by at
#: least this many times the points its trajectories are matched by as they are...
MIRROR_RATIO = 2.0
#: ...and by at least this many points.
MIRROR_MIN_POINTS = 100


def mirror_x(t: Trajectory) -> Trajectory:
    """A trajectory as a radar whose x axis points the other way would report it."""
    flip = np.array([-1.0, 1.0])
    v = None if t.v_mps is None else t.v_mps * flip
    return replace(t, xy_m=t.xy_m * flip, v_mps=v)


@dataclass
class Calibrator:
    """Self-calibrate a radar network from people's trajectories.

    Parameters
    ----------
    reference : the radar whose frame the poses are given in (default: the first radar of
        the data, in order of appearance).
    radars : restrict to these radars (default: all).
    config : :class:`CalibrationConfig` (method, masking, thresholds, clock estimation).
    tracker : settings of the per-radar tracker, for recordings with points only.
    keep_static : keep the zero-doppler points of radars whose points are mostly at zero
        doppler (by default their zero-doppler bin is dropped before tracking:
        :func:`~oracle_radar.sensor.tracker.track_messages`).
    all_pairs : calibrate every radar pair, not only pairs with the reference, and solve the
        network jointly (True), or place each radar only against the reference (False, the
        paper's procedure).
    check_mirror : also calibrate each radar's trajectories with x flipped against the
        others, and report the radars that those match far better (:data:`MIRROR_RATIO`,
        :data:`MIRROR_MIN_POINTS`): a radar whose x axis points the other way (a module's
        convention, a board mounted upside down) has trajectories that are mirror images,
        which a rigid fit cannot map, yet straight stretches of walk fit either way, so such
        a radar is otherwise placed wrong without any sign (``oracle bench mirror``: 3.4 m
        off in the median, with a fit residual about that of the other radars). It costs a
        second round of pair calibrations.

    Learned attributes
    ------------------
    poses_ : PoseSet in the reference frame (reachable radars only).
    covariances_ : radar -> 3x3 covariance of (x_m, y_m, theta_rad).
    pairs_ : every pairwise result.
    dropped_pairs_ : pairwise results the network solve found inconsistent and dropped.
    unreachable_ : radar -> reason, for radars that could not be placed.
    mirrored_ : with ``check_mirror``, radar -> (points matched as it is, points matched
        with x flipped), for the radars that look mirrored.
    slot_s_ : the time-alignment tolerance used (T_c).
    static_dropped_ : radar -> its share of zero-doppler points, for the radars whose
        zero-doppler bin was dropped before tracking.
    trajectories_ : radar -> its trajectory pieces.
    """

    reference: str | None = None
    radars: list[str] | None = None
    config: CalibrationConfig = field(default_factory=CalibrationConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    keep_static: bool = False
    all_pairs: bool = True
    check_mirror: bool = False

    def fit(
        self, data: str | Path | Iterable[RadarMessage] | dict[str, list[Trajectory]]
    ) -> Calibrator:
        self.static_dropped_ = {}
        if isinstance(data, dict):
            trajs = data
            order = list(trajs)
            slot = self.config.slot_s or 1.0 / 15.0
        else:
            msgs = (
                iter_recording(data, radars=self.radars)
                if isinstance(data, str | Path)
                else (m for m in data if self.radars is None or m.radar in self.radars)
            )
            msgs = list(
                track_messages(
                    msgs,
                    self.tracker,
                    keep_static=self.keep_static,
                    dropped_static=self.static_dropped_,
                )
            )
            order = list(dict.fromkeys(m.radar for m in msgs))
            trajs = extract_trajectories(msgs)
            slot = self.config.slot_s or median_frame_period(msgs)
        if self.radars is not None:
            missing = [r for r in self.radars if r not in order]
            if missing:
                raise CalibrationError(f"radar(s) {', '.join(missing)} not in the data")
            order = [r for r in self.radars if r in order]
        if len(order) < 2:
            raise CalibrationError("calibration needs at least two radars in the data")
        ref = self.reference or order[0]
        if ref not in order:
            raise CalibrationError(
                f"reference radar {ref!r} is not in the data ({', '.join(order)})"
            )
        self.slot_s_ = slot
        self.trajectories_ = trajs
        cfg = replace(self.config, slot_s=slot)
        pairs: list[PairResult] = []
        others = [r for r in order if r != ref]
        todo = [(ref, o) for o in others]
        if self.all_pairs:
            todo += [(a, b) for k, a in enumerate(others) for b in others[k + 1 :]]
        match = SceneMatch(trajs, slot, cfg.match_gate_m)
        for a, b in todo:
            pairs.append(calibrate_pair(a, b, trajs.get(a, []), trajs.get(b, []), cfg, slot, match))
        from oracle_radar.calibration.network import solve_network

        poses, covs, unreachable, dropped, used = solve_network(
            order,
            ref,
            pairs,
            max_ambiguity=cfg.max_ambiguity if cfg.method == "consensus" else None,
        )
        # what more samples do not average out (CalibrationConfig.systematic_std_m)
        floor = np.diag([cfg.systematic_std_m**2] * 2 + [np.radians(cfg.systematic_std_deg) ** 2])
        covs = {r: c if r == ref else c + floor for r, c in covs.items()}
        # where the network chose a pair's runner-up pose, report that one
        pairs = [next((a for a in p.alternatives if any(a is u for u in used)), p) for p in pairs]
        self.mirrored_ = self._mirrored(order, trajs, pairs, cfg, slot) if self.check_mirror else {}
        self.pairs_ = pairs
        self.dropped_pairs_ = dropped
        self.unreachable_ = unreachable
        self.covariances_ = covs
        self.clock_offsets_s_ = _clock_offsets(order, ref, pairs, poses)
        info = {}
        for r in poses:
            info[r] = self._info(r, ref, used, covs[r])
        self.poses_ = PoseSet(
            dict(poses),
            reference=ref,
            info=info,
            meta=({"unreachable": dict(unreachable)} if unreachable else {})
            | {"method": cfg.method, "masking": cfg.masking, "slot_s": round(slot, 6)},
        )
        return self

    def _mirrored(self, order, trajs, pairs, cfg, slot) -> dict[str, tuple[int, int]]:
        """The radars whose x-flipped trajectories the other radars match far better (see
        ``check_mirror``): radar -> (points as it is, points flipped), over its pairs."""
        out = {}
        for r in order:
            if not trajs.get(r):
                continue
            as_is = sum(p.n_points for p in pairs if p.ok and r in (p.reference, p.other))
            flipped = {**trajs, r: [mirror_x(t) for t in trajs[r]]}
            match = SceneMatch(flipped, slot, cfg.match_gate_m)
            mirrored = 0
            for o in order:
                if o != r and trajs.get(o):
                    p = calibrate_pair(o, r, flipped[o], flipped[r], cfg, slot, match)
                    mirrored += p.n_points if p.ok else 0
            if mirrored >= max(MIRROR_MIN_POINTS, MIRROR_RATIO * as_is):
                out[r] = (int(as_is), int(mirrored))
        return out

    def _info(self, r: str, ref: str, used: list[PairResult], cov: np.ndarray) -> dict:
        if r == ref:
            return {"status": "reference"}
        # the pairs the poses rest on (not those dropped, nor an ambiguous one set aside)
        mine = [p for p in used if r in (p.reference, p.other)]
        direct = next((p for p in mine if ref in (p.reference, p.other)), None)
        std = np.sqrt(np.clip(np.diag(cov), 0, None))
        out = {
            "status": "ok",
            "std_x_m": round(float(std[0]), 4),
            "std_y_m": round(float(std[1]), 4),
            "std_theta_deg": round(float(np.degrees(std[2])), 4),
            "pairs_with": sorted({p.other if p.reference == r else p.reference for p in mine}),
            "trajectory_pairs": int(sum(p.n_pairs for p in mine)),
            "points": int(sum(p.n_points for p in mine)),
            "overlap_s": round(float(sum(p.overlap_s for p in mine)), 2),
            "rms_m": round(
                float(np.average([p.rms_m for p in mine], weights=[p.n_points for p in mine])), 4
            ),
            "clock_offset_s": round(float(self.clock_offsets_s_.get(r, 0.0)), 4),
        }
        if direct is None:
            out["via"] = "network (no direct overlap with the reference)"
        if any(p.range_bias_m for p in mine):
            out["range_bias_m"] = round(float(np.mean([p.range_bias_m for p in mine])), 4)
        return out


def _clock_offsets(order, ref, pairs, poses) -> dict[str, float]:
    """Each radar's clock offset against the reference, by least squares over the pairwise
    offsets (``c_b - c_a = offset_ab``), weighted by overlap."""
    names = [r for r in order if r in poses and r != ref]
    if not names:
        return {ref: 0.0}
    idx = {r: k for k, r in enumerate(names)}
    A, y, w = [], [], []
    for p in pairs:
        if not p.ok or p.reference not in poses or p.other not in poses:
            continue
        row = np.zeros(len(names))
        if p.other in idx:
            row[idx[p.other]] += 1
        if p.reference in idx:
            row[idx[p.reference]] -= 1
        A.append(row)
        y.append(p.clock_offset_s)
        w.append(np.sqrt(p.overlap_s))
    if not A:
        return {ref: 0.0}
    A, y, w = np.array(A), np.array(y), np.array(w)
    c, *_ = np.linalg.lstsq(A * w[:, None], y * w, rcond=None)
    return {ref: 0.0, **{r: float(c[k]) for r, k in idx.items()}}


def mirror_warnings(cal) -> list[str]:
    """One line per radar the calibration found mirrored (``Calibrator.check_mirror``)."""
    return [
        f"{r}'s x axis looks mirrored against the other radars: its tracks with x flipped "
        f"match {flipped} points of theirs, as they are {as_is}; its pose is not to be "
        "trusted: check how the radar reports x (--mirror-x for an HLK-LD2450)"
        for r, (as_is, flipped) in cal.mirrored_.items()
    ]
