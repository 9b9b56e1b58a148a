"""``oracle demo``: simulate the paper's setup-1 with three people walking freely and run the
whole pipeline on it (per-radar tracking, self-calibration, fusion), on embedded defaults:
no broker, no radar, no network."""

from __future__ import annotations

import json
import os
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from oracle_radar.calibration import Calibrator
from oracle_radar.fusion import fuse_messages, kernels, slots_to_table
from oracle_radar.io.tables import TrackTable
from oracle_radar.metrics.calibration import pose_errors
from oracle_radar.metrics.clear import clear_mot, evaluate_tables, frames_from_messages
from oracle_radar.plot import plot_scene
from oracle_radar.sim.simulate import Scenario, simulate


@dataclass(frozen=True)
class DemoResult:
    out_dir: Path
    summary: dict[str, Any]
    table: str


def _world_tracks(messages, pose) -> TrackTable:
    rows = [m for m in messages if m.n_tracks]
    if not rows:
        return TrackTable.empty()
    return TrackTable(
        np.concatenate([np.full(m.n_tracks, m.t) for m in rows]),
        np.concatenate([m.track_ids for m in rows]),
        np.vstack([pose.apply_points(m.states[:, :2]) for m in rows]),
    )


def _row(name: str, r, note: str) -> str:
    return (
        f"{name:<6} {r['mota'] * 100:7.1f}  {r['motp_m']:7.3f}  {r['idf1'] * 100:7.1f}  "
        f"{r['misses']:6d} {r['false_positives']:4d}  {r['switches']:6d}   {note}"
    )


def run_demo(
    out_dir: str | Path = "oracle-demo",
    *,
    seed: int = 7,
    duration_s: float = 40.0,
    n_people: int = 3,
    kernels_as: str = "auto",
) -> DemoResult:
    """Simulate, track per radar, self-calibrate, fuse, score, and write ``scene.png`` and
    ``summary.json`` into ``out_dir``.

    kernels_as : ``"compiled"`` (wait for the compiled kernels, compiling them first in an
        environment where they are not in Numba's disk cache yet), ``"python"`` (run them as
        the Python they are compiled from: :func:`~oracle_radar.fusion.kernels.interpreted`),
        or ``"auto"``: compiled where every kernel is in the cache; else as Python, while
        they compile into the cache for the next runs in other processes (one per core but
        this one's), which go on after this run returns (both ways timed in
        docs/results.md#speed).
    """
    if kernels_as not in ("auto", "compiled", "python"):
        raise ValueError(f"kernels_as must be auto, compiled or python, not {kernels_as!r}")
    if kernels_as == "auto":
        if kernels.uncached():
            kernels.compile_in_background(workers=max(1, (os.cpu_count() or 1) - 1))
            kernels_as = "python"
        else:
            kernels_as = "compiled"
    with kernels.interpreted() if kernels_as == "python" else nullcontext():
        return _run(Path(out_dir), seed, duration_s, n_people, kernels_as)


def _run(out: Path, seed: int, duration_s: float, n_people: int, kernels_as: str) -> DemoResult:
    out.mkdir(parents=True, exist_ok=True)
    sim = simulate(
        Scenario(setup=1, trajectory="free", n_people=n_people, duration_s=duration_s, seed=seed)
    )

    def scores(r) -> dict[str, Any]:
        return {
            "mota": r.mota,
            "motp_m": r.motp_m,
            "idf1": r.idf1,
            "misses": r.num_misses,
            "false_positives": r.num_false_positives,
            "switches": r.num_switches,
        }

    per_radar: dict[str, dict[str, Any]] = {}
    tracks: dict[str, TrackTable] = {}
    for site in sim.sites:
        msgs = [m for m in sim.messages if m.radar == site.name]
        per_radar[site.name] = scores(clear_mot(frames_from_messages(sim.truth, msgs, site.pose)))
        tracks[site.name] = _world_tracks(msgs, site.pose)

    # self-calibration from the same walk, then fusion with the self-calibrated poses
    cal = Calibrator(reference="r1").fit(sim.messages)
    cal_err = {k: v for k, v in pose_errors(cal.poses_, sim.poses).items() if k != "r1"}
    placed = cal.poses_.names
    slots, center = fuse_messages([m for m in sim.messages if m.radar in placed], cal.poses_.poses)
    rel = slots_to_table(slots)
    ref_pose = sim.poses.poses["r1"]  # fused tracks are in r1's frame; the room is the world
    fused = TrackTable(rel.t, rel.ids, ref_pose.apply_points(rel.xy) if len(rel) else rel.xy, rel.v)
    fused_scores = scores(evaluate_tables(sim.truth, fused))

    def note(name: str) -> str:
        if name == "r1":
            return "reference"
        if name not in cal_err:
            return "not placed: " + cal.unreachable_.get(name, "")
        e = cal_err[name]
        return f"{e['position_m']:.3f} m, {e['orientation_deg']:.2f} deg"

    lines = [
        "radar   MOTA %   MOTP m   IDF1 %   misses   FP  switches   calibration error",
        *(_row(k, v, note(k)) for k, v in per_radar.items()),
        _row("fused", fused_scores, f"{len(placed)} radars, self-calibrated poses"),
    ]
    picture = plot_scene(
        out / "scene.png",
        room_wh=(sim.room.width_m, sim.room.depth_m),
        poses=sim.poses.poses,
        truth=sim.truth,
        tracks=tracks,
        title=f"setup-1, {n_people} people walking freely, {duration_s:.0f} s: truth and "
        "each radar's own tracks",
        fused=fused,
        fused_title=f"fused, self-calibrated poses: MOTA {100 * fused_scores['mota']:.1f} %, "
        f"MOTP {fused_scores['motp_m']:.3f} m",
    )
    summary = {
        "scenario": {
            "setup": 1,
            "trajectory": "free",
            "n_people": n_people,
            "duration_s": duration_s,
            "seed": seed,
        },
        "per_radar": per_radar,
        "calibration": cal_err,
        "not_placed": cal.unreachable_,
        "fused": fused_scores
        | {
            "radars": placed,
            "late": center.stats.late,
            "covariance_repairs": center.repairs.as_dict(),
        },
        "picture": picture.name,
        "kernels": kernels_as,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return DemoResult(out, summary, "\n".join(lines))
