"""Latency and accuracy of the live deployment: the lab's four radars replayed in real time
through a local MQTT broker into the fusion service: the node in a process of its own (as
a deployment runs it, beside the radar), the broker in its own, the service in this one.

Measured: each message's transit from the node's publish to the service's receive (the
node sends a message when the recording says it arrived, stamped with the time it was
recorded; the service stamps ``rx`` on the same clock; the recording's own network delay
is taken off); how late each fused slot comes out after its deadline ``tau_m +
max_latency_s``; the service's busy time (inside ``post`` and ``tick``, wall and its
threads' CPU time) and its process's CPU time over the run (every thread: the MQTT
client's network loop, the ticks) against the offline fusion of the recording it made,
timed in the same process (the baseline), whose output must equal the live output; the
same messages posted and ticked in one thread without the broker, at the live pace and
back to back (what the broker and threads cost, and what doing the work in bursts of a
millisecond costs against doing it at once); the live output's MOTA against
the truth, beside the offline fusion of the simulated recording with true poses; with
``calibrate_s``, the errors of the poses the service found itself.
"""

from __future__ import annotations

import multiprocessing
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oracle_radar.bench.speed import score_in_world
from oracle_radar.fusion import FusionConfig, fuse_messages, kernels, slots_to_table
from oracle_radar.io.recording import read_recording
from oracle_radar.service.broker import LocalBroker
from oracle_radar.service.bus import RADAR_TOPIC, MqttBus, parse_address
from oracle_radar.service.calibrating import CalibratingService
from oracle_radar.service.fusion import TICK_S, FusionService, next_wait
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
    cpu_s: float  # the service process's CPU time from the first publish to the last slot
    offline_s: float  # fuse_messages of the service's recording, same process
    same_output: bool
    # the service's own CPU time in post() and tick() (its threads' time, not waits)
    busy_cpu_s: float = float("nan")
    # the recording posted and ticked in this thread, no broker: at the live pace (each
    # message at its arrival, each tick when due) and back to back (``_in_process``)
    paced_cpu_s: float = float("nan")
    burst_cpu_s: float = float("nan")
    mota: float = float("nan")  # of the live output against the truth
    offline_mota: float = float("nan")  # of oracle fuse of the recording, true poses
    calibrate_s: float | None = None  # the service calibrated itself from this much
    placed: int = 0  # radars placed (reference included)
    pos_err_max_m: float = float("nan")  # of the poses it found, against the truth
    theta_err_max_deg: float = float("nan")


def _secure_broker(tmp: Path, radars: list[str]):
    """A mosquitto as ``oracle broker-setup`` writes it (an account per radar node and for
    the service, the ACL, a TLS listener with a CA made here), and each account's auth."""
    import getpass

    from oracle_radar.service.broker import (
        FUSION_ACCOUNT,
        free_port,
        make_certificates,
        write_broker_setup,
    )
    from oracle_radar.service.bus import MqttAuth, read_password

    tls = make_certificates(tmp / "tls")
    port = free_port()
    files = write_broker_setup(
        tmp / "setup", radars, port=port, bind="127.0.0.1", tls_cert=tls["cert"],
        tls_key=tls["key"], run_as=getpass.getuser(),
    )  # fmt: skip
    auth = {a: MqttAuth(a, read_password(str(f)), ca=tls["ca"]) for a, f in files.items()}
    broker = LocalBroker(tmp / "broker", port=port, config=tmp / "setup" / "mosquitto.conf")
    return broker, auth, FUSION_ACCOUNT


def live_latency(
    scenario: Scenario, calibrate_s: float | None = None, secure: bool = False
) -> LiveLatency:
    """The figures of the module docstring; with ``calibrate_s`` the service is given no
    poses and calibrates itself from that many seconds of arrivals first; with ``secure``
    through a broker with accounts, an ACL and TLS (``oracle broker-setup``), each radar
    published by a client of its own account."""
    sim = cached_simulate(scenario)
    ref = sim.sites[0].name
    truth_poses = sim.poses.relative_to(ref)
    poses = truth_poses.poses
    msgs = [m for m in sim.messages if m.has_tracks]
    T = 1.0 / scenario.radar.frame_rate_hz
    cfg = FusionConfig(slot_s=T)
    emitted: list[tuple[float, float]] = []  # (slot time, wall time when it came out)
    busy = [0.0, 0.0]  # wall and thread CPU time in post() and tick()
    names = [site.name for site in sim.sites]
    with tempfile.TemporaryDirectory() as tmp:
        if secure:
            broker, auth, fusion = _secure_broker(Path(tmp), names)
        else:
            broker, auth, fusion = LocalBroker(Path(tmp) / "broker"), {}, None
        with broker:
            return _run(scenario, sim, msgs, poses, truth_poses, cfg, T, calibrate_s, ref,
                        Path(tmp), broker, auth, fusion, emitted, busy)  # fmt: skip


def _run(scenario, sim, msgs, poses, truth_poses, cfg, T, calibrate_s, ref, tmp, broker,
         auth, fusion, emitted, busy) -> LiveLatency:  # fmt: skip
    record = tmp / "received.jsonl"

    def on_slot(s) -> None:
        emitted.append((s.t, time.time()))

    if calibrate_s is None:
        service = FusionService(poses, cfg, record=record, on_slot=on_slot)
    else:
        service = CalibratingService(
            cfg, reference=ref, every_s=calibrate_s, record=record, on_slot=on_slot
        )

    def timed(f, *args):
        t, c = time.perf_counter(), time.thread_time()
        f(*args)
        busy[0] += time.perf_counter() - t
        busy[1] += time.thread_time() - c

    host, port = parse_address(broker.address)
    ctx = multiprocessing.get_context("spawn")
    ready, go, sent = ctx.Event(), ctx.Event(), ctx.Queue()
    node = ctx.Process(
        target=_node, args=(scenario, host, port, {r: auth.get(r) for r in poses}, ready, go, sent)
    )
    node.start()
    sub = MqttBus(host, port, auth=auth.get(fusion))
    sub.subscribe(RADAR_TOPIC + "#", lambda topic, p: timed(service.post, p, topic))
    done = threading.Event()

    def ticker() -> None:  # as oracle serve's timer
        while not done.wait(next_wait(service, TICK_S)):
            timed(service.tick)

    th = threading.Thread(target=ticker, daemon=True)
    th.start()
    if not ready.wait(120):
        node.kill()
        raise RuntimeError("the node process did not connect to the broker")
    cpu0 = time.process_time()
    go.set()
    n = sent.get(timeout=scenario.duration_s + 120)
    node.join()
    deadline = time.time() + 10
    while service.received < n and time.time() < deadline:
        time.sleep(0.01)
    time.sleep(3 * cfg.max_latency_s + T)  # the last slots fall due
    done.set()
    th.join()
    cpu_s = time.process_time() - cpu0
    sub.close()
    until = service.until
    service.close()
    got = read_recording(record)
    used = poses if calibrate_s is None else service.poses_.poses
    t = time.perf_counter()
    offline, _ = fuse_messages(
        [m for m in got if m.radar in used], used, cfg, t0=service.t0, until=until
    )
    offline_s = time.perf_counter() - t
    same = _same_slots(offline, service.slots)
    # the replay keeps the recording's own network delay (rx - t, simulated): take it off
    sim_delay = {(m.radar, m.frame): m.rx - m.t for m in msgs}
    transit = np.array([m.rx - m.t - sim_delay[(m.radar, m.frame)] for m in got]) * 1e3
    # how late slots come out once the service fuses (a self-calibrating service first
    # catches up with the slots of its calibration time, in a burst: left out here)
    start, lat = emitted[0][1], cfg.max_latency_s
    delay = np.array([w - (s + lat) for s, w in emitted if s + lat >= start]) * 1e3
    # accuracy: the node moved every timestamp by one offset (undone here)
    sent = {(m.radar, m.frame): m.t for m in msgs}
    shift = float(np.median([m.t - sent[(m.radar, m.frame)] for m in got]))
    tab = slots_to_table(service.slots)
    tab = type(tab)(tab.t - shift, tab.ids, tab.xy, tab.v)
    mota = score_in_world(sim, tab, ref).mota
    base, _ = fuse_messages(msgs, poses, cfg)
    offline_mota = score_in_world(sim, slots_to_table(base), ref).mota
    extra = {"mota": mota, "offline_mota": offline_mota, "busy_cpu_s": busy[1]}
    if calibrate_s is None:  # the same work without the broker, paced and in a burst
        extra["paced_cpu_s"] = _in_process(got, poses, cfg, tmp, service, paced=True)
        extra["burst_cpu_s"] = _in_process(got, poses, cfg, tmp, service, paced=False)
    if calibrate_s is not None:
        found = service.poses_.poses
        err = [
            (
                np.hypot(p.x_m - poses[r].x_m, p.y_m - poses[r].y_m),
                abs((p.theta_deg - poses[r].theta_deg + 180) % 360 - 180),
            )
            for r, p in found.items()
        ]
        extra.update(
            calibrate_s=calibrate_s,
            placed=len(found),
            pos_err_max_m=float(max(e[0] for e in err)),
            theta_err_max_deg=float(max(e[1] for e in err)),
        )
    return LiveLatency(
        broker.kind + (" with accounts, an ACL and TLS" if auth else ""),
        len(sim.sites),
        scenario.n_people,
        scenario.duration_s,
        service.received,
        service.stats.late,
        len(service.slots),
        float(np.percentile(transit, 50)),
        float(np.percentile(transit, 99)),
        float(np.percentile(delay, 50)),
        float(np.percentile(delay, 99)),
        busy[0],
        cpu_s,
        offline_s,
        same,
        **extra,
    )


def _in_process(got, poses, cfg, tmp: Path, live, *, paced: bool) -> float:
    """The thread CPU time a :class:`FusionService` spends in ``post`` and ``tick`` on the
    messages of its live run ``got``, posted in this thread on a clock of their arrival
    times with no broker: each message at its arrival, each tick when the live timer would
    wake (:func:`next_wait`). ``paced`` sleeps between them as the live run did; else they
    run back to back. The difference is what work in bursts of a millisecond every
    slot costs against the same work done at once (caches and a CPU gone cold between).
    It runs to the live service ``live``'s last clock, and raises where its slots are not
    the live run's: then it did other work."""
    from oracle_radar.service.node import encode

    todo = sorted(((m.rx, RADAR_TOPIC + m.radar, encode(m.replace(rx=None))) for m in got),
                  key=lambda p: p[0])  # fmt: skip
    now = [todo[0][0]]
    svc = FusionService(poses, cfg, clock=lambda: now[0], record=tmp / f"replay-{paced}.jsonl")
    start_wall, start = time.perf_counter(), now[0]
    cpu = 0.0

    def at(when: float, f, *args) -> None:
        nonlocal cpu
        now[0] = when
        if paced and (d := start_wall + (when - start) - time.perf_counter()) > 0:
            time.sleep(d)
        c = time.thread_time()
        f(*args)
        cpu += time.thread_time() - c

    tick_at = now[0] + next_wait(svc, TICK_S)
    for when, topic, payload in todo:
        while tick_at <= when:
            at(tick_at, svc.tick)
            tick_at = now[0] + next_wait(svc, TICK_S)
        at(when, svc.post, payload, topic)
    while tick_at < live.until:
        at(tick_at, svc.tick)
        tick_at = now[0] + next_wait(svc, TICK_S)
    at(live.until, svc.tick)
    svc.close()
    if not _same_slots(svc.slots, live.slots):
        raise RuntimeError("the in-process replay did not give the live run's slots")
    return cpu


def _same_slots(a, b) -> bool:
    return len(a) == len(b) and all(
        x.t == y.t and np.array_equal(x.ids, y.ids) and np.array_equal(x.states, y.states)
        for x, y in zip(a, b, strict=True)
    )


def _node(scenario, host, port, auth, ready, go, sent) -> None:
    """The radar node of the run, in a process of its own: the scenario's track sets
    published at their recorded pace, each radar by its own client where ``auth`` gives
    each an account (else one client for all); how many it published goes to ``sent``."""
    msgs = [m for m in cached_simulate(scenario).messages if m.has_tracks]
    if any(auth.values()):
        pubs = {r: MqttBus(host, port, auth=a) for r, a in auth.items()}
    else:
        pubs = dict.fromkeys(auth, MqttBus(host, port))

    def publish(topic: str, payload: bytes) -> None:
        pubs[topic[len(RADAR_TOPIC) :]].publish(topic, payload)

    kernels.warm_up()
    ready.set()
    go.wait()
    n = run_node(paced(msgs), publish)
    for p in set(pubs.values()):
        p.close()
    sent.put(n)


def format_live(r: LiveLatency) -> str:
    how = (
        "with true poses"
        if r.calibrate_s is None
        else f"calibrating itself from the first {r.calibrate_s:g} s"
    )
    lines = [
        f"{r.radars} radars x {r.people} people, {r.data_s:g} s replayed in real time "
        f"through {r.broker} on loopback, the service {how}:",
        "",
        "| messages | late | slots | transit p50 ms | transit p99 ms | slot out p50 ms "
        "| slot out p99 ms | service busy s | service process CPU s | offline fusion s "
        "| busy / offline | CPU / offline | live = offline | MOTA % live "
        "| MOTA % offline, true poses |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        f"| {r.messages} | {r.late} | {r.slots} | {r.transit_p50_ms:.2f} | "
        f"{r.transit_p99_ms:.2f} | {r.slot_delay_p50_ms:.1f} | {r.slot_delay_p99_ms:.1f} | "
        f"{r.busy_s:.3f} | {r.cpu_s:.3f} | {r.offline_s:.3f} | {r.busy_s / r.offline_s:.2f} | "
        f"{r.cpu_s / r.offline_s:.2f} | "
        f"{'yes' if r.same_output else 'NO'} | {100 * r.mota:.1f} | {100 * r.offline_mota:.1f} |",
    ]
    if r.paced_cpu_s == r.paced_cpu_s:  # not NaN: the in-process replays ran
        off = r.offline_s
        lines += [
            "",
            "The service's CPU time in post() and tick() (its threads' own time, not "
            "waits), against the same messages posted and ticked in one thread with no "
            "broker, at the live pace and back to back, and against the offline fusion "
            "(x: its multiple):",
            "",
            "| live, through the broker | no broker, live pace | no broker, back to back "
            "| offline fusion |",
            "|---|---|---|---|",
            f"| {r.busy_cpu_s:.3f} s ({r.busy_cpu_s / off:.1f}x) | {r.paced_cpu_s:.3f} s "
            f"({r.paced_cpu_s / off:.1f}x) | {r.burst_cpu_s:.3f} s ({r.burst_cpu_s / off:.1f}x) "
            f"| {off:.3f} s (1x) |",
        ]
    if r.calibrate_s is not None:
        lines += [
            "",
            f"Calibrated live: {r.placed} of {r.radars} radars placed, worst error "
            f"{r.pos_err_max_m:.3f} m / {r.theta_err_max_deg:.2f} deg against the truth.",
        ]
    return "\n".join(lines)
