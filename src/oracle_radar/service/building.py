"""A building on the bus: each area's fusion service (``oracle serve --site S --area A``)
publishes its slots, with covariances, on ``oracle/<site>/areas/<area>/fused``; the map
service (``oracle map --site S``) joins them with the
:class:`~oracle_radar.fusion.building.BuildingMap` and publishes the building's tracks, one
id per person, on ``oracle/<site>/tracks`` (the ``oracle/fused`` payload), with the site's
zones and their Home Assistant topics.

A slot of the map is stepped once every area that has spoken in the last ``quiet_s`` has
sent it, or ``max_latency_s`` after the first area sent it (an area that went quiet does not
hold the building up); a slot that arrives after its slot was stepped is late (dropped,
counted), as are payloads that do not parse and areas the site does not list.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from oracle_radar.fusion.building import BuildingMap
from oracle_radar.fusion.slot import SlotOutput


def area_topic(site: str, area: str) -> str:
    return f"oracle/{site}/areas/{area}/fused"


def tracks_topic(site: str) -> str:
    return f"oracle/{site}/tracks"


def area_slot_json(slot: SlotOutput) -> bytes:
    """An area's fused slot: the ``oracle/fused`` payload with each track's covariance
    ``P`` (4x4, row-major) for the map's association and fusion."""
    tracks = [
        {"id": int(i), "x": float(x[0]), "y": float(x[1]), "vx": float(x[2]),
         "vy": float(x[3]), "P": [float(v) for v in C.ravel()]}
        for i, x, C in zip(slot.ids, slot.states, slot.covs, strict=True)
    ]  # fmt: skip
    return json.dumps({"t": slot.t, "tracks": tracks}, separators=(",", ":")).encode()


def parse_area_slot(payload: bytes) -> SlotOutput:
    """An area's slot from its payload; ValueError naming what is wrong."""
    try:
        obj = json.loads(payload)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"not JSON ({exc})") from None
    if not isinstance(obj, dict) or not isinstance(obj.get("tracks"), list):
        raise ValueError("expected {t, tracks: [...]}")
    t = obj.get("t")
    if isinstance(t, bool) or not isinstance(t, int | float) or not math.isfinite(t):
        raise ValueError("t: required, a finite number")
    ids, xs, Ps = [], [], []
    for k, tr in enumerate(obj["tracks"]):
        try:
            ids.append(int(tr["id"]))
            xs.append([float(tr[f]) for f in ("x", "y", "vx", "vy")])
            P = np.asarray(tr["P"], dtype=float).reshape(4, 4)
        except (KeyError, TypeError, ValueError):
            raise ValueError(f"tracks[{k}]: needs id, x, y, vx, vy and P (16 numbers)") from None
        if not (np.isfinite(xs[-1]).all() and np.isfinite(P).all()):
            raise ValueError(f"tracks[{k}]: not finite")
        if not np.allclose(P, P.T, atol=1e-9) or np.linalg.eigvalsh(P).min() < 0:
            raise ValueError(f"tracks[{k}]: P is not symmetric positive semi-definite")
        Ps.append(P)
    return SlotOutput(
        float(t),
        np.array(ids, dtype=np.int64),
        np.array(xs, dtype=float).reshape(-1, 4),
        np.array(Ps, dtype=float).reshape(-1, 4, 4),
    )


@dataclass
class MapStats:
    received: int = 0
    accepted: int = 0
    malformed: int = 0
    late: int = 0
    unknown_area: int = 0
    slots: int = 0
    waited: int = 0  # slots stepped without an area that had spoken lately

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


class MapService:
    """The building map on the bus (module text): :meth:`receive` each area payload,
    :meth:`tick` now and then; ``on_slot`` hears every building slot."""

    def __init__(
        self,
        site,
        slot_s: float,
        *,
        max_latency_s: float = 0.2,
        quiet_s: float = 2.0,
        on_slot: Callable[[SlotOutput], None] = lambda s: None,
        clock: Callable[[], float] = time.time,
    ) -> None:
        from oracle_radar.fusion import kernels

        kernels.warm_up()  # now, not in the first slots with tracks (they would come late)
        self.site, self.T = site, float(slot_s)
        self.max_latency_s, self.quiet_s = float(max_latency_s), float(quiet_s)
        self.on_slot, self.clock = on_slot, clock
        floors = {n: a.floor for n, a in site.areas.items() if a.floor is not None}
        self.map = BuildingMap(slot_s=self.T, floors=floors)
        self.pending: dict[int, dict[str, SlotOutput]] = {}
        self.first_rx: dict[int, float] = {}
        self.heard: dict[str, float] = {}  # area -> when it last spoke
        self.done = -(2**62)  # the last slot stepped
        self.stats = MapStats()
        self.last_rx: float | None = None
        self._lock = threading.RLock()  # the bus's thread receives, the caller's ticks

    def receive(self, payload: bytes, topic: str) -> bool:
        """One area payload off ``oracle/<site>/areas/<area>/fused``; whether it was taken."""
        with self._lock:
            return self._receive(payload, topic)

    def _receive(self, payload: bytes, topic: str) -> bool:
        now = self.clock()
        self.stats.received += 1
        self.last_rx = now
        parts = topic.split("/")
        area = parts[3] if len(parts) == 5 else ""
        if area not in self.site.areas:
            self.stats.unknown_area += 1
            return False
        try:
            slot = parse_area_slot(payload)
        except ValueError:
            self.stats.malformed += 1
            return False
        k = round(slot.t / self.T)
        if k <= self.done:
            self.stats.late += 1
            return False
        self.stats.accepted += 1
        self.heard[area] = now
        self.pending.setdefault(k, {})[area] = slot
        self.first_rx.setdefault(k, now)
        self._tick(now)
        return True

    def tick(self, now: float | None = None) -> None:
        """Step every slot that is complete or has waited ``max_latency_s``, in order."""
        with self._lock:
            self._tick(self.clock() if now is None else now)

    def _tick(self, now: float) -> None:
        live = {a for a, t in self.heard.items() if now - t <= self.quiet_s}
        for k in sorted(self.pending):
            complete = live <= set(self.pending[k])
            if not (complete or now - self.first_rx[k] >= self.max_latency_s):
                break
            self.stats.waited += not complete
            outs = self.pending.pop(k)
            self.first_rx.pop(k)
            self.done = k
            self.stats.slots += 1
            self.on_slot(self.map.step(k * self.T, outs))
