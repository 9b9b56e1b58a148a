"""The fusion service: the fusion center on the bus.

Every message that arrives is stamped with the service's clock (``rx``), written to the
recording (when asked), and pushed after the center has processed every slot whose deadline
has passed, all under one lock, exactly as :func:`~oracle_radar.fusion.fuse_messages`
replays a recording that has ``rx``. A timer calls :meth:`FusionService.tick` between
messages so that slots are output on time; it cannot change what they contain. Hence
``oracle fuse RECORDING --slot T_c --t0 TAU0`` with the service's slot and tau_0 gives the
service's output exactly (``test_live_service_output_is_reproduced_offline``).
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path

from oracle_radar.fusion import FusionCenter, FusionConfig, SlotOutput
from oracle_radar.io.errors import FormatError
from oracle_radar.io.recording import _open_text, message_to_dict, parse_message
from oracle_radar.models.pose import Pose2D


def slot_json(slot: SlotOutput) -> bytes:
    """A fused slot as the bytes of one ``oracle/fused`` message."""
    tracks = [
        {"id": int(i), "x": float(x[0]), "y": float(x[1]), "vx": float(x[2]), "vy": float(x[3])}
        for i, x in zip(slot.ids, slot.states, strict=True)
    ]
    return json.dumps({"t": slot.t, "tracks": tracks}, separators=(",", ":")).encode()


class FusionService:
    """The fusion center fed from the bus (thread-safe: :meth:`receive` from the network
    thread, :meth:`tick` from a timer). ``on_slot`` gets every slot output, in order."""

    def __init__(
        self,
        poses: Mapping[str, Pose2D],
        config: FusionConfig,
        *,
        clock: Callable[[], float] = time.time,
        record: str | Path | None = None,
        on_slot: Callable[[SlotOutput], None] | None = None,
    ) -> None:
        if config.slot_s is None:
            raise ValueError("a live service needs its slot length (config.slot_s)")
        self.center = FusionCenter(poses, config)
        self.clock = clock
        self.on_slot = on_slot
        self.slots: list[SlotOutput] = []
        self.received = 0
        self.last_rx: float | None = None
        self._lock = threading.Lock()
        self._record = _open_text(Path(record), "w") if record else None

    def _emit(self, out: list[SlotOutput]) -> None:
        self.slots += out
        if self.on_slot is not None:
            for s in out:
                self.on_slot(s)

    def receive(self, payload: bytes, source: str = "mqtt") -> bool:
        """One message off the bus; whether the center accepted it (every rejection is
        counted in ``center.stats``)."""
        with self._lock:
            rx = self.clock()
            self.received += 1
            self.last_rx = rx
            try:
                obj = json.loads(payload)
                if not isinstance(obj, dict):
                    raise ValueError("not a JSON object")
                obj["rx"] = rx
                msg = parse_message(obj, source=source, drop_bad_tracks=True)
            except (ValueError, FormatError, RecursionError):
                self.center.stats.messages += 1
                self.center.stats.malformed += 1
                return False
            if self._record is not None:
                self._record.write(json.dumps(message_to_dict(msg), separators=(",", ":")))
                self._record.write("\n")
            self._emit(self.center.step(rx))
            return self.center.push(msg)

    def tick(self) -> None:
        """Process every slot whose deadline has passed on the service's clock."""
        with self._lock:
            self._emit(self.center.step(self.clock()))

    def close(self) -> None:
        """The end of the run: process the slots still buffered, close the recording."""
        with self._lock:
            self._emit(self.center.flush())
            if self._record is not None:
                self._record.close()
                self._record = None

    @property
    def t0(self) -> float | None:
        """tau_0 of the slot grid (set by the first message)."""
        return self.center.t0
