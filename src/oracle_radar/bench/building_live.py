"""``oracle bench building --live``: the floor of :mod:`oracle_radar.bench.building` run as a
deployment would run it, in real time, on this machine.

A central mosquitto where ``oracle map`` runs and, with ``bridged``, one mosquitto per area
bridged to it (:func:`~oracle_radar.service.broker.bridge_lines`, what ``oracle
broker-setup --bridge`` writes); one ``oracle serve --site --area`` process per area on its
area's broker; every radar's recorded track sets published at their recorded pace on the
broker of the first area it belongs to (the bridges carry it to the others). A client on
the central broker hears the areas' slots and the building's tracks. Measured:

- latency: from a slot's end (the fusion's clock, which the paced replay keeps at the wall
  clock) to its arrival at that client, for the areas' slots (an area's own wait for late
  messages, ``--max-latency`` 0.1 s, included) and for the building's tracks (the map's
  wait for every area that spoke lately included), p50 / p99 / max;
- the building's slots heard against the slots of the data, and MOTA / IDF1 of the
  building's tracks against the truth, beside the offline :func:`fuse_areas` of the same
  track sets;
- the CPU seconds of the area and map processes (not the brokers), as real time per core.
"""

from __future__ import annotations

import json
import re
import resource
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oracle_radar.bench.building import tile_areas
from oracle_radar.bench.speed import hall_scenario


@dataclass(frozen=True)
class LiveBuilding:
    radars: int
    people: int
    areas: int
    bridged: bool
    data_s: float
    published: int
    area_slots: int
    building_slots: int
    missing_slots: int  # slots an area published that the building never did
    area_p50_ms: float
    area_p99_ms: float
    building_p50_ms: float
    building_p99_ms: float
    building_max_ms: float
    mota: float
    idf1: float
    offline_mota: float
    offline_idf1: float
    processes_cpu_s: float
    map_summary: str
    killed: str | None = None  # an area whose process was killed mid-run and started again
    killed_at_s: float = float("nan")  # into the data
    restart_s: float = float("nan")  # from the kill to the new process ready
    dark_s: float = float("nan")  # from the kill to the new process's first slot at the centre
    waited: int = 0  # building slots the map stepped without an area that had spoken lately


def _cli(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "oracle_radar.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _percentiles(ms: list[float]) -> tuple[float, float, float]:
    if not ms:
        return (float("nan"),) * 3
    a = np.asarray(ms)
    return float(np.percentile(a, 50)), float(np.percentile(a, 99)), float(a.max())


def live_building(
    n_radars: int,
    n_people: int,
    duration_s: float,
    per_side: int,
    *,
    bridged: bool = True,
    seed: int = 0,
    max_latency_s: float = 0.1,
    kill_at_s: float | None = None,
) -> LiveBuilding:
    """The figures of the module docstring, for the hall cut into ``per_side**2`` areas;
    ``kill_at_s``: that far into the run the first area's process is killed (SIGKILL) and
    the same command started again at once, as a service manager would (systemd's
    ``Restart=always``): how long the area was dark and what the building lost."""
    from oracle_radar.fusion import FusionConfig, slots_to_table
    from oracle_radar.fusion.building import BuildingMap, fuse_areas
    from oracle_radar.io.poses import write_poses
    from oracle_radar.io.recording import median_frame_period
    from oracle_radar.io.tables import TrackTable
    from oracle_radar.metrics.clear import clear_mot, frames_from_tables
    from oracle_radar.service.broker import LocalBroker
    from oracle_radar.service.bus import RADAR_TOPIC, MqttBus, parse_address
    from oracle_radar.service.node import paced, run_node
    from oracle_radar.sim.cache import cached_simulate

    sim = cached_simulate(hall_scenario(n_radars, n_people, duration_s, seed=seed))
    areas = tile_areas(sim.room, sim.sites, per_side)
    msgs = [m for m in sim.messages if m.has_tracks]
    T = median_frame_period(msgs)
    site_name = "hall"
    home = {}  # radar -> the area whose broker it publishes on
    for name, a in areas.items():
        for r in a["radars"]:
            home.setdefault(r, name)
    msgs = [m for m in msgs if m.radar in home]
    procs: list[subprocess.Popen] = []
    with tempfile.TemporaryDirectory() as tmp_:
        tmp = Path(tmp_)
        write_poses(tmp / "poses.json", sim.poses)
        site = tmp / "site.json"
        site.write_text(json.dumps({"name": site_name, "areas": areas}))
        centre = LocalBroker(tmp / "centre")
        brokers: dict[str, LocalBroker] = {}
        listener: subprocess.Popen | None = None
        try:
            for n in areas:
                brokers[n] = LocalBroker(tmp / n, bridge_to=centre.address) if bridged else centre
            # the client that hears what a user of the building would, in its own process
            # (stamped there, away from this one's publishing)
            listener = subprocess.Popen(
                [sys.executable, "-m", "oracle_radar.bench.building_live", centre.address,
                 str(tmp / "heard.jsonl"), f"oracle/{site_name}/tracks",
                 f"oracle/{site_name}/areas/+/fused"],
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            )  # fmt: skip
            if "listening" not in (line := listener.stdout.readline()):
                raise RuntimeError(f"the listener did not start: {line}{listener.stderr.read()}")
            common = ("--site", str(site), "--slot", f"{T:.6f}", "--session", "none")
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            # each process ends once its input has been quiet for a while: long enough
            # that a loaded machine's stall of a few seconds does not end a run early
            area_args = {
                n: ("serve", "--poses", str(tmp / "poses.json"), "--area", n, "--broker",
                    brokers[n].address, "--idle-exit", "4", "--max-latency",
                    f"{max_latency_s:g}", *common)
                for n in areas
            }  # fmt: skip
            procs += [_cli(*args) for args in area_args.values()]
            procs.append(_cli("map", "--broker", centre.address, "--idle-exit", "6", *common))
            for p in procs[:-1]:
                line = p.stdout.readline()
                if "fusing radars" not in line:
                    raise RuntimeError(f"an area's service did not start: {line}{p.stderr.read()}")
            if "building map" not in (line := procs[-1].stdout.readline()):
                raise RuntimeError(f"the map did not start: {line}{procs[-1].stderr.read()}")
            pubs = {n: MqttBus(*parse_address(b.address)) for n, b in brokers.items()}
            shift: list[float] = []
            first = {(m.radar, m.frame): m.t for m in msgs}

            def stamped(it):
                for m in it:
                    if not shift:
                        shift.append(m.t - first[(m.radar, m.frame)])
                    yield m

            def publish(topic: str, payload: bytes) -> None:
                pubs[home[topic[len(RADAR_TOPIC) :]]].publish(topic, payload)

            victim = next(iter(areas))
            kill: dict[str, float] = {}
            dead: list[subprocess.Popen] = []

            def kill_and_restart() -> None:
                kill["t"] = time.time()
                procs[0].kill()
                procs[0].wait()
                dead.append(procs[0])
                procs[0] = _cli(*area_args[victim])
                if "fusing radars" in procs[0].stdout.readline():
                    kill["ready"] = time.time()

            timer = None
            if kill_at_s is not None:
                timer = threading.Timer(kill_at_s, kill_and_restart)
                timer.start()
            published = run_node(stamped(paced(msgs)), publish)
            if timer is not None:
                timer.join()
            for p in set(pubs.values()):
                p.close()
            outs = [p.communicate(timeout=60) for p in procs]
            for p in dead:
                p.communicate(timeout=10)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            for p, (_, err) in zip(procs, outs, strict=True):
                if p.returncode != 0:
                    raise RuntimeError(f"a process failed: {err}")
            listener.send_signal(signal.SIGTERM)
            if listener.wait(30) != 0:
                raise RuntimeError(f"the listener failed: {listener.stderr.read()}")
            heard: dict[str, list[tuple[float, dict]]] = {}
            with open(tmp / "heard.jsonl") as fh:
                for line in fh:
                    at, topic, s = json.loads(line)
                    heard.setdefault(topic, []).append((at, s))
        finally:
            for p in [*procs, *([listener] if listener is not None else [])]:
                if p.poll() is None:
                    p.kill()
            for b in {*brokers.values(), centre}:
                b.close()
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    area_ms, building_ms, building_t, area_t = [], [], [], []
    rows: list[tuple[float, int, float, float]] = []
    for topic, got in heard.items():
        for at, s in got:
            ms = (at - s["t"]) * 1e3
            if topic.endswith("/tracks"):
                building_ms.append(ms)
                building_t.append(s["t"])
                rows += [(s["t"] - shift[0], tr["id"], tr["x"], tr["y"]) for tr in s["tracks"]]
            else:
                area_ms.append(ms)
                area_t.append(s["t"])
    rows.sort()
    arr = np.array(rows, dtype=float).reshape(-1, 4)
    tab = TrackTable(arr[:, 0], arr[:, 1].astype(int), arr[:, 2:4])
    live = clear_mot(frames_from_tables(sim.truth, tab), 0.5)
    floors = {n: np.asarray(a["floor"], dtype=float) for n, a in areas.items()}
    offline = fuse_areas(
        msgs, sim.poses, {n: tuple(a["radars"]) for n, a in areas.items()},
        FusionConfig(slot_s=T), building=BuildingMap(floors=floors),
    )  # fmt: skip
    off = clear_mot(frames_from_tables(sim.truth, slots_to_table(offline.slots)), 0.5)

    def slots_of(ts) -> set[int]:
        return set(np.round(np.array(ts, dtype=float) / T).astype(np.int64).tolist())

    missing = len(slots_of(area_t) - slots_of(building_t))
    a50, a99, _ = _percentiles(area_ms)
    b50, b99, bmax = _percentiles(building_ms)
    summary = outs[-1][0].strip().splitlines()[-1] if outs[-1][0].strip() else ""
    waited = re.search(r"\((\d+) stepped without", summary)
    extra = {"waited": int(waited.group(1)) if waited else 0}
    if kill:
        # the new process's slots (not one the old had in flight when it was killed)
        back = [at for at, _ in heard.get(f"oracle/{site_name}/areas/{victim}/fused", [])
                if at > kill.get("ready", kill["t"])]  # fmt: skip
        extra.update(
            killed=victim,
            killed_at_s=float(kill_at_s),
            restart_s=kill.get("ready", float("nan")) - kill["t"],
            dark_s=(min(back) - kill["t"]) if back else float("inf"),
        )
    return LiveBuilding(
        radars=len(sim.sites),
        people=n_people,
        areas=len(areas),
        bridged=bridged,
        data_s=duration_s,
        published=published,
        area_slots=len(area_ms),
        building_slots=len(building_ms),
        missing_slots=missing,
        area_p50_ms=a50,
        area_p99_ms=a99,
        building_p50_ms=b50,
        building_p99_ms=b99,
        building_max_ms=bmax,
        mota=live.mota,
        idf1=live.idf1,
        offline_mota=off.mota,
        offline_idf1=off.idf1,
        processes_cpu_s=cpu,
        map_summary=summary,
        **extra,
    )


def format_live_building(r: LiveBuilding) -> str:
    how = "one mosquitto per area, bridged to a central one" if r.bridged else "one mosquitto"
    return "\n".join(
        [
            f"{r.radars} radars, {r.people} people, {r.data_s:g} s replayed in real time as "
            f"{r.areas} areas (one oracle serve --area process each) and oracle map, through "
            f"{how}; true poses",
            "",
            "| track sets | areas' slots heard | building slots heard (missing) "
            "| area slot p50 / p99 ms | building slot p50 / p99 / max ms "
            "| MOTA % live (offline) | IDF1 % live (offline) | processes' CPU s "
            "| x real time per core |",
            "|---|---|---|---|---|---|---|---|---|",
            f"| {r.published} | {r.area_slots} | {r.building_slots} ({r.missing_slots}) "
            f"| {r.area_p50_ms:.0f} / {r.area_p99_ms:.0f} "
            f"| {r.building_p50_ms:.0f} / {r.building_p99_ms:.0f} / {r.building_max_ms:.0f} "
            f"| {100 * r.mota:.1f} ({100 * r.offline_mota:.1f}) "
            f"| {100 * r.idf1:.1f} ({100 * r.offline_idf1:.1f}) | {r.processes_cpu_s:.1f} "
            f"| {r.data_s / r.processes_cpu_s:.1f} |",
            "",
            f"map: {r.map_summary}",
        ]
        + (
            []
            if r.killed is None
            else [
                "",
                f"area {r.killed}'s process killed {r.killed_at_s:g} s into the run and started "
                f"again at once (as systemd's Restart=always would): ready after "
                f"{r.restart_s:.1f} s, its slots back at the centre after {r.dark_s:.1f} s; "
                f"the map stepped {r.waited} building slots without it (the other areas' "
                f"output went on: {r.missing_slots} building slots missing)",
            ]
        )
    )


def _listen(address: str, out: str, topics: list[str]) -> None:
    """The listener's process: every message on ``topics`` at ``address``, one JSON line
    ``[arrival, topic, payload]`` each, until SIGTERM."""
    from oracle_radar.service.bus import MqttBus, parse_address

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    got: list[tuple[float, str, bytes]] = []
    client = MqttBus(*parse_address(address))
    for topic in topics:
        client.subscribe(topic, lambda t, p: got.append((time.time(), t, p)))
    print("listening", flush=True)
    stop.wait()
    client.close()
    with open(out, "w") as fh:
        for at, topic, payload in list(got):
            fh.write(json.dumps([at, topic, json.loads(payload)]) + "\n")


if __name__ == "__main__":
    _listen(sys.argv[1], sys.argv[2], sys.argv[3:])
