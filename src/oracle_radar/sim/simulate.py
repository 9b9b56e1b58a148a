"""Simulate a deployment: people walking, radars sensing them, per-radar tracking, the
network delivering frames to the fusion center.

The result holds the recording (radar messages with points and the per-radar tracker's
tracks, in arrival order), the ground truth of people at 50 Hz, and the true radar poses.
Everything is drawn from one seed, so a scenario and a seed fix the output exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from oracle_radar.io.poses import PoseSet, write_poses
from oracle_radar.io.recording import RadarMessage, write_recording
from oracle_radar.io.tables import TrackTable, write_truth
from oracle_radar.sensor.plain import TRACKER_KINDS, PlainTracker, firmware_tracks
from oracle_radar.sensor.tracker import RadarTracker, TrackerConfig
from oracle_radar.sim.multipath import GhostEpisode, MultipathModel, draw_episodes
from oracle_radar.sim.people import PeopleMotion, make_motion
from oracle_radar.sim.radar import RadarModel, RadarSimulator
from oracle_radar.sim.scenario import RadarSite, Room, paper_setup, setup_room
from oracle_radar.sim.timing import RadarClock, TimingModel, arrival_delays, draw_clock, frame_times


@dataclass(frozen=True)
class Scenario:
    """What to simulate.

    Parameters
    ----------
    setup : the radar setup, 1 or 2 (the paper's), 3 or 4 (:mod:`oracle_radar.sim.scenario`);
        ignored when ``sites`` is given.
    trajectory : one of :data:`oracle_radar.sim.people.TRAJECTORY_KINDS`.
    n_people : number of people.
    duration_s : sequence length (the paper's sequences are 40 s).
    seed : seed of every random draw.
    truth_rate_hz : rate of the ground-truth table.
    sites, room : an explicit radar layout and room (e.g. :func:`grid_hall`).
    tracker_kind : the per-radar tracker (:data:`oracle_radar.sensor.plain.TRACKER_KINDS`):
        "ours" (:class:`~oracle_radar.sensor.tracker.RadarTracker` with ``tracker``),
        "plain" (:class:`~oracle_radar.sensor.plain.PlainTracker`), or "firmware" (ours,
        re-reported as TI's firmware does: :func:`~oracle_radar.sensor.plain.firmware_tracks`).
    multipath : persistent ghosts (:mod:`oracle_radar.sim.multipath`); None: only the
        radar model's frame-by-frame ghosts.
    """

    setup: int = 1
    trajectory: str = "free"
    n_people: int = 3
    duration_s: float = 40.0
    seed: int = 0
    truth_rate_hz: float = 50.0
    radar: RadarModel = field(default_factory=RadarModel)
    timing: TimingModel = field(default_factory=TimingModel)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    sites: tuple[RadarSite, ...] | None = None
    room: Room | None = None
    multipath: MultipathModel | None = None
    tracker_kind: str = "ours"

    def __post_init__(self) -> None:
        if self.tracker_kind not in TRACKER_KINDS:
            raise ValueError(
                f"tracker_kind must be one of {', '.join(TRACKER_KINDS)}, not {self.tracker_kind!r}"
            )

    def layout(self) -> tuple[Room, list[RadarSite]]:
        room = self.room or setup_room(self.setup)
        sites = list(self.sites) if self.sites is not None else paper_setup(self.setup, room)
        return room, sites


@dataclass(frozen=True, eq=False)
class Simulation:
    """The output of :func:`simulate`.

    Attributes
    ----------
    messages : radar messages in arrival order (``rx`` set), each with ``points`` and the
        per-radar tracker's ``tracks``.
    truth : people's positions at ``truth_rate_hz`` in the world frame.
    poses : the true radar poses in the world frame.
    motion : the underlying people motion (for any-time lookups).
    clocks : each radar's clock.
    ghosts : the persistent ghost episodes (``scenario.multipath``).
    """

    scenario: Scenario
    room: Room
    sites: list[RadarSite]
    messages: list[RadarMessage]
    truth: TrackTable
    poses: PoseSet
    motion: PeopleMotion
    clocks: dict[str, RadarClock]
    ghosts: tuple[GhostEpisode, ...] = ()

    def write(self, out_dir: str | Path) -> dict[str, Path]:
        """Write ``recording.jsonl``, ``truth.csv`` and ``poses.json`` into ``out_dir``."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = {
            "recording": out / "recording.jsonl",
            "truth": out / "truth.csv",
            "poses": out / "poses.json",
        }
        write_recording(paths["recording"], self.messages, point_decimals=4)
        write_truth(paths["truth"], self.truth)
        write_poses(paths["poses"], self.poses)
        return paths


def simulate(scenario: Scenario, *, run_tracker: bool = True) -> Simulation:
    """Run a scenario (see :class:`Scenario`)."""
    rng = np.random.default_rng(scenario.seed)
    room, sites = scenario.layout()
    motion = make_motion(
        scenario.trajectory,
        scenario.n_people,
        scenario.duration_s,
        room=room,
        rng=np.random.default_rng(rng.integers(2**63)),
    )

    # ground truth
    t_truth = np.arange(0.0, scenario.duration_s + 1e-9, 1.0 / scenario.truth_rate_hz)
    xy, _ = motion.at(t_truth)
    n = motion.n_people
    truth = TrackTable(
        np.tile(t_truth, n), np.repeat(np.arange(1, n + 1), len(t_truth)), xy.reshape(-1, 2)
    ).sorted()  # xy is (person, time, 2)

    episodes = []
    if scenario.multipath is not None:  # a stream of its own: the rest is drawn as without
        episodes = draw_episodes(
            scenario.multipath,
            motion.t_s,
            motion.xy_m,
            room.walls(),
            [s.name for s in sites],
            np.random.default_rng([scenario.seed, 7]),
        )

    messages: list[RadarMessage] = []
    clocks: dict[str, RadarClock] = {}
    for site in sites:
        srng = np.random.default_rng(rng.integers(2**63))
        clock = draw_clock(scenario.timing, srng)
        clocks[site.name] = clock
        radar = RadarSimulator(
            site,
            room,
            scenario.radar,
            srng,
            scenario.multipath,
            tuple(e for e in episodes if site.name in e.radars),
        )
        kind = scenario.tracker_kind
        if kind == "plain":
            tracker = PlainTracker(site.name)
        else:
            tracker = RadarTracker(site.name, scenario.tracker)
        t_true = frame_times(
            scenario.duration_s, scenario.radar.frame_rate_hz, scenario.timing, srng
        )
        t_radar = clock.read(t_true)
        delays = arrival_delays(len(t_true), scenario.timing, srng)
        pxy, pv = motion.at(t_true)  # (n, k, 2)
        frames = []
        for k in range(len(t_true)):
            pts = radar.frame(pxy[:, k], pv[:, k], float(t_true[k]))
            pts = np.round(pts, 4)
            t_k = round(float(t_radar[k]), 6)
            if run_tracker:
                msg = tracker.step(t_k, pts, frame=k + 1)
                msg = msg.replace(points=pts)
            else:
                msg = RadarMessage(site.name, t_k, frame=k + 1, points=pts)
            frames.append(msg)
        if run_tracker and kind == "firmware":
            frames = list(firmware_tracks(frames))
        for k, msg in enumerate(frames):
            if np.isfinite(delays[k]):  # lost frames still ran through the radar's tracker
                messages.append(msg.replace(rx=round(float(t_true[k] + delays[k]), 6)))
    messages.sort(key=lambda m: (m.rx, m.radar))
    poses = PoseSet(
        {s.name: s.pose for s in sites},
        reference="world",
        info={s.name: {"height_m": s.height_m} for s in sites},
    )
    return Simulation(
        scenario, room, sites, messages, truth, poses, motion, clocks, tuple(episodes)
    )
