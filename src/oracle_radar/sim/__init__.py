"""The simulator: rooms and radar layouts, people's walks, the radar point-cloud model,
clocks and network, and :func:`simulate` that ties them together."""

from oracle_radar._lazy import lazy_exports

#: Where each name of the package lives: imported on first use, so that a command that
#: needs one part does not pay for the others (SciPy's image filters, Numba's kernels).
_WHERE = {
    "TRAJECTORY_KINDS": "oracle_radar.sim.kinds",
    "make_motion": "oracle_radar.sim.people",
    "RadarModel": "oracle_radar.sim.radar",
    "RadarSite": "oracle_radar.sim.scenario",
    "Room": "oracle_radar.sim.scenario",
    "grid_hall": "oracle_radar.sim.scenario",
    "paper_setup": "oracle_radar.sim.scenario",
    "Scenario": "oracle_radar.sim.simulate",
    "Simulation": "oracle_radar.sim.simulate",
    "simulate": "oracle_radar.sim.simulate",
    "TimingModel": "oracle_radar.sim.timing",
}


__getattr__, __dir__ = lazy_exports(__name__, _WHERE)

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
