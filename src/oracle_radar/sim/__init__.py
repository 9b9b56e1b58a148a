"""The simulator: rooms and radar layouts, people's walks, the radar point-cloud model,
clocks and network, and :func:`simulate` that ties them together."""

from oracle_radar.sim.people import TRAJECTORY_KINDS, make_motion
from oracle_radar.sim.radar import RadarModel
from oracle_radar.sim.scenario import RadarSite, Room, grid_hall, paper_setup
from oracle_radar.sim.simulate import Scenario, Simulation, simulate
from oracle_radar.sim.timing import TimingModel

__all__ = [
    "TRAJECTORY_KINDS",
    "RadarModel",
    "RadarSite",
    "Room",
    "Scenario",
    "Simulation",
    "TimingModel",
    "grid_hall",
    "make_motion",
    "paper_setup",
    "simulate",
]
