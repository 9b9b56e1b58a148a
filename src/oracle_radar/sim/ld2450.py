"""A simulated HLK-LD2450: the point-cloud model of :mod:`oracle_radar.sim.radar` with a
cheap module's settings, reduced on the module to at most three targets per frame, and
written as the bytes of its UART (:func:`oracle_radar.io.ld2450.encode_frame`).

The module's processing is not published; this model is a plausible one, not a measured
one: its radar sees 6 m, ten frames a second, with two receive antennas (azimuth std 4 deg,
people closer than 30 deg in azimuth at a similar range are not resolved); each frame's
points are clustered (DBSCAN, 0.5 m, 2 points) and the three largest clusters become the
targets, centroid and mean doppler, each kept in the slot of the previous frame's nearest
target (so slots behave like the module's track numbers). What it gives the project's
pipeline is what the real module gives: one point per person or per blob of people, up to
three, no velocity vector, missing people when they are occluded or more than three.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oracle_radar.io.ld2450 import (
    FRAME_PERIOD_S,
    N_TARGETS,
    TRACKER,
    LD2450Parser,
    LD2450Stats,
    encode_frame,
    ld2450_messages,
)
from oracle_radar.io.poses import write_poses
from oracle_radar.io.recording import RadarMessage, write_recording
from oracle_radar.io.tables import write_truth
from oracle_radar.sensor.clustering import dbscan
from oracle_radar.sensor.tracker import TrackerConfig, track_messages
from oracle_radar.sim.radar import RadarModel
from oracle_radar.sim.simulate import Simulation

#: The point-cloud model of a cheap 24 GHz module (see the module docstring).
LD2450_RADAR = RadarModel(
    frame_rate_hz=1.0 / FRAME_PERIOD_S,
    max_range_m=6.0,
    sigma_r_m=0.06,
    sigma_az_deg=4.0,
    az_resolution_deg=30.0,
)


@dataclass(frozen=True)
class ModuleModel:
    """How the simulated module turns its points into targets."""

    eps_m: float = 0.5
    min_points: int = 4
    gate_m: float = 0.32  # the distance gate the module reports, m
    slot_gate_m: float = 1.0  # a target keeps the slot of a previous target this close


def module_targets(
    points: np.ndarray, prev: np.ndarray, model: ModuleModel = ModuleModel()
) -> np.ndarray:
    """The module's three target slots ``(3, 4)`` (x, y, speed, gate; a row of NaN for an
    empty slot) from one frame's points ``(k, 5)``, given the previous frame's slots."""
    out = np.full((N_TARGETS, 4), np.nan)
    if len(points) < model.min_points:
        return out
    lab = dbscan(points[:, :2], model.eps_m, model.min_points)
    ids, size = np.unique(lab[lab >= 0], return_counts=True)
    ids = ids[np.argsort(-size, kind="stable")][:N_TARGETS]
    cents = np.array(
        [
            [*points[lab == i, :2].mean(axis=0), points[lab == i, 3].mean(), model.gate_m]
            for i in ids
        ]
    ).reshape(-1, 4)
    free = list(range(N_TARGETS))
    order = []
    for c in cents:  # largest first: the nearest free previous slot, else the first free one
        live = [s for s in free if np.isfinite(prev[s, 0])]
        d = [np.hypot(*(c[:2] - prev[s, :2])) for s in live]
        s = live[int(np.argmin(d))] if d and min(d) <= model.slot_gate_m else None
        if s is None:
            empty = [s for s in free if not np.isfinite(prev[s, 0])]
            s = (empty or free)[0]
        free.remove(s)
        order.append(s)
    out[order] = cents
    return out


def ld2450_captures(
    sim: Simulation,
    model: ModuleModel = ModuleModel(),
    *,
    byte_error_rate: float = 0.0,
    rng: np.random.Generator | None = None,
) -> dict[str, bytes]:
    """The bytes each simulated radar's UART would have sent, a frame per radar frame, from
    a simulation of points made with :data:`LD2450_RADAR` (``Scenario(radar=LD2450_RADAR,
    timing=TimingModel(loss_probability=0))``, ``run_tracker=False``: a UART loses no
    frame to the network, so the simulation must hold every frame). With
    ``byte_error_rate``, each byte is replaced by a random one with that probability (a
    noisy UART; the protocol has no checksum, so a garbled coordinate with an intact footer
    reaches the tracker)."""
    out: dict[str, bytes] = {}
    for site in sim.sites:
        msgs = sorted((m for m in sim.messages if m.radar == site.name), key=lambda m: m.frame)
        if [m.frame for m in msgs] != list(range(1, len(msgs) + 1)):
            raise ValueError(
                f"radar {site.name}: frames are missing (simulate with loss_probability=0)"
            )
        prev = np.full((N_TARGETS, 4), np.nan)
        chunks = []
        for m in msgs:
            prev = module_targets(m.points, prev, model)
            ok = np.isfinite(prev[:, 0])
            tg = prev[ok].copy()
            tg[:, 1] = np.maximum(tg[:, 1], 0.001)  # the module reports targets in front
            chunks.append(encode_frame(tg, np.flatnonzero(ok)))
        data = np.frombuffer(b"".join(chunks), dtype=np.uint8).copy()
        if byte_error_rate > 0:
            rng = rng if rng is not None else np.random.default_rng(0)
            hit = rng.random(len(data)) < byte_error_rate
            data[hit] = rng.integers(0, 256, int(hit.sum()))
        out[site.name] = data.tobytes()
    return out


def capture_t0(sim: Simulation, radar: str) -> float:
    """The time of a capture's first frame on its module's own clock (``--t0`` of
    ``oracle import-ld2450``)."""
    return min(m.t for m in sim.messages if m.radar == radar)


def module_recording(
    sim: Simulation, captures: dict[str, bytes], tracker: TrackerConfig | None = TRACKER
) -> tuple[list[RadarMessage], dict[str, LD2450Stats]]:
    """What the modules' captures give, in arrival order: each capture parsed, its frames
    timed from its first frame (:func:`capture_t0`) as ``oracle import-ld2450 --t0`` does,
    tracked beside the module with ``tracker`` (None: the targets as points only), and
    delivered at the simulated network's arrival times (``rx``). Also each capture's
    parser counts."""
    msgs: list[RadarMessage] = []
    stats: dict[str, LD2450Stats] = {}
    for radar, data in captures.items():
        parser = LD2450Parser()
        frames = parser.feed(data) + parser.close()
        stats[radar] = parser.stats
        rx = {m.frame - 1: m.rx for m in sim.messages if m.radar == radar}  # index from 0
        out = ld2450_messages(frames, radar, t0=capture_t0(sim, radar))
        if tracker is not None:
            out = track_messages(out, tracker, keep_points=True, keep_static=True)
        # (a frame the parser numbered past the capture, after a false header, has no
        # simulated arrival: it is left out)
        msgs += [m.replace(rx=rx[m.frame]) for m in out if m.frame in rx]
    msgs.sort(key=lambda m: (m.rx, m.radar))
    return msgs, stats


def write_ld2450(
    sim: Simulation,
    out_dir: str | Path,
    *,
    byte_error_rate: float = 0.0,
    points_only: bool = False,
    seed: int = 0,
) -> dict[str, Path]:
    """Write each module's UART bytes (``NAME.ld2450.bin``), ``ld2450.json`` (each
    capture's file and ``t0``), and ``recording.jsonl`` (:func:`module_recording`: what
    ``oracle import-ld2450`` makes of the captures), ``truth.csv`` and ``poses.json``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    caps = ld2450_captures(sim, byte_error_rate=byte_error_rate, rng=np.random.default_rng(seed))
    paths: dict[str, Path] = {}
    index = {"frame_period_s": FRAME_PERIOD_S, "captures": {}}
    for radar, data in caps.items():
        p = paths[radar] = out / f"{radar}.ld2450.bin"
        p.write_bytes(data)
        index["captures"][radar] = {"file": p.name, "t0": capture_t0(sim, radar)}
    paths["index"] = out / "ld2450.json"
    paths["index"].write_text(json.dumps(index, indent=1) + "\n")
    msgs, _ = module_recording(sim, caps, None if points_only else TRACKER)
    paths["recording"] = out / "recording.jsonl"
    write_recording(paths["recording"], msgs, point_decimals=4)
    paths["truth"] = out / "truth.csv"
    write_truth(paths["truth"], sim.truth)
    paths["poses"] = out / "poses.json"
    write_poses(paths["poses"], sim.poses)
    return paths
