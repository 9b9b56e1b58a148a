"""Latency of the live deployment: the lab's four radars replayed in real time through a
local MQTT broker into the fusion service, in one process (a node's client, the broker
process, the service's client).

Measured: each message's transit from the node's publish to the service's receive (the
node sends a message when the recording says it arrived, stamped with the time it was
recorded, the service stamps ``rx``, on one clock; the recording's own delay is taken off), how late
each fused slot comes out after its deadline ``tau_m + max_latency_s``, and the service's
busy time (inside ``receive`` and ``tick``) against the offline fusion of the recording it
made, timed in the same process (the baseline), whose output must equal the live output.
"""

from __future__ import annotations

import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oracle_radar.fusion import FusionConfig, fuse_messages
from oracle_radar.io.recording import read_recording
from oracle_radar.service.broker import LocalBroker
from oracle_radar.service.bus import RADAR_TOPIC, MqttBus, parse_address
from oracle_radar.service.fusion import FusionService
from oracle_radar.service.node import paced, run_node
from oracle_radar.sim.cache import cached_simulate
from oracle_radar.sim.simulate import Scenario


@dataclass(frozen=True)
class LiveLatency:
    broker: str
    radars: int
    people: int
    data_s: float
    messages: int
    late: int
    slots: int
    transit_p50_ms: float
    transit_p99_ms: float
    slot_delay_p50_ms: float
    slot_delay_p99_ms: float
    busy_s: float  # the service's time in receive() and tick()
    offline_s: float  # fuse_messages of the service's recording, same process
    same_output: bool


def live_latency(scenario: Scenario) -> LiveLatency:
    sim = cached_simulate(scenario)
    ref = sim.sites[0].name
    poses = sim.poses.relative_to(ref).poses
    msgs = [m for m in sim.messages if m.has_tracks]
    T = 1.0 / scenario.radar.frame_rate_hz
    cfg = FusionConfig(slot_s=T)
    emitted: list[tuple[float, float]] = []  # (slot time, wall time when it came out)
    busy = [0.0]
    with tempfile.TemporaryDirectory() as tmp, LocalBroker(Path(tmp) / "broker") as broker:
        record = Path(tmp) / "received.jsonl"
        service = FusionService(
            poses, cfg, record=record, on_slot=lambda s: emitted.append((s.t, time.time()))
        )

        def timed(f, *args):
            t = time.perf_counter()
            f(*args)
            busy[0] += time.perf_counter() - t

        host, port = parse_address(broker.address)
        sub = MqttBus(host, port)
        sub.subscribe(RADAR_TOPIC + "#", lambda topic, p: timed(service.receive, p))
        pub = MqttBus(host, port)
        done = threading.Event()

        def ticker() -> None:
            while not done.wait(T / 4):
                timed(service.tick)

        th = threading.Thread(target=ticker, daemon=True)
        th.start()
        n = run_node(paced(msgs), pub.publish)
        pub.close()
        deadline = time.time() + 10
        while service.received < n and time.time() < deadline:
            time.sleep(0.01)
        time.sleep(3 * cfg.max_latency_s + T)  # the last slots fall due
        done.set()
        th.join()
        sub.close()
        until = service.center.clock
        service.close()
        got = read_recording(record)
        t = time.perf_counter()
        offline, _ = fuse_messages(got, poses, cfg, t0=service.t0, until=until)
        offline_s = time.perf_counter() - t
        same = len(offline) == len(service.slots) and all(
            a.t == b.t and np.array_equal(a.ids, b.ids) and np.array_equal(a.states, b.states)
            for a, b in zip(offline, service.slots, strict=True)
        )
        # the replay keeps the recording's own network delay (rx - t, simulated): take it off
        sim_delay = {(m.radar, m.frame): m.rx - m.t for m in msgs}
        transit = np.array([m.rx - m.t - sim_delay[(m.radar, m.frame)] for m in got]) * 1e3
        delay = np.array([w - (s + cfg.max_latency_s) for s, w in emitted]) * 1e3
        return LiveLatency(
            broker.kind,
            len(sim.sites),
            scenario.n_people,
            scenario.duration_s,
            service.received,
            service.center.stats.late,
            len(service.slots),
            float(np.percentile(transit, 50)),
            float(np.percentile(transit, 99)),
            float(np.percentile(delay, 50)),
            float(np.percentile(delay, 99)),
            busy[0],
            offline_s,
            same,
        )


def format_live(r: LiveLatency) -> str:
    return "\n".join(
        [
            f"{r.radars} radars x {r.people} people, {r.data_s:g} s replayed in real time "
            f"through {r.broker} on loopback:",
            "",
            "| messages | late | slots | transit p50 ms | transit p99 ms | slot out p50 ms "
            "| slot out p99 ms | service busy s | offline fusion s | busy / offline "
            "| live = offline |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
            f"| {r.messages} | {r.late} | {r.slots} | {r.transit_p50_ms:.2f} | "
            f"{r.transit_p99_ms:.2f} | {r.slot_delay_p50_ms:.1f} | {r.slot_delay_p99_ms:.1f} | "
            f"{r.busy_s:.3f} | {r.offline_s:.3f} | {r.busy_s / r.offline_s:.2f} | "
            f"{'yes' if r.same_output else 'NO'} |",
        ]
    )
