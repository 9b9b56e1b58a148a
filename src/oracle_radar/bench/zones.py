"""Zone counts against the truth: ``oracle bench zones``.

On the 3-person sequences of a protocol split (:mod:`oracle_radar.bench.splits`, the
``real`` variant, our per-radar tracker), radars r1-r3 are self-calibrated (reference r1),
put on the floor plan by r1's true place (a site's anchor), fused with the room's walls as
the floor, and each of three zones drawn over the room (a desk in a corner, a doorway at
the opposite corner, a corridor across the middle) is counted in every slot, as
``oracle fuse --site --zones-out`` does. Against the people inside each zone at the slot's
time: the share of zone-slots whose count is exact, and presence precision and recall
(presence as the live service holds it, ``ZoneWatch`` with its default hold, applied alike
to the truth).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from oracle_radar.bench.parallel import flat_map
from oracle_radar.bench.splits import split_scenarios, variant_of
from oracle_radar.fusion.region import inside


def zones_for(room) -> dict[str, np.ndarray]:
    """A desk (1.5 x 1.2 m) in the room's corner at the origin, a doorway (1 x 1 m) in the
    opposite corner of its bounding box (inside the floor: for an L-room, at the end of its
    long arm), a corridor (1 m wide) across the middle."""
    W, D = room.width_m, room.depth_m
    box = lambda x0, y0, x1, y1: np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float)  # noqa: E731
    if room.cut is None:
        door = box(W - 1.0, D - 1.0, W, D)
    else:
        door = box(W - 1.0, 0.0, W, 1.0)
    return {
        "desk": box(0, 0, 1.5, 1.2),
        "door": door,
        "corridor": box(0, D / 2 - 0.5, W, D / 2 + 0.5),
    }


@dataclass(frozen=True)
class ZoneScore:
    setup: int
    trajectory: str
    seed: int
    zone: str
    slots: int
    exact: int
    true_present: int
    said_present: int
    both_present: int


def _held(counts: np.ndarray, t: np.ndarray, hold_s: float) -> np.ndarray:
    """Presence as :class:`~oracle_radar.service.zones.ZoneWatch` holds it."""
    out = np.zeros(len(counts), dtype=bool)
    present, empty_since = False, None
    for k, (c, tk) in enumerate(zip(counts, t, strict=True)):
        if c:
            present, empty_since = True, None
        elif present:
            empty_since = tk if empty_since is None else empty_since
            if tk - empty_since >= hold_s:
                present = False
        out[k] = present
    return out


def score_zones(scenario, hold_s: float = 2.0) -> list[ZoneScore]:
    from oracle_radar.calibration import Calibrator
    from oracle_radar.calibration.calibrator import CalibrationError, median_frame_period
    from oracle_radar.fusion import FusionConfig, fuse_messages
    from oracle_radar.io.site import Site
    from oracle_radar.sim.cache import cached_simulate
    from oracle_radar.sim.scenario import setup_room

    sim = cached_simulate(scenario)
    room = setup_room(scenario.setup)
    zones = zones_for(room)
    radars = ["r1", "r2", "r3"]
    try:
        cal = Calibrator(reference="r1", radars=radars).fit(sim.messages)
        placed = [r for r in radars if r in cal.poses_.poses]
    except CalibrationError:
        placed = ["r1"]
    msgs = [m for m in sim.messages if m.radar in placed]
    if len(placed) >= 2:
        site = Site("bench", ("r1", sim.poses.poses["r1"]), (room.polygon(),), zones)
        floor = site.floor_poses(cal.poses_).poses
        cfg = FusionConfig(slot_s=median_frame_period(msgs), boundary=room.polygon().tolist())
        slots, _ = fuse_messages(msgs, {r: floor[r] for r in placed}, cfg)
    else:  # nobody placed: r1 alone, its own tracks on the floor by its true pose
        slots = None
    truth = sim.truth
    t_grid = np.array([s.t for s in slots]) if slots else np.arange(0, scenario.duration_s, 1 / 15)
    out = []
    for zone, poly in zones.items():
        said = np.zeros(len(t_grid), dtype=int)
        real = np.zeros(len(t_grid), dtype=int)
        for k, tk in enumerate(t_grid):
            if slots:
                said[k] = (
                    int(inside(slots[k].states[:, :2], poly).sum()) if len(slots[k].ids) else 0
                )
            at = np.abs(truth.t - tk) <= 0.5 * (t_grid[1] - t_grid[0] if len(t_grid) > 1 else 0.1)
            # one row per person: the nearest truth sample of each
            ids = truth.ids[at]
            xy = truth.xy[at]
            if len(ids):
                _, first = np.unique(ids, return_index=True)
                real[k] = int(inside(xy[first], poly).sum())
        tp, sp = _held(real, t_grid, hold_s), _held(said, t_grid, hold_s)
        out.append(
            ZoneScore(
                scenario.setup,
                scenario.trajectory,
                scenario.seed,
                zone,
                len(t_grid),
                int((said == real).sum()),
                int(tp.sum()),
                int(sp.sum()),
                int((tp & sp).sum()),
            )
        )
    return out


def run_zones(split: str = "test", workers: int = 2, people: int = 3) -> list[ZoneScore]:
    scen = [
        replace(s, tracker_kind="ours")
        for s in split_scenarios(split)
        if s.n_people == people and variant_of(s) == "real"
    ]
    return flat_map(score_zones, scen, workers)


def format_zones(scores: list[ZoneScore]) -> str:
    lines = [
        "| zone | zone-slots | count exact % | presence recall % | presence precision % |",
        "|---|---|---|---|---|",
    ]
    for zone in [*dict.fromkeys(s.zone for s in scores), "all"]:
        sel = [s for s in scores if zone in (s.zone, "all")]
        n = sum(s.slots for s in sel)
        ex = sum(s.exact for s in sel)
        tp = sum(s.true_present for s in sel)
        sp = sum(s.said_present for s in sel)
        both = sum(s.both_present for s in sel)
        rec = 100 * both / tp if tp else float("nan")
        prec = 100 * both / sp if sp else float("nan")
        lines.append(f"| {zone} | {n} | {100 * ex / n:.1f} | {rec:.1f} | {prec:.1f} |")
    return "\n".join(lines)
