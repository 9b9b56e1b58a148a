"""One slot's sensor tracks, as every step of the slot sees them (:class:`SlotTracks`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class SlotTracks:
    """The sensor tracks of slot ``m``, in the central frame, propagated to ``tau``.

    keys : ``radar_index << 32 | track id``; ridx : the radar index; xs, Cs : states and
    covariances; var : the position variance (trace) each radar reported, before
    propagation. midx, found : each track's row in the sensor-track memory and whether it
    has one; ci : the central track (index) it was last fused into (-1: none); recent :
    whether that was within T_th. used : given to a central track this slot; ejected :
    taken off one by the consistency check (another person).
    """

    m: int
    tau: float
    keys: np.ndarray
    ridx: np.ndarray
    xs: np.ndarray
    Cs: np.ndarray
    var: np.ndarray
    midx: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    found: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    ci: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    recent: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    used: np.ndarray = field(init=False)
    ejected: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.used = np.zeros(len(self.keys), dtype=bool)
        self.ejected = np.zeros(len(self.keys), dtype=bool)

    def __len__(self) -> int:
        return len(self.keys)


@dataclass
class Pairs:
    """The slot's sensor-to-center pairs: central track ``pc[k]`` takes sensor track
    ``ps[k]``; ``strike[k]``: slots in a row it has disagreed with another radar's track of
    its central track."""

    pc: np.ndarray
    ps: np.ndarray
    strike: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.strike is None:
            self.strike = np.zeros(len(self.ps), dtype=np.int64)

    def __len__(self) -> int:
        return len(self.pc)

    @classmethod
    def none(cls) -> Pairs:
        return cls(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
