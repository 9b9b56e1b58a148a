"""The message bus: MQTT topics and a small client over paho-mqtt.

Topics: ``oracle/radar/<name>`` carries one radar message per MQTT message (the JSON of
the recording format, ``formats.md``); ``oracle/fused`` carries one fused slot per message,
``{"t": tau_m, "tracks": [{"id", "x", "y", "vx", "vy"}, ...]}`` in the central frame. QoS 1
(at least once: the fusion center counts and drops duplicates).
"""

from __future__ import annotations

import threading
from collections.abc import Callable

RADAR_TOPIC = "oracle/radar/"
FUSED_TOPIC = "oracle/fused"


class BusError(RuntimeError):
    """The broker cannot be reached, or refused the connection."""


def parse_address(text: str, default_port: int = 1883) -> tuple[str, int]:
    """``host[:port]`` as ``(host, port)``."""
    host, _, port = text.rpartition(":") if ":" in text else (text, "", "")
    try:
        return (host or "127.0.0.1", int(port) if port else default_port)
    except ValueError:
        raise BusError(f"broker address {text!r}: the port is not a number") from None


class MqttBus:
    """A connected MQTT client: :meth:`publish` bytes, :meth:`subscribe` a handler
    ``handler(topic, payload)`` (called on the client's network thread)."""

    def __init__(self, host: str = "127.0.0.1", port: int = 1883, *, timeout_s: float = 5.0):
        import paho.mqtt.client as mqtt

        self._mqtt = mqtt
        self._handlers: list[tuple[str, Callable[[str, bytes], None]]] = []
        self._ready = threading.Event()
        self._refused: str | None = None
        self.errors = 0  # messages whose handler raised (counted; the client goes on)
        self.last_error: str | None = None
        self._last = None  # the last publish's handle, for close()
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2)
        self.client.on_connect = self._on_connect
        self.client.on_message = self._on_message
        # a broker that restarts is reconnected to within a fraction of a second to 5 s
        self.client.reconnect_delay_set(min_delay=0.2, max_delay=5)
        try:
            self.client.connect(host, port)
        except OSError as exc:
            raise BusError(f"cannot reach the broker at {host}:{port}: {exc}") from None
        self.client.loop_start()
        if not self._ready.wait(timeout_s) or self._refused:
            self.client.loop_stop()
            why = self._refused or f"no answer in {timeout_s:g} s"
            raise BusError(f"broker at {host}:{port}: {why}")

    def _on_connect(self, client, userdata, flags, reason_code, properties) -> None:
        if reason_code.is_failure:
            self._refused = str(reason_code)
        else:  # (re)subscribe after every (re)connection
            for topic, _ in self._handlers:
                client.subscribe(topic, qos=1)
        self._ready.set()

    def _on_message(self, client, userdata, msg) -> None:
        for topic, handler in self._handlers:
            if self._mqtt.topic_matches_sub(topic, msg.topic):
                try:
                    handler(msg.topic, msg.payload)
                except Exception as exc:  # a handler's bug must not stop the network thread
                    self.errors += 1
                    self.last_error = f"{msg.topic}: {type(exc).__name__}: {exc}"

    def subscribe(self, topic: str, handler: Callable[[str, bytes], None]) -> None:
        self._handlers.append((topic, handler))
        self.client.subscribe(topic, qos=1)

    def publish(self, topic: str, payload: bytes) -> None:
        self._last = self.client.publish(topic, payload, qos=1)

    def close(self, timeout_s: float = 5.0) -> None:
        """Disconnect once the broker has acknowledged what was published (in order, so
        the last acknowledgement stands for all)."""
        last = self._last
        if last is not None:
            try:
                last.wait_for_publish(timeout_s)
            except (RuntimeError, ValueError):
                pass  # not queued (the connection is gone): nothing to wait for
        self.client.disconnect()
        self.client.loop_stop()
