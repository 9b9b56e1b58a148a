"""The message bus: MQTT topics and a small client over paho-mqtt.

Topics: ``oracle/radar/<name>`` carries one radar message per MQTT message (the JSON of
the recording format, ``formats.md``); ``oracle/fused`` carries one fused slot per message,
``{"t": tau_m, "tracks": [{"id", "x", "y", "vx", "vy"}, ...]}`` in the central frame. QoS 1
(at least once: the fusion center counts and drops duplicates).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from dataclasses import dataclass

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


@dataclass(frozen=True)
class MqttAuth:
    """How a client proves who it is and protects what it sends: an account (``username``,
    ``password``) and TLS (``ca``: the CA file that signed the broker's certificate, which
    turns TLS on; ``cert`` / ``key``: a client certificate, where the broker asks for
    one). Never put the password on a command line: read it from a file or the
    environment (:func:`read_password`)."""

    username: str | None = None
    password: str | None = None
    ca: str | None = None
    cert: str | None = None
    key: str | None = None

    def __post_init__(self) -> None:
        if self.password is not None and self.username is None:
            raise BusError("a password needs a username")
        if (self.cert is None) != (self.key is None):
            raise BusError("a client certificate needs its key, and a key its certificate")
        if self.cert is not None and self.ca is None:
            raise BusError("a client certificate needs TLS: give the broker's CA file too")

    @property
    def tls(self) -> bool:
        return self.ca is not None


#: The environment variable a client's password may come from (instead of a file).
PASSWORD_ENV = "ORACLE_MQTT_PASSWORD"


def read_password(path: str | None) -> str | None:
    """The password in the file ``path`` (its first line), else in $ORACLE_MQTT_PASSWORD,
    else None."""
    if path is not None:
        try:
            with open(path, encoding="utf-8") as fh:
                return fh.readline().rstrip("\r\n")
        except OSError as exc:
            raise BusError(f"password file {path}: {exc.strerror or exc}") from None
    return os.environ.get(PASSWORD_ENV)


def _no_delay(client, userdata, sock) -> None:
    """Small messages go at once: with Nagle's algorithm on, a slot's message can wait for
    the acknowledgement of the one before (up to the peer's delayed ACK, 40 ms on Linux)."""
    import socket

    try:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    except (OSError, AttributeError):  # (a WebSocket or a socket that is not TCP)
        pass


class MqttBus:
    """A connected MQTT client: :meth:`publish` bytes, :meth:`subscribe` a handler
    ``handler(topic, payload)`` (called on the client's network thread); ``auth``: the
    account and TLS (:class:`MqttAuth`)."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 1883,
        *,
        timeout_s: float = 5.0,
        auth: MqttAuth | None = None,
        session: str | None = None,
        will: tuple[str, bytes] | None = None,
        transport: str = "tcp",
    ):
        """``session``: a client id whose session the broker keeps across disconnections
        (clean session off): its subscriptions, and the QoS 1 messages that arrive for it
        while it is away, delivered when it is back (a broker with ``persistence true``
        keeps them across its own restart too). None: a fresh session each time.
        ``will``: ``(topic, payload)`` the broker publishes (retained) if this client
        vanishes without saying goodbye. ``transport``: ``"tcp"`` or ``"websockets"``
        (MQTT over WebSocket, for brokers behind a web proxy)."""
        if transport not in ("tcp", "websockets"):
            raise BusError(f"transport must be tcp or websockets, not {transport!r}")
        self._transport = transport
        import paho.mqtt.client as mqtt

        self._mqtt = mqtt
        self._handlers: list[tuple[str, Callable[[str, bytes], None]]] = []
        self._ready = threading.Event()
        self._refused: str | None = None
        self.errors = 0  # messages whose handler raised (counted; the client goes on)
        self.last_error: str | None = None
        self._unacked: set[int] = set()  # mids of messages the broker has not acknowledged
        self._early: set[int] = set()  # mids acknowledged before publish() noted them
        self._unacked_lock = threading.Lock()
        self._all_acked = threading.Event()
        self._all_acked.set()
        self._suback_waits: dict[int, threading.Event] = {}  # subscriptions waited for
        self._early_subacks: set[int] = set()  # acknowledged before subscribe() waited
        self._suback_lock = threading.Lock()
        self._auth = auth or MqttAuth()
        if session is not None:  # what an earlier run left in its session is not this run's
            self._clear(host, port, session, timeout_s)
        self.client = self._client(session, clean=session is None)
        self.client.on_connect = self._on_connect
        self.client.on_message = self._on_message
        self.client.on_publish = self._on_publish
        self.client.on_subscribe = self._on_subscribe
        self.client.on_socket_open = _no_delay
        if will is not None:
            self.client.will_set(will[0], will[1], qos=1, retain=True)
        # a broker that restarts is reconnected to within a fraction of a second to 5 s
        self.client.reconnect_delay_set(min_delay=0.2, max_delay=5)
        try:
            self.client.connect(host, port)
        except OSError as exc:  # (ssl.SSLError among them: a certificate not trusted)
            raise BusError(f"cannot reach the broker at {host}:{port}: {exc}") from None
        self.client.loop_start()
        if not self._ready.wait(timeout_s) or self._refused:
            self.client.loop_stop()
            why = (
                f"refused the connection: {self._refused}"
                if self._refused
                else f"no answer in {timeout_s:g} s"
            )
            raise BusError(f"broker at {host}:{port}: {why}")

    def _client(self, session: str | None, clean: bool):
        mqtt, auth = self._mqtt, self._auth
        kw = {} if session is None else {"client_id": session, "clean_session": clean}
        client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, transport=self._transport, **kw)
        if auth.username is not None:
            client.username_pw_set(auth.username, auth.password)
        if auth.tls:
            import ssl

            try:
                client.tls_set(ca_certs=auth.ca, certfile=auth.cert, keyfile=auth.key)
            except (OSError, ssl.SSLError, ValueError) as exc:
                raise BusError(f"TLS files ({auth.ca}, {auth.cert}, {auth.key}): {exc}") from None
        return client

    def _clear(self, host: str, port: int, session: str, timeout_s: float) -> None:
        """Connect once as ``session`` with a clean session, and leave: the broker forgets
        what an earlier run of this client left waiting in the session."""
        client = self._client(session, clean=True)
        done = threading.Event()
        why: list[str] = []

        def on_connect(c, u, flags, reason_code, properties) -> None:
            if reason_code.is_failure:
                why.append(f"refused the connection: {reason_code}")
            done.set()

        client.on_connect = on_connect
        try:
            client.connect(host, port)
        except OSError as exc:
            raise BusError(f"cannot reach the broker at {host}:{port}: {exc}") from None
        client.loop_start()
        try:
            if not done.wait(timeout_s) or why:
                raise BusError(f"broker at {host}:{port}: {why[0] if why else 'no answer'}")
            client.disconnect()
        finally:
            client.loop_stop()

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

    def _on_subscribe(self, client, userdata, mid, reason_codes, properties) -> None:
        with self._suback_lock:
            if mid in self._suback_waits:
                self._suback_waits[mid].set()
            else:
                if len(self._early_subacks) > 4096:  # (nobody waits for old ones)
                    self._early_subacks.clear()
                self._early_subacks.add(mid)

    def subscribe(
        self, topic: str, handler: Callable[[str, bytes], None], *, wait_s: float | None = None
    ) -> bool:
        """Call ``handler(topic, payload)`` for every message on ``topic`` (MQTT wildcards
        allowed), from now on and after every reconnection. With ``wait_s``: wait up to that
        long for the broker's acknowledgement, after which every message published to the
        topic reaches the handler; returns whether it came (True without ``wait_s``)."""
        self._handlers.append((topic, handler))
        _, mid = self.client.subscribe(topic, qos=1)
        if wait_s is None:
            return True
        with self._suback_lock:
            if mid in self._early_subacks:
                self._early_subacks.discard(mid)
                return True
            done = self._suback_waits[mid] = threading.Event()
        try:
            return done.wait(wait_s)
        finally:
            with self._suback_lock:
                self._suback_waits.pop(mid, None)

    def publish(self, topic: str, payload: bytes, *, retain: bool = False) -> None:
        """Send ``payload`` (QoS 1; ``retain``: the broker keeps it for later subscribers).
        While the broker is away the client keeps it, and sends it once it is back."""
        # (not under the lock: paho calls on_publish holding its own, which publish takes)
        mid = self.client.publish(topic, payload, qos=1, retain=retain).mid
        with self._unacked_lock:
            if mid in self._early:  # acknowledged before we got here
                self._early.discard(mid)
            else:
                self._unacked.add(mid)
                self._all_acked.clear()

    def _on_publish(self, client, userdata, mid, reason_code, properties) -> None:
        with self._unacked_lock:
            if mid in self._unacked:
                self._unacked.discard(mid)
                if not self._unacked:
                    self._all_acked.set()
            else:
                self._early.add(mid)

    @property
    def unacknowledged(self) -> int:
        """Messages published that the broker has not acknowledged yet."""
        with self._unacked_lock:
            return len(self._unacked)

    def close(self, timeout_s: float = 5.0) -> None:
        """Disconnect once the broker has acknowledged everything published (waiting up to
        ``timeout_s``: a broker that is away may come back meanwhile, and the client sends
        what it kept)."""
        self._all_acked.wait(timeout_s)
        self.client.disconnect()
        self.client.loop_stop()
