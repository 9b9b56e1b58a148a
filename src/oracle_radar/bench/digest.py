"""`oracle bench digest`: fingerprints of the fusion center's outputs, to show that a change
of the code leaves what it computes alone.

A fixed set of simulated sequences of the *tune* split (every layout, 3 people, the ``real``
and ``ghosts`` variants, our tracker and the plain one) is fused with the true poses under
each of :data:`CASES`: the default, the paper's association, covariance intersection, the
reporting filters off, the consistency check on, a boundary, long slots, the raw ridge,
merging, 2-of-3 confirmation, a radar's pose changed mid-run, and in arrival order against
timestamp order. Each case prints a SHA-256 over every slot's time, ids, states and
covariances (their bytes) and the center's counters; ``all`` hashes them together. The
self-calibrated poses of every sequence are fingerprinted too (``calibration``). Two
checkouts that print the same lines computed the same thing bit for bit.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace

import numpy as np

from oracle_radar.bench.parallel import flat_map

#: Fusion settings of each case (besides ``slot_s``); "__slot_ratio", "__pose_change" and
#: "__by_time" are handled by the runner.
CASES: dict[str, dict] = {
    "default": {},
    "paper": {"__paper": True},
    "ci": {"rule": "ci"},
    "unfiltered": {
        "mirror_s": None,
        "bounce_s": None,
        "shared_margin_m": None,
        "unfed_report_s": None,
        "suppress_distance_m": None,
        "newcomer_s": None,
    },
    "consistency": {"consistency_gate": 9.2},
    "boundary": {"__boundary": True},
    "slot-x5": {"__slot_ratio": 5.0},
    "slot-x0.5": {"__slot_ratio": 0.5},
    "ridge-raw": {"ridge": "raw"},
    "merge": {"merge_distance_m": 0.35, "suppress_distance_m": None},
    "confirm-2of3": {"confirm_m": 2, "confirm_n": 3},
    "no-absorb": {"absorb_gate": None, "second_person_gate": None},
    "pose-change": {"__pose_change": True},
    "by-time": {"__by_time": True},
}


def digest_scenarios(duration_s: float = 20.0):
    """The sequences the digest fuses (fixed: tune split, 3 people, two walks per layout)."""
    from oracle_radar.bench.splits import split_scenarios

    out = []
    for v in ("real", "ghosts"):
        out += split_scenarios(
            "tune",
            trackers=("ours", "plain"),
            people=(3,),
            variants=(v,),
            kinds=("free", "in-line") if v == "real" else ("parallel",),
            duration_s=duration_s,
        )
    return out


def _hash_slots(h, slots, center) -> None:
    for s in slots:
        h.update(np.float64(s.t).tobytes())
        h.update(np.ascontiguousarray(s.ids, dtype=np.int64).tobytes())
        h.update(np.ascontiguousarray(s.states, dtype=np.float64).tobytes())
        h.update(np.ascontiguousarray(s.covs, dtype=np.float64).tobytes())
    h.update(json.dumps(center.stats.as_dict(), sort_keys=True).encode())


def _one(scenario) -> dict[str, str]:
    from oracle_radar.calibration import Calibrator
    from oracle_radar.calibration.calibrator import CalibrationError, median_frame_period
    from oracle_radar.fusion import FusionConfig, fuse_messages
    from oracle_radar.io.poses import PoseChange
    from oracle_radar.models.pose import Pose2D
    from oracle_radar.sim.cache import cached_simulate
    from oracle_radar.sim.scenario import setup_room

    sim = cached_simulate(scenario)
    ref = sim.sites[0].name
    poses = sim.poses.relative_to(ref).poses
    msgs = list(sim.messages)
    T = median_frame_period(msgs)
    out: dict[str, str] = {}
    for name, case in CASES.items():
        settings = {k: v for k, v in case.items() if not k.startswith("__")}
        slot = T * case.get("__slot_ratio", 1.0)
        if case.get("__paper"):
            cfg = FusionConfig.paper(slot_s=slot)
        else:
            cfg = FusionConfig(slot_s=slot, **settings)
        if case.get("__boundary"):
            corners = (
                sim.poses.poses[ref].inverse().apply_points(setup_room(scenario.setup).polygon())
            )
            cfg = replace(cfg, boundary=tuple(map(tuple, corners.tolist())))
        changes = ()
        if case.get("__pose_change"):
            p = poses[sim.sites[2].name]
            moved = Pose2D.from_deg(p.x_m + 0.2, p.y_m - 0.1, p.theta_deg + 3.0)
            changes = (PoseChange(int(10.0 / slot), sim.sites[2].name, moved),)
        use = [replace(m, rx=None) for m in msgs] if case.get("__by_time") else msgs
        slots, center = fuse_messages(use, poses, cfg, pose_changes=changes)
        h = hashlib.sha256()
        _hash_slots(h, slots, center)
        out[name] = h.hexdigest()
    h = hashlib.sha256()
    try:
        cal = Calibrator(reference=ref).fit(msgs)
    except CalibrationError as exc:
        h.update(str(exc).encode())
    else:
        for r, p in sorted(cal.poses_.poses.items()):
            h.update(r.encode() + np.array([p.x_m, p.y_m, p.theta_rad]).tobytes())
    out["calibration"] = h.hexdigest()
    return out


def _job(scenario) -> list[dict[str, str]]:
    return [_one(scenario)]


def run_digest(workers: int = 1, duration_s: float = 20.0) -> dict[str, str]:
    """Case name -> SHA-256 (hex) over every sequence; ``all``: over every case."""
    per = flat_map(_job, digest_scenarios(duration_s), workers)
    out: dict[str, str] = {}
    for name in [*CASES, "calibration"]:
        h = hashlib.sha256()
        for d in per:
            h.update(d[name].encode())
        out[name] = h.hexdigest()
    h = hashlib.sha256()
    for name in sorted(out):
        h.update(f"{name}={out[name]}".encode())
    out["all"] = h.hexdigest()
    return out


def format_digest(d: dict[str, str], n_sequences: int) -> str:
    lines = [f"fusion digest over {n_sequences} sequences (tune split, 3 people, true poses)"]
    lines += [f"  {k:<22} {v[:16]}" for k, v in d.items()]
    return "\n".join(lines)
