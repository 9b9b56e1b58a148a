"""The live web view of the fusion service (standard library HTTP, loopback by default).

- ``/``: a page that draws the fused tracks (top-down, the central frame) and lists them,
  updated from ``/events``;
- ``/events``: server-sent events, one ``data: {slot JSON}`` per fused slot (the
  ``oracle/fused`` payload);
- ``/tracks``: the latest slot's JSON; ``/stats``: the fusion center's counters;
  ``/poses``: the radars' poses, ``{name: {"x", "y", "theta_deg"}}`` (empty until known);
  ``/radars``: what each radar has sent (:class:`~oracle_radar.service.fusion.RadarStatus`:
  messages, rate, time since its last message, its latest tracks in its own frame), which
  the page lists in a table and draws, each radar's tracks as rings in the central frame
  once its pose is known: a radar that went quiet, or sees what no other does, shows;
- ``/site``: with a site file, the floor plan (``{"floor": [polygon, ...], "zones": {name:
  polygon}}``), which the page draws under the tracks with each radar's field of view;
  ``/zones``: each zone's count and presence (:class:`~oracle_radar.service.zones.
  ZoneWatch`), listed and written in its zone.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib.resources import files

#: The page and its script and style (package data, ``oracle_radar/service/static``).
STATIC = {
    "/": ("view.html", "text/html; charset=utf-8"),
    "/view.js": ("view.js", "text/javascript; charset=utf-8"),
    "/view.css": ("view.css", "text/css; charset=utf-8"),
}


def static_file(name: str) -> bytes:
    """A file of the page (:data:`STATIC`), read from the package."""
    return (files("oracle_radar.service") / "static" / name).read_bytes()


class LiveView:
    """Serves the page and streams slots to every connected browser. :meth:`publish`
    (thread-safe) hands it each slot's JSON; ``stats()`` gives ``/stats``."""

    def __init__(
        self,
        host: str,
        port: int,
        stats: Callable[[], dict],
        poses: Callable[[], dict] = dict,
        radars: Callable[[], dict] = dict,
        site: Callable[[], dict] = dict,
        zones: Callable[[], dict] = dict,
    ) -> None:
        self._cond = threading.Condition()
        self._latest: bytes = b'{"t": null, "tracks": []}'
        self._seq = 0
        self._closed = False
        self.streams = 0  # event streams open now (browsers watching)
        view = self
        pages = {name: static_file(name) for name, _ in STATIC.values()}

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args) -> None:  # quiet
                pass

            def _send(self, code: int, kind: str, body: bytes) -> None:
                self.send_response(code)
                self.send_header("Content-Type", kind)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

            def do_GET(self) -> None:
                path = self.path.split("?", 1)[0]
                if path in STATIC:
                    name, kind = STATIC[path]
                    self._send(200, kind, pages[name])
                elif path == "/tracks":
                    with view._cond:
                        body = view._latest
                    self._send(200, "application/json", body)
                elif path == "/stats":
                    self._send(200, "application/json", json.dumps(stats()).encode())
                elif path == "/poses":
                    self._send(200, "application/json", json.dumps(poses()).encode())
                elif path == "/radars":
                    self._send(200, "application/json", json.dumps(radars()).encode())
                elif path == "/site":
                    self._send(200, "application/json", json.dumps(site()).encode())
                elif path == "/zones":
                    self._send(200, "application/json", json.dumps(zones()).encode())
                elif path == "/events":
                    view._stream(self)
                else:
                    self._send(404, "text/plain", b"not found\n")

        self.server = ThreadingHTTPServer((host, port), Handler)
        self.server.daemon_threads = True
        self.port = self.server.server_address[1]
        self._thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self._thread.start()

    def _stream(self, h: BaseHTTPRequestHandler) -> None:
        h.send_response(200)
        h.send_header("Content-Type", "text/event-stream")
        h.send_header("Cache-Control", "no-store")
        h.end_headers()
        with self._cond:
            seq = self._seq
            self.streams += 1
            self._cond.notify_all()
        try:
            while True:
                with self._cond:
                    self._cond.wait_for(lambda s=seq: self._seq > s or self._closed, timeout=15)
                    if self._closed:
                        return
                    fresh, seq, body = self._seq > seq, self._seq, self._latest
                # a comment line keeps idle connections open through proxies
                h.wfile.write(b"data: " + body + b"\n\n" if fresh else b": idle\n\n")
                h.wfile.flush()
        except (BrokenPipeError, ConnectionResetError):
            return  # the browser went away
        finally:
            with self._cond:
                self.streams -= 1

    def wait_for_streams(self, n: int = 1, timeout: float = 10.0) -> bool:
        """Wait until ``n`` event streams are open, each past the point from which it is
        sent every slot published (False on timeout or once closed)."""
        with self._cond:
            return self._cond.wait_for(lambda: self.streams >= n or self._closed, timeout) and (
                not self._closed
            )

    def publish(self, slot_json: bytes) -> None:
        with self._cond:
            self._latest = slot_json
            self._seq += 1
            self._cond.notify_all()

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self.server.shutdown()
        self.server.server_close()
