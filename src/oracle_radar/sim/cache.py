"""A disk cache of simulations, so benchmarks generate each sequence once.

Keyed by the scenario's full ``repr`` (every model setting), the package version and a hash
of the simulator's and the per-radar tracker's source code (so a code change never serves a
stale sequence); stored as pickles under ``$ORACLE_CACHE`` or ``~/.cache/oracle-radar``.
Delete the folder to clear it.
"""

from __future__ import annotations

import hashlib
import os
import pickle
from pathlib import Path

from oracle_radar import __version__
from oracle_radar.sim.simulate import Scenario, Simulation, simulate


def _code_hash() -> str:
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for sub in ("sim", "sensor", "filters", "models", "association"):
        for f in sorted((root / sub).glob("*.py")):
            h.update(f.read_bytes())
    return h.hexdigest()[:12]


def cache_dir() -> Path:
    return Path(os.environ.get("ORACLE_CACHE", Path.home() / ".cache" / "oracle-radar"))


def cached_simulate(scenario: Scenario, *, use_cache: bool = True) -> Simulation:
    """:func:`simulate`, memoised on disk."""
    if not use_cache:
        return simulate(scenario)
    key = hashlib.sha256(f"{__version__}|{_code_hash()}|{scenario!r}".encode()).hexdigest()[:24]
    path = cache_dir() / "sim" / f"{key}.pkl"
    if path.exists():
        try:
            with open(path, "rb") as fh:
                return pickle.load(fh)
        except (OSError, pickle.UnpicklingError, EOFError, AttributeError):
            path.unlink(missing_ok=True)  # stale or broken: regenerate
    sim = simulate(scenario)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".tmp{os.getpid()}")
    with open(tmp, "wb") as fh:
        pickle.dump(sim, fh, protocol=pickle.HIGHEST_PROTOCOL)
    tmp.replace(path)
    return sim
