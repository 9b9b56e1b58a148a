"""The evaluation protocol's three disjoint sets of simulated sequences.

- *tune*: settings are chosen on it (``oracle bench accuracy --split tune``);
- *validate*: a choice made on *tune* is confirmed on it before it becomes a default;
- *test*: frozen. Its seeds and every generator setting are written out below, not taken
  from the code's defaults, and it is never used to choose anything; every headline figure
  comes from it (``oracle bench accuracy --split test``).

Each split holds the same cells with seeds of its own: the four layouts
(:data:`~oracle_radar.sim.scenario.SETUPS`: the paper's two, radars facing each other
across the room, the L-shaped room), the six walks and 1-3 people with the simulator's
``real`` variant (persistent wall ghosts, bounces between people, unresolved people merged
at similar range), and the 3-person cells again with the ``ghosts`` variant (three times
as many ghost episodes, stronger and seen by more radars). The per-radar tracker is not
part of a split: every sequence is run with each of
:data:`~oracle_radar.sensor.plain.TRACKER_KINDS`. The ``classic`` variant (the simulator
as it was before these effects, on which the earlier defaults were chosen) is kept for
comparison and is in no split.

Seeds: ``base + 10000 * rep + 1000 * variant + 100 * setup + 10 * people + walk`` with base
100000 (tune), 200000 (validate), 300000 (test): no seed is in two splits, nor in the
paper campaign's (< 10000) or the old tuning sequences' (5000-6999).
"""

from __future__ import annotations

import itertools
from dataclasses import replace

from oracle_radar.sim.multipath import MultipathModel
from oracle_radar.sim.people import TRAJECTORY_KINDS
from oracle_radar.sim.radar import RadarModel
from oracle_radar.sim.scenario import SETUPS
from oracle_radar.sim.simulate import Scenario
from oracle_radar.sim.timing import TimingModel

SPLITS = ("tune", "validate", "test")
_BASE = {"tune": 100_000, "validate": 200_000, "test": 300_000}

_TIMING = {
    "frame_jitter_s": 0.002,
    "clock_offset_std_s": 0.015,
    "clock_drift_std_ppm": 20.0,
    "processing_s": 0.01,
    "latency_median_s": 0.005,
    "latency_sigma": 0.6,
    "loss_probability": 0.01,
}
_RADAR_CLASSIC = {
    "frame_rate_hz": 15.0,
    "fov_az_deg": 60.0,
    "fov_el_deg": 15.0,
    "az_edge_deg": 4.0,
    "max_range_m": 7.0,
    "range_edge_m": 0.4,
    "min_range_m": 0.3,
    "body_radius_m": 0.18,
    "body_bottom_m": 0.1,
    "body_top_m": 1.75,
    "shoulder_halfwidth_m": 0.35,
    "points_at_ref": 16.0,
    "ref_range_m": 2.5,
    "range_exponent": 1.5,
    "sigma_r_m": 0.04,
    "sigma_az_deg": 2.5,
    "sigma_az_per_m_deg": 0.15,
    "micro_doppler_mps": 0.3,
    "occlusion_loss": 0.95,
    "ghost_strength": 0.3,
    "ghost_probability": 0.5,
    "pair_ghost_strength": 0.0,
    "pair_ghost_range_m": 1.5,
    "clutter_rate": 1.5,
    "n_static_reflectors": 3,
    "static_probability": 0.25,
    "frame_miss_probability": 0.01,
    "az_resolution_deg": 18.0,
    "merge_range_m": 0.8,
    "merge_full": 0.0,
    "fading_db": 3.0,
    "fading_time_s": 1.0,
    "static_floor": 0.3,
    "static_speed_mps": 0.4,
    "limb_fraction": 0.25,
    "limb_reach_m": 0.45,
}
#: Unresolved people merge fully within 0.6 of the resolution limits, which reach 0.9 m in
#: range, and two people closer than 1.5 m make a ghost beyond both: with these the
#: per-radar tracker's MOTA is within 5 points of the paper's single-radar column at 1, 2
#: and 3 people (``oracle bench realism --variant real``; docs/results.md).
_RADAR_REAL = _RADAR_CLASSIC | {
    "merge_full": 0.6,
    "merge_range_m": 0.9,
    "pair_ghost_strength": 0.3,
}
_MULTIPATH_REAL = {
    "episode_rate_hz": 0.05,
    "near_wall_m": 2.5,
    "min_episode_s": 1.0,
    "max_episode_s": 4.0,
    "strength": 0.6,
    "see_probability": 0.6,
    "snr_loss_db": 6.0,
}
_MULTIPATH_GHOSTS = _MULTIPATH_REAL | {
    "episode_rate_hz": 0.15,
    "strength": 0.8,
    "see_probability": 0.7,
}

#: The simulator's variants, every setting written out: name -> (radar, multipath, timing).
VARIANTS: dict[str, tuple[dict, dict | None, dict]] = {
    "classic": (_RADAR_CLASSIC, None, _TIMING),
    "real": (_RADAR_REAL, _MULTIPATH_REAL, _TIMING),
    "ghosts": (_RADAR_REAL, _MULTIPATH_GHOSTS, _TIMING),
}

#: The variants in the splits, and the numbers of people each is run with.
SPLIT_VARIANTS = {"real": (1, 2, 3), "ghosts": (3,)}


def variant(name: str, scenario: Scenario | None = None) -> Scenario:
    """``scenario`` (default: :class:`Scenario`'s) with the generator settings of variant
    ``name`` (:data:`VARIANTS`)."""
    if name not in VARIANTS:
        raise ValueError(f"unknown simulator variant {name!r}: one of {', '.join(VARIANTS)}")
    radar, multipath, timing = VARIANTS[name]
    return replace(
        scenario or Scenario(),
        radar=RadarModel(**radar),
        multipath=None if multipath is None else MultipathModel(**multipath),
        timing=TimingModel(**timing),
    )


def split_scenarios(
    split: str,
    *,
    trackers: tuple[str, ...] = ("ours",),
    people: tuple[int, ...] = (1, 2, 3),
    setups: tuple[int, ...] = SETUPS,
    variants: tuple[str, ...] = tuple(SPLIT_VARIANTS),
    kinds: tuple[str, ...] = TRAJECTORY_KINDS,
    reps: int = 1,
    duration_s: float = 40.0,
) -> list[Scenario]:
    """The sequences of ``split`` (:data:`SPLITS`), one per tracker kind, restricted to the
    people, setups, variants and walks given; ``reps`` > 1 adds sequences of further
    seeds (``rep`` 0 is the split itself)."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}: one of {', '.join(SPLITS)}")
    out = []
    names = list(SPLIT_VARIANTS)
    for rep, v in itertools.product(range(reps), variants):
        if v not in SPLIT_VARIANTS:
            raise ValueError(f"variant {v!r} is in no split (those are {', '.join(names)})")
        base = variant(v, Scenario(duration_s=duration_s))
        for setup, kind, n in itertools.product(setups, kinds, SPLIT_VARIANTS[v]):
            if n not in people:
                continue
            seed = (
                _BASE[split]
                + 10_000 * rep
                + 1000 * names.index(v)
                + 100 * setup
                + 10 * n
                + TRAJECTORY_KINDS.index(kind)
            )
            for tracker in trackers:
                out.append(
                    replace(
                        base,
                        setup=setup,
                        trajectory=kind,
                        n_people=n,
                        seed=seed,
                        tracker_kind=tracker,
                    )
                )
    return out


def variant_of(scenario: Scenario) -> str:
    """The name of the variant whose generator settings ``scenario`` has ("custom": none)."""
    for name in VARIANTS:
        if variant(name, scenario) == scenario:
            return name
    return "custom"
