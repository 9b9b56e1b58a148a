// The live view: draws each fused slot from /events on the floor plan (/site), with the
// radars (/poses, /radars) and zones (/zones).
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
