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

PAGE = """<!doctype html>
<html><head><meta charset="utf-8"><title>oracle-radar: live tracks</title>
<style>body{font-family:sans-serif;margin:1em}canvas{border:1px solid #999}
#status{color:#555}td,th{padding:0 .6em;text-align:right}.quiet{color:#b00}</style>
</head>
<body><h1>Fused tracks</h1>
<p id="status">waiting for the first slot</p>
<canvas id="view" width="640" height="480"></canvas>
<ul id="tracks"></ul>
<ul id="zones"></ul>
<table id="radars"><thead><tr><th>radar</th><th>messages/s</th><th>last message s ago</th>
<th>tracks</th></tr></thead><tbody></tbody></table>
<script>
const cv = document.getElementById("view"), g = cv.getContext("2d");
const list = document.getElementById("tracks"), status = document.getElementById("status");
const trail = new Map();  // id -> recent positions
let slots = 0, radars = {}, seen = {}, last = {t: 0, tracks: []}, site = {}, zones = {};
const FOV = 60 * Math.PI / 180, REACH = 6;  // a radar's field of view drawn: +-60 deg, 6 m
async function plan() {  // the floor plan and its zones (with a site file)
  try { site = await (await fetch("site")).json(); } catch (e) {}
  draw(last, false);
}
plan(); setInterval(plan, 10000);
async function zone_counts() {
  try { zones = await (await fetch("zones")).json(); } catch (e) { return; }
  document.getElementById("zones").replaceChildren(...Object.entries(zones).map(([n, z]) => {
    const li = document.createElement("li"); li.className = "zone"; li.dataset.name = n;
    li.dataset.count = z.count; if (z.present) li.classList.add("present");
    li.textContent = `${n}: ${z.count} ${z.count == 1 ? "person" : "people"}`; return li;
  }));
  draw(last, false);
}
zone_counts(); setInterval(zone_counts, 500);
async function poses() {  // the radars (once calibrated, when the service calibrates)
  try { radars = await (await fetch("poses")).json(); } catch (e) {}
  draw(last, false);
}
poses(); setInterval(poses, 2000);
async function status_of_radars() {  // what each radar sent lately
  try { seen = await (await fetch("radars")).json(); } catch (e) { return; }
  const rows = Object.entries(seen).map(([name, r]) => {
    const tr = document.createElement("tr"); tr.className = "radar"; tr.dataset.name = name;
    if (r.age_s > 2) tr.classList.add("quiet");
    for (const v of [name, r.rate_hz.toFixed(1), r.age_s.toFixed(1), r.tracks.length]) {
      const td = document.createElement("td"); td.textContent = v; tr.append(td);
    }
    return tr;
  });
  document.querySelector("#radars tbody").replaceChildren(...rows);
  draw(last, false);
}
status_of_radars(); setInterval(status_of_radars, 1000);
function own_tracks() {  // each radar's latest tracks, mapped with its pose
  const out = [];
  for (const [name, r] of Object.entries(seen)) {
    const p = radars[name]; if (!p) continue;
    const a = p.theta_deg * Math.PI / 180, c = Math.cos(a), s = Math.sin(a);
    for (const [x, y] of r.tracks) out.push([c * x - s * y + p.x, s * x + c * y + p.y]);
  }
  return out;
}
function draw(slot, fresh = true) {
  if (fresh) { slots += 1; last = slot; }
  for (const t of fresh ? slot.tracks : []) {
    const p = trail.get(t.id) || []; p.push([t.x, t.y]); trail.set(t.id, p.slice(-60));
  }
  const live = new Set(slot.tracks.map(t => t.id));
  for (const id of [...trail.keys()]) if (!live.has(id)) trail.delete(id);
  const rs = Object.entries(radars), own = own_tracks();
  const floor = site.floor || [], zs = Object.entries(site.zones || {});
  let pts = [...trail.values()].flat().concat(rs.map(([, r]) => [r.x, r.y]), own);
  if (floor.length) pts = floor.flat();  // a floor plan: its extent, not the tracks'
  else pts = pts.concat(zs.map(([, z]) => z).flat());
  if (!pts.length) pts = [[0, 0]];
  const xs = pts.map(p => p[0]), ys = pts.map(p => p[1]);
  const x0 = Math.min(...xs, 0) - 1, x1 = Math.max(...xs, 0) + 1;
  const y0 = Math.min(...ys, 0) - 1, y1 = Math.max(...ys, 0) + 1;
  const s = Math.min(cv.width / (x1 - x0), cv.height / (y1 - y0));
  const X = x => (x - x0) * s, Y = y => cv.height - (y - y0) * s;
  g.clearRect(0, 0, cv.width, cv.height);
  const poly = q => {
    g.beginPath(); q.forEach(([x, y], k) => k ? g.lineTo(X(x), Y(y)) : g.moveTo(X(x), Y(y)));
    g.closePath();
  };
  g.fillStyle = "#f2f2ee"; g.strokeStyle = "#555";
  for (const room of floor) { poly(room); g.fill(); g.stroke(); }
  for (const [name, r] of floor.length ? rs : []) {  // on a plan: each radar's view
    const a = r.theta_deg * Math.PI / 180 + Math.PI / 2;  // its boresight (+y)
    g.beginPath(); g.moveTo(X(r.x), Y(r.y));
    g.arc(X(r.x), Y(r.y), REACH * s, -(a + FOV), -(a - FOV)); g.closePath();
    g.fillStyle = "rgba(80,120,200,0.08)"; g.fill();
  }
  for (const [name, z] of zs) {  // each zone, with its count
    const n = (zones[name] || {}).count || 0;
    poly(z); g.fillStyle = n ? "rgba(230,150,30,0.25)" : "rgba(0,0,0,0.03)"; g.fill();
    g.strokeStyle = "#c80"; g.stroke(); g.fillStyle = "#840";
    const cx = z.reduce((a, p) => a + p[0], 0) / z.length;
    const cy = z.reduce((a, p) => a + p[1], 0) / z.length;
    g.fillText(`${name}: ${n}`, X(cx) - 12, Y(cy));
  }
  g.fillStyle = g.strokeStyle = "#000";
  if (!rs.length) g.fillRect(X(0) - 4, Y(0) - 4, 8, 8);  // the frame's origin
  for (const [name, r] of rs) {  // each radar, its boresight (+y of its frame) drawn
    const a = r.theta_deg * Math.PI / 180, bx = -Math.sin(a), by = Math.cos(a);
    g.fillRect(X(r.x) - 4, Y(r.y) - 4, 8, 8);
    g.beginPath(); g.moveTo(X(r.x), Y(r.y)); g.lineTo(X(r.x + 0.6 * bx), Y(r.y + 0.6 * by));
    g.stroke(); g.fillText(name, X(r.x) + 6, Y(r.y) + 12);
  }
  g.strokeStyle = "#888";
  for (const [x, y] of own) { g.beginPath(); g.arc(X(x), Y(y), 9, 0, 2 * Math.PI); g.stroke(); }
  for (const [id, p] of trail) {
    g.strokeStyle = g.fillStyle = `hsl(${(id * 67) % 360},70%,40%)`;
    g.beginPath(); p.forEach(([x, y], k) => k ? g.lineTo(X(x), Y(y)) : g.moveTo(X(x), Y(y)));
    g.stroke(); const [x, y] = p[p.length - 1];
    g.beginPath(); g.arc(X(x), Y(y), 6, 0, 2 * Math.PI); g.fill();
    g.fillText(String(id), X(x) + 8, Y(y) - 8);
  }
  list.replaceChildren(...slot.tracks.map(t => {
    const li = document.createElement("li"); li.className = "track"; li.dataset.id = t.id;
    li.textContent = `track ${t.id}: x ${t.x.toFixed(2)} m, y ${t.y.toFixed(2)} m`;
    return li;
  }));
  if (!fresh) return;
  status.textContent = `t = ${slot.t.toFixed(2)} s, ${slot.tracks.length} tracks, ${slots} slots`;
  status.dataset.slots = slots;
}
new EventSource("events").onmessage = e => draw(JSON.parse(e.data));
</script></body></html>
"""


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
        view = self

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
                if path == "/":
                    self._send(200, "text/html; charset=utf-8", PAGE.encode())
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
