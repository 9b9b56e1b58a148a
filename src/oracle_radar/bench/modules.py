"""Cheap modules: the whole pipeline on simulated HLK-LD2450s (a benchmark).

Each sequence simulates the paper's room and a radar setup with :data:`LD2450_RADAR`, turns
every radar's points into the module's UART bytes (:func:`ld2450_captures`: at most three
targets a frame), and then runs what a user runs: the bytes are parsed
(:class:`~oracle_radar.io.ld2450.LD2450Parser`), tracked beside each module
(:data:`~oracle_radar.io.ld2450.TRACKER`), self-calibrated (:class:`Calibrator`, reference
the setup's first radar) and fused with the self-calibrated poses (SF) and with the true
ones (GT). Each module's own tracks are scored like the paper's single-radar column (mapped
to the world with its true pose, against every person in the room).
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Iterable
from dataclasses import dataclass, replace

import numpy as np

from oracle_radar.bench.parallel import flat_map
from oracle_radar.calibration import Calibrator
from oracle_radar.calibration.calibrator import CalibrationError
from oracle_radar.fusion import FusionConfig, fuse_messages, slots_to_table
from oracle_radar.io.ld2450 import FRAME_PERIOD_S
from oracle_radar.metrics.calibration import pose_errors
from oracle_radar.metrics.clear import clear_mot, frames_from_messages
from oracle_radar.metrics.evaluate import evaluate_in_world
from oracle_radar.sim.ld2450 import LD2450_RADAR, ld2450_captures, module_recording
from oracle_radar.sim.radar import RadarModel
from oracle_radar.sim.simulate import Scenario, simulate
from oracle_radar.sim.timing import TimingModel


@dataclass(frozen=True)
class ModuleScore:
    setup: int
    trajectory: str
    n_people: int
    seed: int
    radars: int
    frames: int  # frames the modules sent (found or lost), all modules
    frames_kept: int
    bad_targets: int  # garbled targets the parser dropped
    single_mota: tuple[float, ...]  # each module's own tracks
    fused_gt_mota: float
    fused_gt_motp_m: float
    fused_sf_mota: float  # nan when calibration placed no radar
    fused_sf_motp_m: float
    placed: int  # radars calibration placed (reference included)
    worst_position_m: float
    worst_orientation_deg: float


def module_scenario(setup: int, trajectory: str, n_people: int, seed: int, duration_s: float):
    return Scenario(
        setup=setup,
        trajectory=trajectory,
        n_people=n_people,
        duration_s=duration_s,
        seed=seed,
        radar=LD2450_RADAR,
        timing=TimingModel(loss_probability=0.0),  # a UART loses no frame to a network
    )


def score_sequence(
    scenario: Scenario, byte_error_rate: float = 1e-4, mixed: int = 0, fusion: dict | None = None
) -> list[ModuleScore]:
    """One sequence; with ``mixed``, its first ``mixed`` radars are TI-class radars (the
    simulator's default point-cloud model at 15 Hz and the per-radar tracker, the same
    people walking the same walk) and the rest modules. ``fusion``: :class:`FusionConfig`
    settings that replace the defaults (e.g. the consistency check)."""
    sim = simulate(scenario, run_tracker=False)
    rng = np.random.default_rng(scenario.seed)
    caps = ld2450_captures(sim, byte_error_rate=byte_error_rate, rng=rng)
    msgs, stats = module_recording(sim, caps)
    slot = FRAME_PERIOD_S
    if mixed:
        ti = simulate(replace(scenario, radar=RadarModel(), timing=TimingModel()))
        assert np.array_equal(ti.truth.xy, sim.truth.xy)  # the same people, the same walk
        boards = {s.name for s in sim.sites[:mixed]}
        msgs = [m for m in msgs if m.radar not in boards]
        msgs += [m.replace(points=None) for m in ti.messages if m.radar in boards]
        msgs.sort(key=lambda m: (m.rx, m.radar))
        stats = {r: st for r, st in stats.items() if r not in boards}
        slot = 1.0 / ti.scenario.radar.frame_rate_hz
    single = [
        clear_mot(
            frames_from_messages(sim.truth, [m for m in msgs if m.radar == s.name], s.pose)
        ).mota
        for s in sim.sites
    ]
    frames = sum(st.frames + st.lost for st in stats.values())
    kept = sum(st.kept for st in stats.values())
    bad = sum(st.bad_targets for st in stats.values())
    ref = sim.sites[0].name
    cfg = FusionConfig(**{**(fusion or {}), "slot_s": slot})
    gt_poses = sim.poses.relative_to(ref)
    gt = evaluate_in_world(
        sim.truth, sim.poses.poses[ref], slots_to_table(fuse_messages(msgs, gt_poses, cfg)[0])
    )
    sf_mota = sf_motp = worst_p = worst_o = float("nan")
    placed = 1
    try:
        sf_poses = Calibrator(reference=ref).fit(msgs).poses_
    except CalibrationError:
        sf_poses = None
    if sf_poses is not None and len(sf_poses.poses) > 1:
        placed = len(sf_poses.poses)
        err = pose_errors(sf_poses, sim.poses, ref)
        worst_p = max(e["position_m"] for r, e in err.items() if r != ref)
        worst_o = max(e["orientation_deg"] for r, e in err.items() if r != ref)
        used = [m for m in msgs if m.radar in sf_poses.poses]
        sf = evaluate_in_world(
            sim.truth, sim.poses.poses[ref], slots_to_table(fuse_messages(used, sf_poses, cfg)[0])
        )
        sf_mota, sf_motp = sf.mota, sf.motp_m
    return [
        ModuleScore(
            scenario.setup,
            scenario.trajectory,
            scenario.n_people,
            scenario.seed,
            len(sim.sites),
            frames,
            kept,
            bad,
            tuple(single),
            gt.mota,
            gt.motp_m,
            sf_mota,
            sf_motp,
            placed,
            worst_p,
            worst_o,
        )
    ]


def module_scenarios(
    seeds: Iterable[int] = (0, 1),
    setups: Iterable[int] = (1, 2),
    trajectories: Iterable[str] = ("free", "parallel"),
    people: Iterable[int] = (1, 2, 3),
    duration_s: float = 40.0,
) -> list[Scenario]:
    return [
        module_scenario(setup, kind, n, 7000 + 1000 * seed + 100 * setup + 10 * n + k, duration_s)
        for seed, setup, (k, kind), n in itertools.product(
            seeds, setups, enumerate(trajectories), people
        )
    ]


def run_modules(
    scenarios: list[Scenario],
    workers: int = 1,
    byte_error_rate: float = 1e-4,
    mixed: int = 0,
    fusion: dict | None = None,
) -> list[ModuleScore]:
    fn = functools.partial(
        score_sequence, byte_error_rate=byte_error_rate, mixed=mixed, fusion=fusion
    )
    return flat_map(fn, scenarios, workers, progress="sequences")


def _calibrated(s: ModuleScore) -> bool:
    return bool(np.isfinite(s.fused_sf_mota))


def format_modules(scores: list[ModuleScore]) -> str:
    """Per number of people: MOTA of one radar (mean over radars and sequences; the best
    radar's mean), fused with true and with self-calibrated poses, and calibration."""
    lines = [
        "| people | sequences | one radar MOTA % | best radar MOTA % | fused GT MOTA % "
        "| fused SF MOTA % | fused SF MOTP m | fused SF >= best radar | radars placed "
        "| worst position m (median) | worst orientation deg (median) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for n in sorted({s.n_people for s in scores}):
        sel = [s for s in scores if s.n_people == n]
        one = 100 * np.mean([m for s in sel for m in s.single_mota])
        best = 100 * np.mean([max(s.single_mota) for s in sel])
        gt = 100 * np.mean([s.fused_gt_mota for s in sel])
        sf = np.array([s.fused_sf_mota for s in sel])
        ok = np.isfinite(sf)
        beats = sum(s.fused_sf_mota >= max(s.single_mota) for s in sel if _calibrated(s))
        lines.append(
            f"| {n} | {len(sel)} | {one:.1f} | {best:.1f} | {gt:.1f} | "
            f"{100 * sf[ok].mean():.1f} ({ok.sum()} calibrated) | "
            f"{np.nanmean([s.fused_sf_motp_m for s in sel]):.3f} | {beats}/{ok.sum()} | "
            f"{sum(s.placed for s in sel)}/{sum(s.radars for s in sel)} | "
            f"{np.nanmedian([s.worst_position_m for s in sel]):.3f} | "
            f"{np.nanmedian([s.worst_orientation_deg for s in sel]):.2f} |"
        )
    kept = sum(s.frames_kept for s in scores)
    total = sum(s.frames for s in scores)
    bad = sum(s.bad_targets for s in scores)
    lines += [
        "",
        f"Frames of the simulated UART bytes: {kept} of {total} kept; {bad} garbled targets "
        "dropped.",
    ]
    return "\n".join(lines)
