"""``oracle bench building``: a floor fused as N areas by N processes, against one process
fusing every radar.

The floor is the simulator's large hall (:func:`~oracle_radar.sim.scenario.grid_hall`: radars
on a grid looking in alternating directions, people walking freely across it), cut into
square tiles; each tile is an area, with every radar whose field of view reaches into it
(so radars near a border belong to two or more areas, as where rooms meet at a door). Each
area is fused by its own fusion center in its own worker process, from its radars' track
sets alone; the building map (:mod:`oracle_radar.fusion.building`) joins them. True poses,
floor coordinates. What it measures:

- building-wide MOTA and IDF1 against one process fusing every radar (1 area);
- hand-overs (a person walking from one tile into the next, from the ground truth) and the
  identity switches within ``window_s`` of one, per hand-over;
- the areas' fusion time (CPU seconds summed, and the wall time of the N processes on this
  machine's cores) and the map's, as multiples of real time.

An open hall, not yet rooms joined by doors and corridors: people cross a border anywhere
along it.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np

from oracle_radar.bench.speed import hall_scenario
from oracle_radar.fusion import FusionConfig, slots_to_table
from oracle_radar.fusion.building import BuildingMap, fuse_areas
from oracle_radar.metrics.clear import clear_mot, frames_from_tables

#: (radars, people, seconds, tiles per side) of ``--quick`` and of the full run.
QUICK = (16, 12, 60.0, (1, 2))
FULL = (64, 40, 120.0, (1, 2, 4))


def sees(site, xy: np.ndarray, max_range_m: float, fov_az_deg: float) -> np.ndarray:
    """Which floor points ``xy`` (n, 2) lie in a radar's field of view (range and
    azimuth)."""
    local = site.pose.inverse().apply_points(xy)  # the radar looks along its +y
    r = np.hypot(local[:, 0], local[:, 1])
    az = np.degrees(np.arctan2(local[:, 0], local[:, 1]))
    return (r <= max_range_m) & (np.abs(az) <= fov_az_deg)


def tile_areas(room, sites, per_side: int, radar=None, min_m2: float = 1.0) -> dict[str, dict]:
    """``per_side`` x ``per_side`` square tiles of ``room``: name -> ``{"radars", "floor"}``
    (a site file's areas), each with every radar whose field of view covers at least
    ``min_m2`` of its tile (``radar``: the :class:`~oracle_radar.sim.radar.RadarModel`):
    the radars that see into an area, as a user would list them."""
    from oracle_radar.sim.radar import RadarModel

    radar = radar or RadarModel()
    w, d = room.width_m / per_side, room.depth_m / per_side
    cell = 0.25
    out = {}
    for i in range(per_side):
        for j in range(per_side):
            x0, y0 = i * w, j * d
            gx, gy = np.meshgrid(
                np.arange(x0 + cell / 2, x0 + w, cell), np.arange(y0 + cell / 2, y0 + d, cell)
            )
            pts = np.column_stack([gx.ravel(), gy.ravel()])
            radars = [
                s.name
                for s in sites
                if sees(s, pts, radar.max_range_m, radar.fov_az_deg).sum() * cell**2 >= min_m2
            ]
            floor = [[x0, y0], [x0 + w, y0], [x0 + w, y0 + d], [x0, y0 + d]]
            out[f"a{i}{j}" if per_side > 1 else "all"] = {"radars": radars, "floor": floor}
    return out


def tile_of(xy: np.ndarray, room, per_side: int) -> np.ndarray:
    """The tile index of each point (n, 2)."""
    i = np.clip((xy[:, 0] / (room.width_m / per_side)).astype(int), 0, per_side - 1)
    j = np.clip((xy[:, 1] / (room.depth_m / per_side)).astype(int), 0, per_side - 1)
    return i * per_side + j


def hand_overs(truth, room, per_side: int) -> list[tuple[float, int]]:
    """``(t, person)`` of every time a person walks from one tile into another."""
    out = []
    for p in np.unique(truth.ids):
        sel = truth.ids == p
        tiles = tile_of(truth.xy[sel], room, per_side)
        change = np.flatnonzero(np.diff(tiles) != 0) + 1
        out += [(float(truth.t[sel][k]), int(p)) for k in change]
    return out


@dataclass(frozen=True)
class BuildingRow:
    areas: int
    radars_per_area: float
    mota: float
    idf1: float
    switches: int
    hand_overs: int
    switches_at_hand_overs: int
    baseline_at_hand_overs: int
    area_cpu_s: float
    area_wall_s: float
    map_s: float
    duration_s: float
    stats: dict

    @property
    def per_hand_over(self) -> float:
        return self.switches_at_hand_overs / self.hand_overs if self.hand_overs else 0.0


def run_building(
    n_radars: int,
    n_people: int,
    duration_s: float,
    per_side: int,
    *,
    seed: int = 0,
    workers: int | None = None,
    window_s: float = 1.0,
    baseline: list[tuple[float, int]] | None = None,
    poses=None,
) -> tuple[BuildingRow, list[tuple[float, int]]]:
    """One floor fused as ``per_side**2`` areas (module text), and the ``(t, person)`` of
    its identity switches; ``baseline``: the switches of the 1-area run, counted at this
    run's hand-overs too; ``poses``: floor poses to fuse with (:func:`self_calibrated_poses`;
    the radars they leave out are left out of every area), else the true ones."""
    from oracle_radar.bench.parallel import flat_map
    from oracle_radar.io.recording import median_frame_period
    from oracle_radar.sim.cache import cached_simulate

    sim = cached_simulate(hall_scenario(n_radars, n_people, duration_s, seed=seed))
    poses = sim.poses if poses is None else poses
    areas = tile_areas(sim.room, sim.sites, per_side)
    for a in areas.values():
        a["radars"] = [r for r in a["radars"] if r in poses.poses]
    msgs = [m for m in sim.messages if m.has_tracks and m.radar in poses.poses]
    cfg = FusionConfig(slot_s=median_frame_period(msgs))
    floors = {n: np.asarray(a["floor"], dtype=float) for n, a in areas.items()}
    workers = workers or min(len(areas), os.cpu_count() or 1)

    def runner(fn, jobs):
        return flat_map(fn, jobs, workers)

    wall = time.perf_counter()
    fused = fuse_areas(
        msgs,
        poses,
        {n: tuple(a["radars"]) for n, a in areas.items()},
        cfg,
        building=BuildingMap(floors=floors),
        runner=runner,
    )
    total = time.perf_counter() - wall
    map_s = fused.map.stats.seconds if len(areas) > 1 else 0.0
    wall = total - fused.map.stats.seconds
    # the baseline, one process fusing every radar: its own ids, no map
    out = next(iter(fused.per_area.values())) if len(areas) == 1 else fused.slots
    tab = slots_to_table(out)
    switches: list[tuple[float, int]] = []
    score = clear_mot(frames_from_tables(sim.truth, tab), 0.5, switches=switches)
    hos = hand_overs(sim.truth, sim.room, per_side)

    def near(sw) -> int:
        return sum(1 for ts, o in sw if any(p == o and abs(ts - th) <= window_s for th, p in hos))

    row = BuildingRow(
        areas=len(areas),
        radars_per_area=float(np.mean([len(a["radars"]) for a in areas.values()])),
        mota=score.mota,
        idf1=score.idf1,
        switches=score.num_switches,
        hand_overs=len(hos),
        switches_at_hand_overs=near(switches),
        baseline_at_hand_overs=near(baseline or []),
        area_cpu_s=float(sum(fused.cpu_s.values())),
        area_wall_s=wall,
        map_s=map_s,
        duration_s=duration_s,
        stats=fused.map.stats.as_dict(),
    )
    return row, switches


def self_calibrated_poses(n_radars: int, n_people: int, duration_s: float, *, seed: int = 0):
    """The floor's radars placed by ``oracle calibrate`` from the same walk and put on the
    floor plan by the reference radar's true pose, as a site's anchor does; and, per placed
    radar, its position and heading errors (m, deg). The reference is the radar nearest the
    floor's centre, as one would anchor a hall (a corner radar overlaps too few others)."""
    from oracle_radar.calibration import Calibrator
    from oracle_radar.io.site import Site
    from oracle_radar.metrics.calibration import pose_errors
    from oracle_radar.sim.cache import cached_simulate

    sim = cached_simulate(hall_scenario(n_radars, n_people, duration_s, seed=seed))
    centre = np.array([sim.room.width_m, sim.room.depth_m]) / 2
    ref = min(
        sim.poses.poses,
        key=lambda r: float(np.hypot(*(sim.poses.poses[r].t - centre))),
    )
    found = Calibrator(reference=ref).fit(sim.messages).poses_
    floor = Site("hall", anchor=(ref, sim.poses.poses[ref])).floor_poses(found)
    errs = pose_errors(floor, sim.poses, ref)
    return floor, {r: (e["position_m"], e["orientation_deg"]) for r, e in errs.items()}


def building_rows(
    n_radars: int,
    n_people: int,
    duration_s: float,
    tilings,
    *,
    seed: int = 0,
    workers=None,
    poses=None,
) -> list[BuildingRow]:
    """The floor as one area (the baseline, first), then as each tiling's areas (``poses``:
    as :func:`run_building`'s)."""
    from oracle_radar.fusion import kernels

    kernels.warm_up()  # compiled (or loaded) once, before anything is timed
    base, sw = run_building(
        n_radars, n_people, duration_s, 1, seed=seed, workers=workers, poses=poses
    )
    rows = [base]
    for per_side in tilings:
        if per_side > 1:
            rows.append(
                run_building(
                    n_radars, n_people, duration_s, per_side, seed=seed, workers=workers,
                    baseline=sw, poses=poses,
                )[0]
            )  # fmt: skip
    return rows


def format_building(
    rows: list[BuildingRow], n_radars: int, n_people: int, poses: str = "true poses"
) -> str:
    lines = [
        f"{n_radars} radars, {n_people} people, {rows[0].duration_s:g} s, {poses}; "
        "1 area = one process fusing every radar",
        "",
        "| areas | radars per area | MOTA % | IDF1 % | switches | hand-overs "
        "| switches within 1 s of a hand-over (one process) | per hand-over (one process) "
        "| areas' CPU s | areas' wall s | map s | x real time per core |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        per_core = r.duration_s / (r.area_cpu_s + r.map_s)
        base = r.baseline_at_hand_overs / r.hand_overs if r.hand_overs else 0.0
        lines.append(
            f"| {r.areas} | {r.radars_per_area:.1f} | {100 * r.mota:.1f} | {100 * r.idf1:.1f} "
            f"| {r.switches} | {r.hand_overs} "
            f"| {r.switches_at_hand_overs} ({r.baseline_at_hand_overs}) "
            f"| {r.per_hand_over:.3f} ({base:.3f}) | {r.area_cpu_s:.2f} | {r.area_wall_s:.2f} "
            f"| {r.map_s:.2f} | {per_core:.0f} |"
        )
    return "\n".join(lines)
