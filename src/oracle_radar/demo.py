"""``oracle demo``: simulate the paper's setup-1 with three people walking freely and run the
pipeline on it, on embedded defaults (no broker, no radar, no network)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from oracle_radar.io.tables import TrackTable
from oracle_radar.metrics.clear import clear_mot, frames_from_messages
from oracle_radar.plot import plot_scene
from oracle_radar.sim.simulate import Scenario, simulate


@dataclass(frozen=True)
class DemoResult:
    out_dir: Path
    summary: dict[str, Any]
    table: str


def _world_tracks(messages, pose) -> TrackTable:
    rows_t, rows_id, rows_xy = [], [], []
    for m in messages:
        if m.n_tracks:
            rows_t.append(np.full(m.n_tracks, m.t))
            rows_id.append(m.track_ids)
            rows_xy.append(pose.apply_points(m.states[:, :2]))
    if not rows_t:
        return TrackTable.empty()
    return TrackTable(np.concatenate(rows_t), np.concatenate(rows_id), np.vstack(rows_xy))


def run_demo(
    out_dir: str | Path = "oracle-demo",
    *,
    seed: int = 7,
    duration_s: float = 40.0,
    n_people: int = 3,
) -> DemoResult:
    """Simulate, track per radar, score, and write ``scene.png`` and ``summary.json``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    scenario = Scenario(
        setup=1, trajectory="free", n_people=n_people, duration_s=duration_s, seed=seed
    )
    sim = simulate(scenario)
    per_radar: dict[str, dict[str, float]] = {}
    tracks: dict[str, TrackTable] = {}
    for site in sim.sites:
        msgs = [m for m in sim.messages if m.radar == site.name]
        r = clear_mot(frames_from_messages(sim.truth, msgs, site.pose))
        per_radar[site.name] = {
            "mota": r.mota,
            "motp_m": r.motp_m,
            "idf1": r.idf1,
            "misses": r.num_misses,
            "false_positives": r.num_false_positives,
            "switches": r.num_switches,
            "frames": len(msgs),
        }
        tracks[site.name] = _world_tracks(msgs, site.pose)
    lines = [
        "radar   MOTA %   MOTP m   IDF1 %   misses  FP  switches",
        *(
            f"{k:<6} {v['mota'] * 100:7.1f}  {v['motp_m']:7.3f}  {v['idf1'] * 100:7.1f}  "
            f"{v['misses']:6d} {v['false_positives']:3d}  {v['switches']:6d}"
            for k, v in per_radar.items()
        ),
    ]
    table = "\n".join(lines)
    picture = plot_scene(
        out / "scene.png",
        room_wh=(sim.room.width_m, sim.room.depth_m),
        poses=sim.poses.poses,
        truth=sim.truth,
        tracks=tracks,
        title=f"setup-1, {n_people} people walking freely, {duration_s:.0f} s: "
        "truth and per-radar tracks (world frame, true poses)",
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
        "picture": picture.name,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return DemoResult(out, summary, table)
