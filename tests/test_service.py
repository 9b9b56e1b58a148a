"""The live deployment: nodes and the fusion service over a real MQTT broker (mosquitto or
amqtt on loopback, the ``broker`` fixture), the web view over real HTTP, a TI radar on a
real pseudo-terminal. Oracles: the offline fusion of the service's own recording (exactly
equal), the truth of the simulated walk, the offline import of the same TI bytes."""

from __future__ import annotations

import dataclasses
import getpass
import itertools
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import run_oracle
from oracle_radar.fusion import FusionConfig
from oracle_radar.io import read_fused, read_poses, read_recording, read_truth, write_poses
from oracle_radar.io.ti import read_ti, read_ti_config, ti_messages
from oracle_radar.metrics.evaluate import evaluate_fused
from oracle_radar.service.bus import RADAR_TOPIC, MqttBus, parse_address
from oracle_radar.service.fusion import FusionService
from oracle_radar.service.web import LiveView


def _oracle_bg(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "oracle_radar.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _get(url: str, timeout: float = 5.0) -> bytes:
    with urllib.request.urlopen(url, timeout=timeout) as r:
        return r.read()


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    d = tmp_path_factory.mktemp("walk")
    p = run_oracle(
        "simulate", "--setup", "1", "--people", "2", "--duration", "5", "--seed", "21",
        "-o", str(d),
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    # fused tracks in r1's frame, as oracle evaluate expects them
    write_poses(d / "poses-r1.json", read_poses(d / "poses.json").relative_to("r1"))
    return d


def test_live_service_output_is_reproduced_offline(walk, broker, tmp_path) -> None:
    """Four radars replayed in real time through the broker into ``oracle serve``: what it
    fuses live equals, byte for byte, ``oracle fuse`` of its recording with the slot grid
    and last clock it prints; it tracks the people as well as fusing the simulated
    recording offline; the live view streams the slots meanwhile.

    The latency budget is 0.5 s, not the default 0.1 s: the walk's own network delays and
    r3's clock (50 ms behind) leave some track sets 45 ms of the 0.1 s, and a machine busy
    with other tests can hold the node, the broker or the service that long; even 0.5 s
    is not always enough on a loaded machine (45 late of 295 in one CI run), so lateness
    is not asserted here, only counted alike live and offline. Being late is tested
    offline (test_offline_run_honours_arrival_times...,
    test_cli_fuse_max_latency_decides_what_is_late) and over a broker restart here."""
    rec, live = tmp_path / "received.jsonl", tmp_path / "live.csv"
    serve = _oracle_bg(
        "serve", "--poses", str(walk / "poses-r1.json"), "--slot", "0.0667", "--broker", broker,
        "--record", str(rec), "-o", str(live), "--idle-exit", "1.5", "--web", "0",
        "--watch-poses", "2", "--max-latency", "0.5",
    )  # fmt: skip
    url = re.search(r"live view on (\S+)", serve.stdout.readline()).group(1)
    assert "fusing radars r1, r2, r3, r4" in serve.stdout.readline()
    assert b"Fused tracks" in _get(url)
    assert set(json.loads(_get(url + "poses"))) == {"r1", "r2", "r3", "r4"}
    events: list[dict] = []

    def listen() -> None:  # a browser's EventSource, in short
        with urllib.request.urlopen(url + "events", timeout=10) as r:
            for line in r:
                if line.startswith(b"data: "):
                    events.append(json.loads(line[6:]))
                    if len(events) >= 20:
                        return

    t = threading.Thread(target=listen, daemon=True)
    t.start()
    n = sum(m.has_tracks for m in read_recording(walk / "recording.jsonl"))
    node = run_oracle("node", "--broker", broker, "--replay", str(walk / "recording.jsonl"))
    assert node.returncode == 0, node.stderr
    assert f"published {n} track sets" in node.stdout
    snapshot = json.loads(_get(url + "tracks"))
    stats = json.loads(_get(url + "stats"))
    seen = json.loads(_get(url + "radars"))
    out, err = serve.communicate(timeout=30)
    t.join(5)
    assert serve.returncode == 0, err
    # every track set arrived; how many were late depends on how busy the machine is (a
    # test of Chromium or of the secure broker on the other worker can hold the service
    # half a second): late ones are counted alike live and offline, which the byte-for-byte
    # comparison below checks
    got = re.search(r"received (\d+) messages, accepted (\d+); late (\d+)", out)
    received, accepted, late = map(int, got.groups())
    assert received == n and accepted + late == n and late < n / 2
    # the watch calibrated the last 2 s every 2 s (on its own thread: nothing was late)
    checks = int(re.search(r"poses watched: (\d+) checks; radars that look moved: none", out)[1])
    assert checks >= 1
    assert stats["accepted"] > 200 and snapshot["t"] is not None
    per_radar = [m.radar for m in read_recording(walk / "recording.jsonl") if m.has_tracks]
    assert {r: v["messages"] for r, v in seen.items()} == {r: per_radar.count(r) for r in seen}
    assert set(seen) == {"r1", "r2", "r3", "r4"} and all(v["rate_hz"] > 5 for v in seen.values())
    assert len(events) >= 20 and all({"t", "tracks"} <= set(e) for e in events)
    assert [e["t"] for e in events] == sorted(e["t"] for e in events)

    cmd = re.search(r"(oracle fuse .*) gives the same fused tracks", out).group(1).split()
    assert cmd[cmd.index("--max-latency") + 1] == "0.5"
    off = tmp_path / "offline.csv"
    p = run_oracle(*cmd[1:], "-o", str(off))
    assert p.returncode == 0, p.stderr
    assert live.read_bytes() == off.read_bytes() and len(read_fused(live)) > 100
    # each radar's latest arrival after its slot's end: the same live and offline, in budget
    waits = [x for x in out.splitlines() if x.startswith("latest arrival")]
    assert waits == [x for x in p.stdout.splitlines() if x.startswith("latest arrival")]
    shown = [float(w) for w in re.findall(r"r\d (-?[\d.]+) s", waits[0])]
    assert len(shown) == 4 and "fused 0.5 s after its end" in waits[0]

    # as good as offline: the node moved every timestamp by one offset; undo it
    sent = read_recording(walk / "recording.jsonl")
    got = read_recording(rec)
    first = {(m.radar, m.frame): m.t for m in sent}
    shift = np.array([m.t - first[(m.radar, m.frame)] for m in got])
    assert np.ptp(shift) < 1e-6  # one offset for every message
    tab = read_fused(live)
    tab = type(tab)(tab.t - shift.mean(), tab.ids, tab.xy, tab.v)
    truth, poses = read_truth(walk / "truth.csv"), read_poses(walk / "poses.json")
    r_live = evaluate_fused(truth, poses, tab, reference="r1")
    ref = tmp_path / "ref.csv"
    p = run_oracle(
        "fuse", str(walk / "recording.jsonl"), "--poses", str(walk / "poses-r1.json"),
        "--slot", "0.0667", "-o", str(ref),
    )  # fmt: skip
    r_off = evaluate_fused(truth, poses, read_fused(ref), reference="r1")
    assert r_live.mota > 0.9 and r_live.mota >= r_off.mota - 0.03


def _feed_serial(node, master: int, slave: int, chunks: list[bytes], gap_s: float):
    """Write ``chunks`` to a pseudo-terminal's master, ``gap_s`` apart, while the node reads
    its slave; then wait for the node to end (its --eof-idle) and return (stdout, stderr)."""
    os.set_blocking(master, False)  # a node that died must fail the test, not hang it
    deadline = time.time() + 60
    for chunk in chunks:
        while chunk:
            assert node.poll() is None and time.time() < deadline, node.stderr.read()
            try:
                chunk = chunk[os.write(master, chunk) :]
            except BlockingIOError:
                time.sleep(0.001)
        time.sleep(gap_s)
    out, err = node.communicate(timeout=30)
    os.close(master)
    os.close(slave)
    return out, err


def _until_delivered(got: list, out: str, timeout_s: float = 10.0) -> int:
    """Wait until the subscriber holds as many messages as the node says it published
    (its "published N track sets"); returns N."""
    n = int(re.search(r"published (\d+) track sets", out)[1])
    deadline = time.time() + timeout_s
    while len(got) < n and time.time() < deadline:
        time.sleep(0.01)
    return n


class _TICliFirmware(threading.Thread):
    """What a TI radar's CLI does on its UART, on the master side of a pseudo-terminal: the
    prompt, each command echoed, then ``Done`` (or ``Error -1`` for the command named
    ``refuse``). The radar's firmware cannot run here, so this stands in for it; the
    serial devices are real. ``started`` is set on ``sensorStart``, ``done`` on the
    ``sensorStop`` after it."""

    def __init__(self, fd: int, slave: int, refuse: str | None = None) -> None:
        import tty

        tty.setraw(slave)  # a UART, not a terminal: no echo of what the radar writes
        super().__init__(daemon=True)
        self.fd, self.refuse = fd, refuse
        self.commands: list[str] = []
        self.started = threading.Event()
        self.done = threading.Event()

    def run(self) -> None:
        buf = b""
        os.write(self.fd, b"\r\nmmwDemo:/>")
        while True:
            try:
                data = os.read(self.fd, 1024)
            except OSError:
                return  # the node closed the port
            if not data:
                return
            buf += data
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                cmd = line.decode().strip()
                if not cmd:
                    continue  # TI's CLI skips empty lines too
                self.commands.append(cmd)
                answer = "Error -1" if cmd.split()[0] == self.refuse else "Done"
                os.write(self.fd, f"{cmd}\r\n{answer}\r\nmmwDemo:/>".encode())
                if cmd == "sensorStart":
                    self.started.set()
                elif cmd == "sensorStop" and self.started.is_set():
                    self.done.set()


def test_node_configures_a_ti_radar_and_reads_it_on_serial_devices(
    shared_data, broker, tmp_path
) -> None:
    """A TI radar on two real pseudo-terminals: the node sends the cfg to the CLI port
    (answered by a stand-in of TI's CLI), then reads the data port, fed the real capture at
    ten times its pace once the radar was started: it publishes what ``oracle import-ti``
    makes of the same bytes, each frame stamped by the node's clock, and stops the radar
    when it ends."""
    import pty

    from oracle_radar.service.node import ti_commands

    cap = shared_data / "ti" / "iwr6843-people-tracking-3d.bin"
    cfg = shared_data / "ti" / "iwr6843-people-tracking-3d.cfg"
    got: list[dict] = []
    host, port = parse_address(broker)
    sub = MqttBus(host, port)
    assert sub.subscribe(
        RADAR_TOPIC + "ti", lambda topic, payload: got.append(json.loads(payload)), wait_s=10
    )
    master, slave = pty.openpty()
    cli_master, cli_slave = pty.openpty()
    radar = _TICliFirmware(cli_master, cli_slave)
    radar.start()
    node = _oracle_bg(
        "node", "--broker", broker, "--ti-serial", os.ttyname(slave), "--radar", "ti",
        "--cfg", str(cfg), "--ti-cli", os.ttyname(cli_slave), "--eof-idle", "1.0",
    )  # fmt: skip
    # the node's open flushes what came before (pyserial), so start once it says it reads
    assert node.stdout.readline().startswith(f"reading {os.ttyname(slave)}")
    assert radar.started.wait(30), node.stderr.read()
    assert node.stdout.readline().startswith(f"configured the radar on {os.ttyname(cli_slave)}")
    data = cap.read_bytes()
    frames = [m.start() for m in re.finditer(re.escape(bytes.fromhex("0201040306050807")), data)]
    chunks = [data[a:b] for a, b in itertools.pairwise([*frames, len(data)])]
    out, err = _feed_serial(node, master, slave, chunks, 0.0055)
    assert node.returncode == 0, err
    _until_delivered(got, out)
    sub.close()
    assert radar.done.wait(10)  # the node's last command (sensorStop) answered
    sent = [c for _, c in ti_commands(cfg)]
    assert radar.commands == [*sent, "sensorStop"] and sent[0] == "sensorStop"
    lines = [t for t in cfg.read_text().splitlines() if t.strip() and not t.startswith("%")]
    assert sent[-1] == "sensorStart" and len(sent) == len(lines) == 34
    os.close(cli_master)
    os.close(cli_slave)
    want = list(
        ti_messages(
            read_ti(cap),
            "ti",
            frame_period_s=0.055,
            elevation_tilt_deg=read_ti_config(cfg).elevation_tilt_deg,
        )
    )
    assert f"published {len(want)} track sets" in out
    assert [m["frame"] for m in got] == [m.frame for m in want]
    assert all(
        [t["id"] for t in m["tracks"]] == w.track_ids.tolist()
        for m, w in zip(got, want, strict=True)
    )
    np.testing.assert_allclose(
        [t["state"] for m in got for t in m["tracks"]],
        np.concatenate([w.states for w in want]),
        atol=1e-4,
    )
    t = np.array([m["t"] for m in got])
    assert (np.diff(t) > 0).all() and abs(t[0] - time.time()) < 60  # the node's clock


def test_node_reads_an_ld2450_on_a_serial_device(broker, tmp_path) -> None:
    """A simulated HLK-LD2450's UART bytes on a real pseudo-terminal at ten times the
    module's pace: the node publishes a track set per frame, stamped by its clock, and
    the tracks are what the per-radar tracker makes of the same frames at those times."""
    import pty

    from oracle_radar.io.ld2450 import FRAME_LEN, TRACKER, LD2450Parser, ld2450_messages
    from oracle_radar.sensor.tracker import track_messages
    from oracle_radar.sim.ld2450 import LD2450_RADAR, ld2450_captures
    from oracle_radar.sim.simulate import Scenario, simulate
    from oracle_radar.sim.timing import TimingModel

    sc = Scenario(
        n_people=2, duration_s=8.0, seed=5, radar=LD2450_RADAR,
        timing=TimingModel(loss_probability=0.0),
    )  # fmt: skip
    data = ld2450_captures(simulate(sc, run_tracker=False))["r2"]
    got: list[dict] = []
    host, port = parse_address(broker)
    sub = MqttBus(host, port)
    assert sub.subscribe(
        RADAR_TOPIC + "m2", lambda topic, payload: got.append(json.loads(payload)), wait_s=10
    )
    master, slave = pty.openpty()
    node = _oracle_bg(
        "node", "--broker", broker, "--ld2450-serial", os.ttyname(slave), "--radar", "m2",
        "--eof-idle", "1.0", "--save-bytes", str(tmp_path / "m2.bin"),
    )  # fmt: skip
    assert node.stdout.readline().startswith(f"reading {os.ttyname(slave)} at 256000 baud")
    chunks = [data[a : a + FRAME_LEN] for a in range(0, len(data), FRAME_LEN)]
    out, err = _feed_serial(node, master, slave, chunks, 0.01)
    assert node.returncode == 0, err
    _until_delivered(got, out)
    sub.close()
    assert (tmp_path / "m2.bin").read_bytes() == data  # the capture, byte for byte
    n = len(data) // FRAME_LEN
    assert f"published {n} track sets" in out and f"{n} of {n} frames kept" in out
    assert [m["frame"] for m in got] == list(range(n))
    t = np.array([m["t"] for m in got])
    assert (np.diff(t) > 0).all() and abs(t[0] - time.time()) < 60  # the node's clock
    frames = LD2450Parser().feed(data)
    want = list(
        track_messages(
            (m.replace(t=tk) for m, tk in zip(ld2450_messages(frames, "m2"), t, strict=True)),
            TRACKER,
        )
    )
    assert [[k["id"] for k in m["tracks"]] for m in got] == [w.track_ids.tolist() for w in want]
    assert sum(len(w.track_ids) for w in want) > n  # people were tracked
    np.testing.assert_allclose(
        [k["state"] for m in got for k in m["tracks"]],
        np.concatenate([w.states for w in want]),
        atol=1e-4,
    )


def test_node_says_which_cfg_line_a_ti_radar_refused(shared_data, tmp_path) -> None:
    """The radar (the stand-in of TI's CLI on a real pseudo-terminal) refuses trackingCfg:
    the node stops there, names the cfg's line and the answer, and reads no data."""
    import pty

    cfg = shared_data / "ti" / "iwr6843-people-tracking-3d.cfg"
    line = next(
        k for k, t in enumerate(cfg.read_text().splitlines(), 1) if t.startswith("trackingCfg")
    )
    master, slave = pty.openpty()
    cli_master, cli_slave = pty.openpty()
    radar = _TICliFirmware(cli_master, cli_slave, refuse="trackingCfg")
    radar.start()
    p = run_oracle(
        "node", "--broker", "127.0.0.1:9", "--ti-serial", os.ttyname(slave), "--radar", "ti",
        "--cfg", str(cfg), "--ti-cli", os.ttyname(cli_slave),
    )  # fmt: skip
    assert p.returncode != 0
    assert (
        f"{cfg}:{line}: the radar answered 'Error -1' to 'trackingCfg 1 2 800 30 46 20 20'"
        in p.stderr
    )
    assert radar.commands[-1].startswith("trackingCfg") and "sensorStart" not in radar.commands
    for fd in (master, slave, cli_master, cli_slave):
        os.close(fd)


def test_ti_configuration_answers_refusals_and_silence() -> None:
    """configure_ti against scripted answers: extra lines and the prompt are read past, an
    unknown command and a radar that stays silent are named with their cfg lines."""
    from oracle_radar.service.node import RadarConfigError, configure_ti

    def radar(answers):
        sent, lines = [], []

        def write(b):
            sent.append(b)
            lines.extend(
                answers.get(b.decode().strip(), ["mmwDemo:/>" + b.decode().strip(), "Done"])
            )

        return sent, write, lambda: lines.pop(0).encode() + b"\n" if lines else b""

    sent, write, readline = radar({"sensorStop": ["Ignored: Sensor is already stopped", "Done"]})
    assert configure_ti(write, readline, [(1, "sensorStop"), (3, "flushCfg")]) == 2
    assert sent == [b"sensorStop\n", b"flushCfg\n"]
    _, write, readline = radar({"fooCfg 1": ["'fooCfg' is not recognized as a CLI command"]})
    with pytest.raises(RadarConfigError, match=r"r1.cfg:7: the radar answered .*not recognized"):
        configure_ti(write, readline, [(2, "flushCfg"), (7, "fooCfg 1")], source="r1.cfg")
    now = [0.0]

    def clock():
        now[0] += 0.5
        return now[0]

    _, write, readline = radar({"sensorStart": []})
    with pytest.raises(RadarConfigError, match=r"cfg:9: no answer to 'sensorStart' in 3 s"):
        configure_ti(write, readline, [(9, "sensorStart")], clock=clock)


def test_service_drops_and_counts_what_it_cannot_read() -> None:
    """Bytes off the bus that are not a radar message are counted, never raised."""
    clock = iter(np.arange(100.0, 200.0, 0.01)).__next__
    svc = FusionService({"r1": read_poses_identity()}, FusionConfig(slot_s=0.1), clock=clock)
    bad = [b"", b"\xff\xfe", b"[1, 2]", b'{"radar": "r1"}', b'{"t": 1}', b"{" * 5000, b"null"]
    assert not any(svc.receive(b) for b in bad)
    ok = {"radar": "r1", "t": 100.0, "tracks": [{"id": 1, "state": [0, 1, 0, 0],
          "cov": np.eye(4).tolist()}]}  # fmt: skip
    assert svc.receive(json.dumps(ok).encode())
    assert svc.center.stats.malformed == len(bad) and svc.center.stats.accepted == 1
    svc.close()
    assert svc.slots and all(np.isfinite(s.states).all() for s in svc.slots)


def read_poses_identity():
    from oracle_radar.models.pose import Pose2D

    return Pose2D(0.0, 0.0, 0.0)


def test_serve_without_a_broker_says_so(tmp_path) -> None:
    poses = tmp_path / "p.json"
    poses.write_text('{"reference": "r1", "radars": {"r1": {"x": 0, "y": 0, "theta_deg": 0}}}')
    p = run_oracle("serve", "--poses", str(poses), "--slot", "0.1", "--broker", "127.0.0.1:1")
    assert p.returncode == 2 and "cannot reach the broker at 127.0.0.1:1" in p.stderr


def test_radar_status_counts_rates_ages_and_latest_tracks() -> None:
    from oracle_radar.io.recording import RadarMessage
    from oracle_radar.service.fusion import RadarStatus

    st_ = RadarStatus(window_s=5.0)
    cov = np.eye(4)[None]
    for k in range(20):  # r1 at 2 Hz for 10 s, then silent; r2 once, with two tracks
        st_.saw(RadarMessage.with_tracks("r1", k * 0.5, [1], [[k, 1, 0, 0]], cov, rx=k * 0.5))
    st_.saw(
        RadarMessage.with_tracks(
            "r2", 9.0, [4, 5], [[1, 2, 0, 0], [3, 4, 0, 0]], cov.repeat(2, 0), rx=9.0
        )
    )
    assert len(st_._radars["r1"]["arrivals"]) == 11  # 4.5-9.5 s kept as they came, no more
    got = st_.as_dict(now=12.0)
    # arrivals at 7.0-9.5 s are inside the last 5 s: 6 of them, 1.2 per second
    assert got["r1"] == {"messages": 20, "rate_hz": 1.2, "age_s": 2.5, "tracks": [[19.0, 1.0]]}
    assert got["r2"] == {"messages": 1, "rate_hz": 0.2, "age_s": 3.0, "tracks": [[1, 2], [3, 4]]}


def test_live_view_serves_page_snapshot_stats_and_events() -> None:
    view = LiveView("127.0.0.1", 0, lambda: {"accepted": 7}, radars=lambda: {"r1": {"messages": 3}})
    base = f"http://127.0.0.1:{view.port}/"
    try:
        page = _get(base)
        assert b'<script src="view.js">' in page and b'href="view.css"' in page
        with urllib.request.urlopen(base + "view.js", timeout=5) as r:
            assert r.headers["Content-Type"].startswith("text/javascript")
            assert b"EventSource" in r.read()
        with urllib.request.urlopen(base + "view.css", timeout=5) as r:
            assert r.headers["Content-Type"].startswith("text/css") and b"canvas" in r.read()
        assert json.loads(_get(base + "stats")) == {"accepted": 7}
        assert json.loads(_get(base + "poses")) == {}
        assert json.loads(_get(base + "radars")) == {"r1": {"messages": 3}}
        got: list[bytes] = []
        ready = threading.Event()

        def listen() -> None:
            with urllib.request.urlopen(base + "events", timeout=10) as r:
                ready.set()
                for line in r:
                    if line.startswith(b"data: "):
                        got.append(line[6:].strip())
                        return

        t = threading.Thread(target=listen, daemon=True)
        t.start()
        ready.wait(5)
        assert view.wait_for_streams(1)
        body = b'{"t":1.5,"tracks":[{"id":3,"x":1.0,"y":2.0,"vx":0.0,"vy":0.0}]}'
        view.publish(body)
        t.join(5)
        assert got == [body] and _get(base + "tracks") == body
        with pytest.raises(urllib.error.HTTPError):
            _get(base + "nope")
    finally:
        view.close()


def _browser():
    """Headless Chromium under Selenium, or the reason there is none here."""
    import shutil

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    if not (chromium and driver):
        why = "no Chromium and ChromeDriver here (apt-get install chromium chromium-driver)"
        if os.environ.get("ORACLE_REQUIRE_BROWSER"):
            pytest.fail(why)
        pytest.skip(why)
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"):
        opts.add_argument(arg)
    opts.binary_location = chromium
    return webdriver.Chrome(service=Service(driver), options=opts)


def test_live_view_draws_the_tracks_in_a_real_browser() -> None:
    """The page, in headless Chromium: it lists what each radar sent (``/radars``; a radar
    silent for seconds marked), draws the radars from ``/poses``, waits, then each slot
    from the event stream lists the tracks and paints them on the canvas."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    radars = {
        "r1": {"x": 0.0, "y": 0.0, "theta_deg": 0.0},
        "r2": {"x": 4, "y": 3, "theta_deg": 180},
    }
    seen = {
        "r1": {"messages": 40, "rate_hz": 15.0, "age_s": 0.05, "tracks": [[0.5, 2.0]]},
        "r2": {"messages": 3, "rate_hz": 0.0, "age_s": 9.5, "tracks": []},
    }
    view = LiveView("127.0.0.1", 0, dict, lambda: radars, lambda: seen)
    browser = _browser()
    try:
        browser.get(f"http://127.0.0.1:{view.port}/")
        status = browser.find_element(By.ID, "status")
        assert status.text == "waiting for the first slot"
        # (the table is redrawn as the page polls /radars: its rows are read in one script
        # call, never as elements a redraw may have replaced)
        rows = WebDriverWait(browser, 10).until(
            lambda b: b.execute_script(
                "return [...document.querySelectorAll('tr.radar')]"
                ".map(r => [r.innerText, r.className])"
            )
        )
        assert [text.split() for text, _ in rows] == [
            ["r1", "15.0", "0.1", "1"],
            ["r2", "0.0", "9.5", "0"],
        ]
        assert [cls for _, cls in rows] == ["radar", "radar quiet"]  # silent 9.5 s
        painted = "return [...document.getElementById('view').getContext('2d').getImageData(0, 0, 640, 480).data].filter((v, i) => i % 4 == 3 && v).length"  # noqa: E501
        WebDriverWait(browser, 10).until(lambda b: b.execute_script("return Object.keys(radars)"))
        assert sorted(browser.execute_script("return Object.keys(radars)")) == ["r1", "r2"]
        before = browser.execute_script(painted)  # the two radars and their boresights
        assert before > 0
        assert view.wait_for_streams(1)  # the page has opened its event stream
        for k in range(3):
            tracks = [{"id": 3, "x": 1.0 + 0.2 * k, "y": 2.0, "vx": 2.0, "vy": 0.0}]
            if k < 2:
                tracks.append({"id": 8, "x": -1.0, "y": 3.5, "vx": 0.0, "vy": 0.0})
            view.publish(json.dumps({"t": 10.0 + 0.1 * k, "tracks": tracks}).encode())
            WebDriverWait(browser, 10).until(
                lambda b, n=k + 1: (
                    b.find_element(By.ID, "status").get_attribute("data-slots") == str(n)
                )
            )
        # (read in one script call too: the list is redrawn with every slot and poll)
        items = browser.execute_script(
            "return [...document.querySelectorAll('li.track')].map(i => i.innerText)"
        )
        assert items == ["track 3: x 1.40 m, y 2.00 m"]  # 8 has left
        assert status.text == "t = 10.20 s, 1 tracks, 3 slots"
        assert browser.execute_script(painted) > before + 100
    finally:
        browser.quit()
        view.close()


_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
    lambda kids: (
        st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=6), kids, max_size=4)
    ),
    max_leaves=12,
)
_field = st.sampled_from(["radar", "t", "frame", "tracks", "points", "rx", "id", "state", "cov"])


@settings(max_examples=200, deadline=None)
@given(
    payloads=st.lists(
        st.one_of(
            st.binary(max_size=64),
            _json.map(lambda v: json.dumps(v).encode()),
            st.dictionaries(_field, _json, max_size=5).map(lambda v: json.dumps(v).encode()),
        ),
        max_size=12,
    )
)
def test_any_bytes_off_the_bus_never_crash_the_service(payloads) -> None:
    """Whatever arrives on a radar topic, the service counts it and goes on: no exception,
    and a valid message after the garbage is still fused."""
    clock = iter(np.arange(100.0, 200.0, 0.01)).__next__
    svc = FusionService({"r1": read_poses_identity()}, FusionConfig(slot_s=0.1), clock=clock)
    for p in payloads:
        svc.receive(p)
    ok = {"radar": "r1", "t": 150.0, "tracks": [{"id": 1, "state": [0, 1, 0, 0],
          "cov": np.eye(4).tolist()}]}  # fmt: skip
    accepted = svc.receive(json.dumps(ok).encode())
    svc.close()
    st_ = svc.center.stats
    assert st_.messages == len(payloads) + 1
    assert accepted or st_.late or st_.duplicate or st_.future
    assert all(np.isfinite(s.states).all() for s in svc.slots)


def test_service_calibrates_itself_from_the_people_then_fuses(broker, tmp_path) -> None:
    """No poses given: the service calibrates from the first 12 s of a 16 s walk as it
    arrives over the broker (oracle: the simulator's true poses), fuses everything with
    the poses it found, and its recording and poses file reproduce its output exactly."""
    sim = tmp_path / "sim"
    p = run_oracle(
        "simulate", "--setup", "1", "--people", "2", "--duration", "16", "--seed", "21",
        "-o", str(sim),
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    rec, live, found = tmp_path / "rec.jsonl", tmp_path / "live.csv", tmp_path / "found.json"
    serve = _oracle_bg(
        "serve", "--calibrate", "12", "--reference", "r1", "--poses-out", str(found),
        "--slot", "0.0667", "--broker", broker, "--record", str(rec), "-o", str(live),
        "--idle-exit", "1.5",
    )  # fmt: skip
    assert "calibrating from the first 12 s" in serve.stdout.readline()
    node = run_oracle("node", "--broker", broker, "--replay", str(sim / "recording.jsonl"))
    assert node.returncode == 0, node.stderr
    out, err = serve.communicate(timeout=60)
    assert serve.returncode == 0, err
    assert "calibrated: radars r1, r2, r4, r3 in the frame of r1" in out
    # the calibration shares the service's process: it may delay a message or two past
    # its slot's deadline (late, in the live run and in its offline replay alike)
    late = int(re.search(r"late (\d+)", out).group(1))
    assert late <= 10
    truth = read_poses(sim / "poses.json").relative_to("r1")
    got = read_poses(found)
    for r in ("r2", "r3", "r4"):
        a, b = got.poses[r], truth.poses[r]
        assert np.hypot(a.x_m - b.x_m, a.y_m - b.y_m) < 0.15, r
        assert abs((a.theta_deg - b.theta_deg + 180) % 360 - 180) < 2.0, r
    cmd = re.search(r"(oracle fuse .*) gives the same fused tracks", out).group(1).split()
    off = tmp_path / "offline.csv"
    p = run_oracle(*cmd[1:], "-o", str(off))
    assert p.returncode == 0, p.stderr
    assert live.read_bytes() == off.read_bytes() and len(read_fused(live)) > 300


def test_a_failing_handler_does_not_stop_the_bus(broker) -> None:
    host, port = parse_address(broker)
    got: list[bytes] = []

    def handler(topic: str, payload: bytes) -> None:
        if payload == b"boom":
            raise RuntimeError("a bug")
        got.append(payload)

    sub, pub = MqttBus(host, port), MqttBus(host, port)
    assert sub.subscribe("oracle/test", handler, wait_s=10)
    for p in (b"boom", b"after"):
        pub.publish("oracle/test", p)
    pub.close()
    deadline = time.time() + 5
    while not got and time.time() < deadline:
        time.sleep(0.02)
    sub.close()
    assert got == [b"after"] and sub.errors == 1 and "RuntimeError: a bug" in sub.last_error


def test_paced_replay_keeps_the_recorded_spacing_and_moves_time_to_now() -> None:
    """A fake clock: each message is sent when the recording says it arrived (``rx``, else
    ``t``), stamped ``t`` plus one offset that makes it look live."""
    from oracle_radar.io.recording import RadarMessage
    from oracle_radar.service.node import paced

    now = [1000.0]
    slept: list[float] = []

    def sleep(dt: float) -> None:
        slept.append(dt)
        now[0] += dt

    msgs = [
        RadarMessage("r1", 5.0, frame=1, points=np.zeros((0, 5)), rx=5.02),
        RadarMessage("r2", 5.01, frame=1, points=np.zeros((0, 5)), rx=5.05),
        RadarMessage("r1", 5.07, frame=2, points=np.zeros((0, 5))),  # no rx: by t
    ]
    out = list(paced(msgs, clock=lambda: now[0], sleep=sleep))
    assert [m.t for m in out] == pytest.approx([999.98, 999.99, 1000.05])
    assert all(m.rx is None for m in out) and [m.frame for m in out] == [1, 1, 2]
    assert slept == pytest.approx([0.03, 0.02]) and now[0] == pytest.approx(1000.05)


@pytest.mark.parametrize(("outage_s", "how"), [(1.0, "stop"), (5.0, "stop"), (1.0, "kill")])
def test_node_and_service_ride_out_a_broker_restart(walk, tmp_path, outage_s, how) -> None:
    """The broker stops (SIGTERM) in the middle of a replay and comes back on its port
    (its persistence in the same folder): node and service reconnect by themselves, the
    node sends what it could not, the broker delivers what came for the service's session
    while it was away. At least 99 % of the track sets reach the service; what the outage
    delayed is counted late, never fused out of turn, and fusing goes on after it."""
    from oracle_radar.service.broker import LocalBroker

    first = LocalBroker(tmp_path / "b")
    if first.kind != "mosquitto":
        first.close()
        pytest.skip(
            "needs mosquitto (.ci/run installs it): its persistence keeps the service's "
            "session across a restart; amqtt lost 3-13 of 295 track sets there"
        )
    addr, port = first.address, parse_address(first.address)[1]
    live = tmp_path / "live.csv"
    serve = _oracle_bg(
        "serve", "--poses", str(walk / "poses-r1.json"), "--slot", "0.0667", "--broker", addr,
        "-o", str(live), "--idle-exit", str(outage_s + 3),
    )  # fmt: skip
    assert "fusing radars" in serve.stdout.readline()
    sub = MqttBus(parse_address(addr)[0], port)
    started = threading.Event()
    sub.subscribe(RADAR_TOPIC + "#", lambda topic, payload: started.set())
    node = _oracle_bg("node", "--broker", addr, "--replay", str(walk / "recording.jsonl"))
    # the outage starts 1.5 s into the replay, however long the node took to start
    assert started.wait(30)
    sub.close()
    time.sleep(1.5)
    if how == "stop":
        first.close()  # SIGTERM: mosquitto saves its sessions on the way out
    else:
        first.kill()  # SIGKILL: what its last autosave (each second) kept
    time.sleep(outage_s)
    second = LocalBroker(tmp_path / "b", port=port)
    try:
        n_out, n_err = node.communicate(timeout=60)
        out, err = serve.communicate(timeout=60)
    finally:
        second.close()
    assert node.returncode == 0 and serve.returncode == 0, n_err + err
    n = sum(m.has_tracks for m in read_recording(walk / "recording.jsonl"))
    assert f"published {n} track sets" in n_out
    got = re.search(r"received (\d+) messages, accepted (\d+); late (\d+)", out)
    received, accepted, late = map(int, got.groups())
    print(
        f"{how}, outage {outage_s} s: received {received} of {n}, accepted {accepted}, late {late}"
    )
    assert received >= 0.99 * n and accepted + late <= received
    assert late >= 0.5 * (received - accepted)  # what the outage held back came late
    if outage_s < 2:  # the broker back before the 5 s walk ends: fused to its end
        tab = read_fused(live)
        assert tab.t.max() > tab.t.min() + 4.0


def test_pose_watch_reports_a_radar_turned_mid_run_and_no_other() -> None:
    """A radar turned by 15 deg and shifted 0.3 m 20 s into a walk (its tracks rotated
    and shifted the other way from then on): the watch, calibrating each 20 s of arrivals,
    reports it once two windows after the move agree, with the pose it has now, and never
    reports the radars that stayed. (Oracle: the move applied.)"""
    from oracle_radar.bench.watch import moved_after
    from oracle_radar.models.pose import Pose2D
    from oracle_radar.service.watch import PoseWatch
    from oracle_radar.sim.simulate import Scenario, simulate

    sim = simulate(Scenario(setup=1, trajectory="free", n_people=2, duration_s=81, seed=8))
    poses = sim.poses.relative_to("r1")
    move = Pose2D(0.3, 0.0, np.radians(15.0))  # r3's new pose: old pose, then this
    heard = []
    watch = PoseWatch(poses, every_s=20.0, on_drift=heard.append)
    found = {}
    for m in moved_after(sim.messages, "r3", move, 20.0):
        watch.saw(m)
        if watch.poll(m.rx):
            watch.join()
            found[round(m.rx)] = sorted(watch.moved)
    assert watch.checks == 4 and found[20] == [] and found[80] == ["r3"]
    assert len(heard) == 1 and heard[0].radar == "r3" and heard[0].checks >= 2
    want = poses.poses["r3"].compose(move)
    d = heard[0]
    assert abs(d.x_m - want.x_m) < 0.15 and abs(d.y_m - want.y_m) < 0.15
    assert abs((d.theta_deg - want.theta_deg + 180) % 360 - 180) < 2.0
    assert "r3 looks moved" in str(d) and d.orientation_deg > 10


def test_pose_watch_compares_in_its_reference_radars_frame_whatever_the_file_frame() -> None:
    """Calibrations place the radars in the reference radar's frame, so the watch holds
    the poses in use in that frame, also when the poses file is in a world frame (which
    names no radar as its reference): the same poses in either frame watch the same."""
    from oracle_radar.io.poses import PoseSet
    from oracle_radar.models.pose import Pose2D
    from oracle_radar.service.watch import PoseWatch

    world = PoseSet(
        {"r1": Pose2D(2.0, 1.0, 0.3), "r2": Pose2D(-1.0, 4.0, 2.0), "r3": Pose2D(5, 5, -1)}
    )
    a, b = PoseWatch(world), PoseWatch(world.relative_to("r1"))
    assert a.reference == b.reference == "r1"
    for r in world.names:
        pa, pb = a.poses.poses[r], b.poses.poses[r]
        assert np.allclose([pa.x_m, pa.y_m, pa.theta_rad], [pb.x_m, pb.y_m, pb.theta_rad])
    r1 = a.poses.poses["r1"]
    assert np.allclose([r1.x_m, r1.y_m, r1.theta_rad], 0.0, atol=1e-12)


def test_node_replays_an_ld2450_capture_at_its_pace(broker, tmp_path) -> None:
    """``oracle node --ld2450-capture``: 2 s of a simulated module's bytes are published
    at the module's 10 Hz, a track set per frame, timestamps moved to now."""
    from oracle_radar.io.ld2450 import FRAME_LEN
    from oracle_radar.sim.ld2450 import LD2450_RADAR, ld2450_captures
    from oracle_radar.sim.simulate import Scenario, simulate
    from oracle_radar.sim.timing import TimingModel

    sc = Scenario(
        n_people=1, duration_s=2.0, seed=6, radar=LD2450_RADAR,
        timing=TimingModel(loss_probability=0.0),
    )  # fmt: skip
    cap = tmp_path / "m1.bin"
    cap.write_bytes(ld2450_captures(simulate(sc, run_tracker=False))["r1"])
    got: list[dict] = []
    host, port = parse_address(broker)
    sub = MqttBus(host, port)
    assert sub.subscribe(
        RADAR_TOPIC + "m1", lambda topic, payload: got.append(json.loads(payload)), wait_s=10
    )
    start = time.time()
    p = run_oracle("node", "--broker", broker, "--ld2450-capture", str(cap), "--radar", "m1")
    assert p.returncode == 0, p.stderr
    _until_delivered(got, p.stdout)
    sub.close()
    n = len(cap.read_bytes()) // FRAME_LEN
    assert f"published {n} track sets" in p.stdout and len(got) == n == 20
    t = np.array([m["t"] for m in got])
    np.testing.assert_allclose(np.diff(t), 0.1, atol=1e-6)  # the frames' spacing, kept
    assert start - 1 < t[0] < start + 10  # moved to now


def test_a_calibrating_service_keeps_a_bounded_window_while_it_waits(tmp_path) -> None:
    """Only r1 sends for the first 12 s (no calibration possible): the service keeps the
    last 6 s of arrivals, not everything; once the others send, it calibrates and fuses
    what it kept; the offline fusion of its recording with the printed tau_0, last clock
    and --since-rx gives the same tracks. (Driven on a clock of its own, without a broker.)"""
    from oracle_radar.fusion import fuse_messages, slots_to_table
    from oracle_radar.io.recording import message_to_dict
    from oracle_radar.service.calibrating import CalibratingService
    from oracle_radar.sim.simulate import Scenario, simulate

    sim = simulate(Scenario(setup=1, trajectory="free", n_people=2, duration_s=30, seed=21))
    msgs = [m for m in sim.messages if m.radar == "r1" or m.rx >= 12.0]
    now = [0.0]
    rec = tmp_path / "rec.jsonl"
    cfg = FusionConfig(slot_s=1 / 15)
    svc = CalibratingService(
        cfg, reference="r1", every_s=4.0, keep_s=6.0, clock=lambda: now[0], record=rec
    )
    most = 0.0  # the longest stretch of arrivals kept
    for m in msgs:
        now[0] = m.rx
        svc.receive(json.dumps(message_to_dict(m.replace(rx=None))).encode())
        if svc.kept:
            most = max(most, svc.kept[-1].rx - svc.kept[0].rx)
        if svc.fusion is None and svc._busy is not None:
            svc._busy.join()  # (each calibration done before the next message: repeatable)
    svc.close()
    assert svc.fusion is not None and svc.dropped > 0 and svc.since_rx is not None
    assert 5.0 < most <= 6.0  # the last keep_s of arrivals at most, not all of them
    got = slots_to_table(svc.slots)
    off, _ = fuse_messages(
        [m for m in read_recording(rec) if m.radar in svc.poses_.names],
        svc.poses_.poses, cfg, t0=svc.t0, until=svc.until, since_rx=svc.since_rx,
    )  # fmt: skip
    want = slots_to_table(off)
    assert len(got) > 100 and np.array_equal(got.t, want.t) and np.array_equal(got.ids, want.ids)
    np.testing.assert_array_equal(got.xy, want.xy)


def test_a_service_adopts_the_pose_the_watch_finds_and_its_run_replays_offline(tmp_path):
    """r3 turned 15 deg and shifted 0.3 m 15 s into a walk; the service's pose watch finds
    it and the service adopts the pose found from the next slot on (``oracle serve
    --adopt-poses``): from then on the fused tracks are as good as with r3's true new pose
    and better than with its old one (in MOTA and, by far, MOTP), and the offline fusion
    of the service's recording with its pose-changes file equals what it fused live.
    (Driven on a clock of its own, without a broker; the watch calibrates in this process.)"""
    from oracle_radar.bench.watch import moved_after
    from oracle_radar.fusion import fuse_messages, slots_to_table
    from oracle_radar.io.poses import read_pose_changes
    from oracle_radar.io.recording import message_to_dict
    from oracle_radar.metrics.evaluate import evaluate_in_world
    from oracle_radar.models.pose import Pose2D
    from oracle_radar.service.fusion import FusionService
    from oracle_radar.service.watch import PoseWatch
    from oracle_radar.sim.simulate import Scenario, simulate

    sim = simulate(Scenario(setup=1, trajectory="free", n_people=2, duration_s=75, seed=8))
    poses = sim.poses.relative_to("r1")
    move = Pose2D(0.3, 0.0, np.radians(15.0))
    msgs = moved_after(sim.messages, "r3", move, 15.0)
    now = [0.0]
    rec, log = tmp_path / "rec.jsonl", tmp_path / "changes.jsonl"
    cfg = FusionConfig(slot_s=1 / 15)
    svc = FusionService(poses.poses, cfg, clock=lambda: now[0], record=rec, pose_log=log)

    def adopt(drift) -> None:
        found = Pose2D.from_deg(drift.x_m, drift.y_m, drift.theta_deg)
        svc.adopt_pose(drift.radar, poses.poses[watch.reference].compose(found))
        watch.adopt(drift)

    watch = PoseWatch(poses, every_s=15.0, on_drift=adopt)
    svc.on_message = watch.saw
    for m in msgs:
        now[0] = m.rx
        svc.receive(json.dumps(message_to_dict(m.replace(rx=None))).encode())
        if watch.poll(m.rx):
            watch.join()
    svc.close()
    assert [c.radar for c in svc.pose_changes] == ["r3"] and not watch.moved
    change = svc.pose_changes[0]
    assert read_pose_changes(log) == [change]
    want = poses.poses["r3"].compose(move)
    assert abs(change.pose.x_m - want.x_m) < 0.15 and abs(change.pose.y_m - want.y_m) < 0.15
    t_from = svc.center.tau(change.slot)
    assert t_from < sim.messages[-1].t - 10.0  # adopted with time to spare

    def score(slots):
        kw = {"t_range": (t_from, sim.messages[-1].t)}
        return evaluate_in_world(sim.truth, sim.poses.poses["r1"], slots_to_table(slots), **kw)

    stale, _ = fuse_messages(msgs, poses, cfg)
    true_after, _ = fuse_messages(
        msgs, poses, cfg, pose_changes=[dataclasses.replace(change, pose=want)]
    )
    live, old, best = score(svc.slots), score(stale), score(true_after)
    # the stale pose puts r3's tracks 0.3 m and more off: fused positions pulled aside (MOTP
    # 0.09 m against 0.05), and a duplicate track now and then (MOTA 97 %)
    assert live.mota > old.mota and live.motp_m < old.motp_m - 0.03, (live, old)
    assert live.mota > best.mota - 0.02 and live.motp_m < best.motp_m + 0.01, (live, best)
    off, _ = fuse_messages(
        read_recording(rec), poses, cfg, t0=svc.t0, until=svc.until,
        pose_changes=read_pose_changes(log),
    )  # fmt: skip
    got, want_tab = slots_to_table(svc.slots), slots_to_table(off)
    assert np.array_equal(got.ids, want_tab.ids)
    np.testing.assert_array_equal(got.xy, want_tab.xy)


def test_live_service_adopts_a_moved_radars_pose_and_replays_offline(broker, tmp_path) -> None:
    """``oracle serve --watch-poses 6 --adopt-poses``: r3 turned 20 deg and shifted 0.4 m
    1 s into a 20 s walk replayed in real time through the broker; the service warns, uses
    the pose it found from a slot on, logs it, and the ``oracle fuse`` command it prints
    (with ``--pose-changes``) gives its fused tracks byte for byte."""
    from oracle_radar.bench.watch import moved_after
    from oracle_radar.io.poses import read_pose_changes
    from oracle_radar.io.recording import message_to_dict
    from oracle_radar.models.pose import Pose2D

    d = tmp_path
    p = run_oracle("simulate", "--people", "2", "--duration", "20", "--seed", "8", "-o", str(d))
    assert p.returncode == 0, p.stderr
    write_poses(d / "poses-r1.json", read_poses(d / "poses.json").relative_to("r1"))
    msgs = read_recording(d / "recording.jsonl")
    t0 = min(m.t for m in msgs)
    moved = moved_after(msgs, "r3", Pose2D(0.4, 0.0, np.radians(20.0)), t0 + 1.0)
    with open(d / "moved.jsonl", "w") as f:
        f.writelines(json.dumps(message_to_dict(m)) + "\n" for m in moved)
    rec, live, log = d / "rec.jsonl", d / "live.csv", d / "changes.jsonl"
    serve = _oracle_bg(
        "serve", "--poses", str(d / "poses-r1.json"), "--slot", "0.0667", "--broker", broker,
        "--record", str(rec), "-o", str(live), "--idle-exit", "1.5",
        "--watch-poses", "6", "--adopt-poses", str(log),
    )  # fmt: skip
    assert "fusing radars" in serve.stdout.readline()
    node = run_oracle("node", "--broker", broker, "--replay", str(d / "moved.jsonl"))
    assert node.returncode == 0, node.stderr
    out, err = serve.communicate(timeout=60)
    assert serve.returncode == 0, err
    assert "r3 looks moved" in err and "using it from the next slot" in err
    changes = read_pose_changes(log)
    assert [c.radar for c in changes] == ["r3"]
    assert f"r3's new pose used from slot {changes[0].slot}" in out
    assert "radars that look moved: none" in out  # adopted: no longer moved
    cmd = re.search(r"(oracle fuse .*) gives the same fused tracks", out)[1].split()
    assert "--pose-changes" in cmd
    p = run_oracle(*cmd[1:], "-o", str(d / "off.csv"))
    assert p.returncode == 0, p.stderr
    assert "pose changes applied 1" in p.stdout
    assert (d / "off.csv").read_bytes() == live.read_bytes()


def _set(radar: str, t: float, xy=(1.0, 2.0)) -> bytes:
    return json.dumps({"radar": radar, "t": t, "tracks": [{"id": 1, "state": [*xy, 0, 0],
                       "cov": (0.01 * np.eye(4)).tolist()}]}).encode()  # fmt: skip


def test_the_topic_is_the_identity_and_only_known_radars_get_in(tmp_path) -> None:
    """A set for r1 sent on another topic, a radar not in the poses, a flood of one radar's
    sets: dropped before the recording, the view and the fusion, and counted."""
    clock = iter(np.arange(100.0, 200.0, 0.001)).__next__
    rec = tmp_path / "rec.jsonl"
    svc = FusionService(
        {"r1": read_poses_identity(), "r2": read_poses_identity()},
        FusionConfig(slot_s=0.1),
        clock=clock,
        record=rec,
    )
    assert svc.receive(_set("r1", 100.0), RADAR_TOPIC + "r1")
    assert not svc.receive(_set("r1", 100.05, (5.0, 5.0)), RADAR_TOPIC + "evil")
    assert not svc.receive(_set("r9", 100.05), RADAR_TOPIC + "r9")
    # r2 floods at 100 Hz: 1 / MAX_RATE_HZ (0.025 s) apart at the closest, no more
    got = [svc.receive(_set("r2", 100.0 + 0.01 * k), RADAR_TOPIC + "r2") for k in range(40)]
    assert got == [k % 3 == 0 for k in range(40)]
    assert not svc.receive(_set("r2", 100.0), RADAR_TOPIC + "r2")  # a duplicate, as before
    st_ = svc.stats
    assert (st_.wrong_topic, st_.unknown_radar, st_.too_frequent) == (1, 1, 26)
    assert st_.duplicate == 1 and st_.accepted == 15
    assert set(svc.radar_status.as_dict(now=101.0)) == {"r1", "r2"}
    svc.close()
    kept = read_recording(rec)
    assert [m.radar for m in kept].count("r1") == 1 and len(kept) == 16
    # nobody fused at the forged spot
    assert all(np.hypot(*(s.states[:, :2] - 5.0).T).min(initial=9) > 1 for s in svc.slots)


def test_a_calibrating_service_lets_in_a_bounded_number_of_radar_names() -> None:
    from oracle_radar.service.calibrating import CalibratingService
    from oracle_radar.service.fusion import MAX_RADARS

    clock = iter(np.arange(100.0, 200.0, 0.001)).__next__
    svc = CalibratingService(FusionConfig(slot_s=0.1), clock=clock, every_s=100.0)
    got = [svc.receive(_set(f"r{k}", 100.0), RADAR_TOPIC + f"r{k}") for k in range(MAX_RADARS + 10)]
    assert sum(got) == MAX_RADARS and svc.stats.unknown_radar == 10
    assert len(svc.radar_status.as_dict(now=100.0)) == MAX_RADARS
    only = CalibratingService(FusionConfig(slot_s=0.1), clock=clock, radars=["a", "b"])
    assert only.receive(_set("a", 100.0), RADAR_TOPIC + "a")
    assert not only.receive(_set("c", 100.0), RADAR_TOPIC + "c")
    assert only.stats.unknown_radar == 1


def test_through_a_real_broker_a_set_for_r1_on_another_topic_fuses_nobody(broker) -> None:
    host, port = parse_address(broker)
    svc = FusionService({"r1": read_poses_identity()}, FusionConfig(slot_s=0.1))
    seen = {"r1": threading.Event(), "evil": threading.Event()}

    def handler(topic: str, payload: bytes) -> None:
        svc.receive(payload, topic)
        seen[topic[len(RADAR_TOPIC) :]].set()

    sub, pub = MqttBus(host, port), MqttBus(host, port)
    sub.subscribe(RADAR_TOPIC + "#", handler)
    t = time.time()
    while not seen["r1"].is_set():  # until the subscription is live
        pub.publish(RADAR_TOPIC + "r1", _set("r1", t))
        seen["r1"].wait(0.2)
        t += 0.05
    pub.publish(RADAR_TOPIC + "evil", _set("r1", t + 0.05, (5.0, 5.0)))
    assert seen["evil"].wait(5)
    pub.close()
    sub.close()
    svc.close()
    assert svc.stats.wrong_topic == 1
    assert all(np.hypot(*(s.states[:, :2] - 5.0).T).min(initial=9) > 1 for s in svc.slots)


def test_after_kill_9_the_service_output_and_gz_recording_are_readable(walk, broker, tmp_path):
    """The fused CSV and a .jsonl.gz recording are flushed each second as they grow (the
    recording one gzip member per flush): a service killed with SIGKILL leaves both
    readable, with everything that came more than a second before the kill."""
    import signal

    from oracle_radar.io.recording import iter_recording

    rec, live = tmp_path / "received.jsonl.gz", tmp_path / "live.csv"
    serve = _oracle_bg(
        "serve", "--poses", str(walk / "poses-r1.json"), "--slot", "0.0667", "--broker", broker,
        "--record", str(rec), "-o", str(live), "--max-latency", "0.5",
    )  # fmt: skip
    assert "fusing radars" in serve.stdout.readline()
    n = sum(m.has_tracks for m in read_recording(walk / "recording.jsonl"))
    node = run_oracle("node", "--broker", broker, "--replay", str(walk / "recording.jsonl"))
    assert node.returncode == 0, node.stderr

    def recorded() -> int:
        try:
            return sum(1 for _ in iter_recording(rec))
        except Exception:  # a gzip stream cut mid-member would land here
            return -1

    deadline = time.time() + 20
    while recorded() < n and time.time() < deadline:  # until the service has flushed it all
        time.sleep(0.1)
    assert recorded() == n
    rows = len(read_fused(live))
    serve.send_signal(signal.SIGKILL)
    serve.communicate(timeout=10)
    assert serve.returncode == -signal.SIGKILL
    assert recorded() == n  # readable by oracle fuse after the kill
    assert len(read_fused(live)) >= rows > 100
    p = run_oracle(
        "fuse", str(rec), "--poses", str(walk / "poses-r1.json"), "--slot", "0.0667",
        "-o", str(tmp_path / "off.csv"),
    )  # fmt: skip
    assert p.returncode == 0, p.stderr


def test_a_busy_web_port_and_systemds_stop_get_clear_answers(walk, broker) -> None:
    import signal
    import socket

    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    port = busy.getsockname()[1]
    p = run_oracle(
        "serve", "--poses", str(walk / "poses-r1.json"), "--slot", "0.1", "--broker", broker,
        "--web", str(port), "--web-host", "127.0.0.1",
    )  # fmt: skip
    busy.close()
    assert p.returncode == 2 and f"--web {port}: cannot serve" in p.stderr, p.stderr
    assert "Traceback" not in p.stderr
    # SIGTERM (systemd's stop) ends a node as Ctrl-C does: its summary, exit 0
    host, port_ = parse_address(broker)
    first = threading.Event()
    sub = MqttBus(host, port_)
    sub.subscribe(RADAR_TOPIC + "#", lambda topic, payload: first.set())
    node = _oracle_bg("node", "--broker", broker, "--replay", str(walk / "recording.jsonl"))
    assert first.wait(20)
    node.send_signal(signal.SIGTERM)
    out, err = node.communicate(timeout=20)
    sub.close()
    assert node.returncode == 0, err
    assert "published some track sets" in out and "Traceback" not in err


@pytest.mark.skipif(
    not (shutil.which("mosquitto") and shutil.which("openssl")),
    reason="needs mosquitto (accounts, ACL, TLS) and openssl (the test's certificates)",
)
def test_a_site_broker_refuses_strangers_and_keeps_each_node_on_its_own_topic(tmp_path):
    """oracle broker-setup's mosquitto setup, run for real with TLS: anonymous, wrong
    password and plain-text clients are refused; a node's account cannot publish as another
    radar; the service's account reads the nodes."""
    from oracle_radar.service.broker import LocalBroker, free_port, make_certificates
    from oracle_radar.service.bus import BusError, MqttAuth, read_password

    tls = make_certificates(tmp_path / "tls")
    port = free_port()
    setup = tmp_path / "broker"
    p = run_oracle(
        "broker-setup", "--radars", "r1,r2", "-o", str(setup), "--port", str(port),
        "--bind", "127.0.0.1", "--tls-cert", tls["cert"], "--tls-key", tls["key"],
        "--run-as", getpass.getuser(),  # (as root, mosquitto would become 'mosquitto')
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    assert "--username r2 --password-file" in p.stdout
    assert (setup / "accounts" / "r1.password").stat().st_mode & 0o077 == 0
    pw = {a: read_password(str(setup / "accounts" / f"{a}.password")) for a in ("fusion", "r2")}
    with LocalBroker(tmp_path / "run", port=port, config=setup / "mosquitto.conf"):
        for auth in (
            MqttAuth(ca=tls["ca"]),  # anonymous
            MqttAuth("r2", "not-its-password", ca=tls["ca"]),
            MqttAuth("fusion", pw["r2"], ca=tls["ca"]),  # another account's password
        ):
            with pytest.raises(BusError, match=r"refused|not authori|bad user"):
                MqttBus("127.0.0.1", port, auth=auth, timeout_s=5)
        with pytest.raises(BusError):  # no TLS: the listener speaks nothing else
            MqttBus("127.0.0.1", port, auth=MqttAuth("r2", pw["r2"]), timeout_s=2)
        got: list[tuple[str, bytes]] = []
        own = threading.Event()

        def heard(topic: str, payload: bytes) -> None:
            got.append((topic, payload))
            if topic == RADAR_TOPIC + "r2":
                own.set()

        service = MqttBus("127.0.0.1", port, auth=MqttAuth("fusion", pw["fusion"], ca=tls["ca"]))
        service.subscribe(RADAR_TOPIC + "#", heard)
        node = MqttBus("127.0.0.1", port, auth=MqttAuth("r2", pw["r2"], ca=tls["ca"]))
        t = 100.0
        while not own.is_set():  # r2 as another radar, then as itself, until one arrives
            node.publish(RADAR_TOPIC + "r1", _set("r1", t, (5.0, 5.0)))
            node.publish(RADAR_TOPIC + "r2", _set("r2", t))
            own.wait(0.3)
            t += 0.1
            assert t < 130, "r2's own messages never reached the service"
        node.close()
        service.close()
        # the command line: the account's password from its file, TLS with the site's CA
        poses = tmp_path / "p.json"
        poses.write_text('{"reference": "r1", "radars": {"r1": {"x": 0, "y": 0, "theta_deg": 0}}}')
        wrong = tmp_path / "wrong.password"
        wrong.write_text("guess\n")
        common = ["serve", "--poses", str(poses), "--slot", "0.1", "--broker",
                  f"127.0.0.1:{port}", "--tls-ca", tls["ca"], "--username", "fusion"]  # fmt: skip
        p = run_oracle(*common, "--password-file", str(wrong))
        assert p.returncode == 2 and "refused the connection" in p.stderr, p.stderr
        right = str(setup / "accounts" / "fusion.password")
        p = run_oracle(*common, "--password-file", right, "--duration", "0.3")
        assert p.returncode == 0, p.stderr
        # a site's topics: the fusion account publishes zones, tracks and Home Assistant's
        # discovery; Home Assistant's account reads them; a node cannot write them
        pw["homeassistant"] = read_password(str(setup / "accounts" / "homeassistant.password"))
        zone, disc = "oracle/lab/zones/desk", "homeassistant/sensor/oracle_lab/desk_count/config"
        service = MqttBus("127.0.0.1", port, auth=MqttAuth("fusion", pw["fusion"], ca=tls["ca"]))
        for topic in (zone, disc, "oracle/lab/tracks"):
            service.publish(topic, b"fusion", retain=True)
        service.close()  # (once the broker acknowledged them)
        node = MqttBus("127.0.0.1", port, auth=MqttAuth("r2", pw["r2"], ca=tls["ca"]))
        node.publish(zone, b"r2", retain=True)  # acknowledged, and dropped by the ACL
        node.close()
        kept: dict[str, bytes] = {}
        both = threading.Event()

        def retained(topic: str, payload: bytes) -> None:
            kept[topic] = payload
            if zone in kept and disc in kept:
                both.set()

        ha = MqttBus("127.0.0.1", port, auth=MqttAuth("homeassistant", pw["homeassistant"],
                     ca=tls["ca"]))  # fmt: skip
        ha.subscribe("oracle/lab/#", retained)
        ha.subscribe("homeassistant/#", retained)
        assert both.wait(10), kept
        ha.close()
        assert kept[zone] == b"fusion" and kept[disc] == b"fusion"
    assert got and {topic for topic, _ in got} == {RADAR_TOPIC + "r2"}


def test_messages_over_the_limits_are_dropped_before_parsing_and_counted() -> None:
    from oracle_radar.service.fusion import MAX_MESSAGE_BYTES, MAX_NAME, MAX_POINTS, MAX_TRACKS

    clock = iter(np.arange(100.0, 200.0, 0.01)).__next__
    svc = FusionService({"r1": read_poses_identity()}, FusionConfig(slot_s=0.1), clock=clock)

    def tracks(n: int, t: float) -> bytes:
        return json.dumps({"radar": "r1", "t": t, "tracks": [
            {"id": k, "state": [k * 0.01, 1, 0, 0], "cov": (0.01 * np.eye(4)).tolist()}
            for k in range(n)]}).encode()  # fmt: skip

    assert svc.receive(tracks(MAX_TRACKS, 100.0))
    assert not svc.receive(tracks(MAX_TRACKS + 1, 100.1))
    pts = {"radar": "r1", "t": 100.2, "points": [[1, 2, 0, 0, 1]] * (MAX_POINTS + 1)}
    assert not svc.receive(json.dumps(pts).encode())
    assert not svc.receive(b"{" + b" " * MAX_MESSAGE_BYTES + b"}")
    assert not svc.receive(_set("r" * (MAX_NAME + 1), 100.3), "mqtt")
    st_ = svc.stats
    assert st_.too_large == 3 and st_.unknown_radar == 1 and st_.accepted == 1
    assert st_.messages == 5
    svc.close()


def test_a_session_keeps_what_came_while_away_but_not_what_an_earlier_run_left(broker):
    host, port = parse_address(broker)
    got: list[bytes] = []
    fresh = threading.Event()

    def heard(topic: str, payload: bytes) -> None:
        got.append(payload)
        if payload == b"now":
            fresh.set()

    first = MqttBus(host, port, session="oracle-test-session")
    first.subscribe("oracle/test-session", lambda *_: None)
    pub = MqttBus(host, port)
    probe = threading.Event()
    watcher = MqttBus(host, port)
    watcher.subscribe("oracle/test-session", lambda t, p: probe.set())
    while not probe.is_set():  # until the subscriptions are live
        pub.publish("oracle/test-session", b"probe")
        probe.wait(0.2)
    first.client.disconnect()  # away (not closed: its session stays with the broker)
    first.client.loop_stop()
    for k in range(5):
        pub.publish("oracle/test-session", f"stale {k}".encode())
    pub.close()  # every one acknowledged: queued for the session by now
    again = MqttBus(host, port, session="oracle-test-session")
    again.subscribe("oracle/test-session", heard)
    pub = MqttBus(host, port)
    while not fresh.is_set():
        pub.publish("oracle/test-session", b"now")
        fresh.wait(0.2)
    pub.close()
    again.close()
    watcher.close()
    assert not any(p.startswith(b"stale") for p in got) and b"now" in got


def test_zone_presence_holds_through_a_dropped_slot_and_counts_entries_and_exits() -> None:
    from oracle_radar.io.site import parse_site
    from oracle_radar.service.zones import ZoneWatch

    site = parse_site({"name": "lab", "zones": {"desk": [[0, 0], [2, 0], [2, 2], [0, 2]]}})
    w = ZoneWatch(site, hold_s=1.0)
    at = [[1.0, 1.0]]
    assert w.update(0.0, [7], at) == ["desk"] and w.state["desk"].present
    assert w.update(0.1, [], []) == ["desk"]  # count 0, still present (held)
    assert w.state["desk"].present and w.state["desk"].count == 0
    assert w.update(0.2, [7], at) == ["desk"]  # back within the hold: the same visit
    assert w.state["desk"].entries == 2 and w.state["desk"].exits == 1
    assert json.loads(w.payload("desk", 0.5))["dwell_s"] == 0.5
    w.update(0.3, [], [])
    assert w.update(1.2, [], []) == [] and w.state["desk"].present  # 0.9 s: held
    assert w.update(1.3, [], []) == ["desk"] and not w.state["desk"].present
    assert w.update(1.4, [3, 4], [[1, 1], [5, 5]]) == ["desk"] and w.state["desk"].count == 1


def test_serve_on_a_site_publishes_zones_and_home_assistant_discovery(walk, broker, tmp_path):
    """oracle serve --site through a real broker, read as Home Assistant reads it: the
    discovery configs (retained) with the fields its MQTT binary_sensor and sensor need,
    one device for the site, the zones' states as their templates read them, and the
    availability online while the service runs, offline after."""
    host, port = parse_address(broker)
    world = read_poses(walk / "poses.json")
    r1 = world.poses["r1"]
    site = tmp_path / "site.json"
    anchor = {"radar": "r1", "x": r1.x_m, "y": r1.y_m, "theta_deg": r1.theta_deg}
    site.write_text(json.dumps({
        "name": "lab", "anchor": anchor, "floor": [[0, 0], [7, 0], [7, 4], [0, 4]],
        "zones": {"left": [[0, 0], [3.5, 0], [3.5, 4], [0, 4]],
                  "right": [[3.5, 0], [7, 0], [7, 4], [3.5, 4]]}}))  # fmt: skip
    got: dict[str, list[bytes]] = {}
    seen_online = threading.Event()

    def heard(topic: str, payload: bytes) -> None:
        got.setdefault(topic, []).append(payload)
        if topic == "oracle/lab/status" and payload == b"online":
            seen_online.set()

    ha = MqttBus(host, port)
    ha.subscribe("homeassistant/#", heard)
    ha.subscribe("oracle/lab/#", heard)
    serve = _oracle_bg(
        "serve", "--poses", str(walk / "poses-r1.json"), "--site", str(site), "--slot", "0.0667",
        "--broker", broker, "--idle-exit", "1.5", "--max-latency", "0.5", "--session", "none",
    )  # fmt: skip
    assert "fusing radars" in serve.stdout.readline()
    assert seen_online.wait(10)
    node = run_oracle("node", "--broker", broker, "--replay", str(walk / "recording.jsonl"))
    assert node.returncode == 0, node.stderr
    _, err = serve.communicate(timeout=30)
    assert serve.returncode == 0, err
    late = MqttBus(host, port)  # a client that comes later gets the retained state
    retained: dict[str, bytes] = {}
    done = threading.Event()

    def kept(topic: str, payload: bytes) -> None:
        retained[topic] = payload
        if len(retained) >= 4 + 2 + 1:
            done.set()

    late.subscribe("homeassistant/#", kept)
    late.subscribe("oracle/lab/#", kept)
    assert done.wait(10), retained.keys()
    late.close()
    ha.close()
    assert retained["oracle/lab/status"] == b"offline"
    configs = {t: json.loads(p) for t, p in retained.items() if t.startswith("homeassistant/")}
    assert set(configs) == {
        f"homeassistant/{kind}/oracle_lab/{z}_{what}/config"
        for z in ("left", "right")
        for kind, what in (("binary_sensor", "presence"), ("sensor", "count"))
    }  # fmt: skip
    for topic, cfg in configs.items():
        # what HA's MQTT discovery needs: a state topic, a unique id (for the device registry),
        # a device with identifiers, and an availability topic
        assert cfg["state_topic"].startswith("oracle/lab/zones/")
        assert cfg["unique_id"] and cfg["device"]["identifiers"] == ["oracle_lab"]
        assert cfg["availability_topic"] == "oracle/lab/status"
        if "/binary_sensor/" in topic:
            assert cfg["device_class"] == "occupancy" and cfg["payload_on"] == "ON"
        else:
            assert cfg["state_class"] == "measurement"
    assert len({c["unique_id"] for c in configs.values()}) == 4
    # the zones over the walk: both visited, counts as the people (2 at most)
    states = {
        z: [json.loads(p) for p in got.get(f"oracle/lab/zones/{z}", [])] for z in ("left", "right")
    }
    assert all(len(v) >= 2 for v in states.values()), states
    assert any(s["present"] for v in states.values() for s in v)
    assert max(s["count"] for v in states.values() for s in v) <= 2
    assert sum(v[-1]["entries"] for v in states.values()) >= 2


def test_a_set_stamped_ahead_of_the_services_clock_is_dropped() -> None:
    clock = iter(np.arange(100.0, 200.0, 0.01)).__next__
    cfg = FusionConfig(slot_s=0.1, max_ahead_s=1.0)
    svc = FusionService({"r1": read_poses_identity()}, cfg, clock=clock)
    assert svc.receive(_set("r1", 100.0), RADAR_TOPIC + "r1")
    assert not svc.receive(_set("r1", 105.0), RADAR_TOPIC + "r1")  # 5 s ahead
    assert svc.receive(_set("r1", 100.5), RADAR_TOPIC + "r1")
    assert svc.stats.future == 1
    svc.close()


def test_a_node_reads_a_serial_device_again_after_it_is_unplugged_and_plugged_back(
    broker, tmp_path
) -> None:
    """A HLK-LD2450 on a real pseudo-terminal behind a stable device name (a symlink, as
    udev makes one): the terminal goes away mid-stream and a new one comes up under the same
    name; the node says so, reopens it and publishes the frames of both."""
    import pty

    from oracle_radar.io.ld2450 import FRAME_LEN
    from oracle_radar.sim.ld2450 import LD2450_RADAR, ld2450_captures
    from oracle_radar.sim.simulate import Scenario, simulate
    from oracle_radar.sim.timing import TimingModel

    sc = Scenario(n_people=1, duration_s=4.0, seed=6, radar=LD2450_RADAR,
                  timing=TimingModel(loss_probability=0.0))  # fmt: skip
    data = ld2450_captures(simulate(sc, run_tracker=False))["r2"]
    chunks = [data[a : a + FRAME_LEN] for a in range(0, len(data), FRAME_LEN)]
    half = len(chunks) // 2
    host, port = parse_address(broker)
    got: list[dict] = []
    sub = MqttBus(host, port)
    assert sub.subscribe(
        RADAR_TOPIC + "m3", lambda topic, payload: got.append(json.loads(payload)), wait_s=10
    )
    link = tmp_path / "ttyRADAR"
    master, slave = pty.openpty()
    link.symlink_to(os.ttyname(slave))
    node = _oracle_bg(
        "node", "--broker", broker, "--ld2450-serial", str(link), "--radar", "m3",
        "--reopen", "20", "--eof-idle", "2.0", "--save-bytes", str(tmp_path / "m3.bin"),
    )  # fmt: skip
    assert node.stdout.readline().startswith(f"reading {link}")
    for c in chunks[:half]:
        os.write(master, c)
        time.sleep(0.01)
    saved = tmp_path / "m3.bin"
    deadline = time.time() + 30
    while time.time() < deadline and (
        not saved.exists() or saved.stat().st_size < half * FRAME_LEN
    ):
        time.sleep(0.05)  # until the node has read the first half (what it saves, it read)
    link.unlink()
    os.close(master)
    os.close(slave)
    assert "gone; waiting up to 20 s" in node.stdout.readline()
    master, slave = pty.openpty()
    link.symlink_to(os.ttyname(slave))
    assert "back, reading again" in node.stdout.readline()
    for c in chunks[half:]:
        os.write(master, c)
        time.sleep(0.01)
    out, err = node.communicate(timeout=30)
    os.close(master)
    os.close(slave)
    assert node.returncode == 0, err
    n = int(re.search(r"published (\d+) track sets", out)[1])
    deadline = time.time() + 10
    while len(got) < n and time.time() < deadline:  # until the broker has delivered them
        time.sleep(0.05)
    sub.close()
    assert saved.read_bytes() == data  # both halves read, nothing else
    assert n >= len(chunks) - 2 and len(got) == n  # the frames of both halves


def test_forged_unknown_and_oversized_messages_change_no_fused_track(walk) -> None:
    """The walk's track sets fed with their arrival times, once alone and once with, after
    each, a set for r1 on another topic (a person where nobody is), a radar nobody placed,
    300 kB of junk and 251 tracks: the same slots, to the bit."""
    msgs = sorted(read_recording(walk / "recording.jsonl"), key=lambda m: m.rx)
    poses = read_poses(walk / "poses-r1.json").poses
    from oracle_radar.io.recording import message_to_dict

    def run(with_junk: bool):
        now = [0.0]
        svc = FusionService(poses, FusionConfig(slot_s=0.0667, max_latency_s=0.5),
                            clock=lambda: now[0])  # fmt: skip
        for m in msgs:
            if not m.has_tracks:
                continue
            now[0] = m.rx
            obj = message_to_dict(m)
            obj.pop("rx", None)
            svc.receive(json.dumps(obj).encode(), RADAR_TOPIC + m.radar)
            if with_junk:
                svc.receive(_set("r1", m.t + 0.01, (2.0, 1.0)), RADAR_TOPIC + "evil")
                svc.receive(_set("r9", m.t), RADAR_TOPIC + "r9")
                svc.receive(b"[" + b"0," * 150_000 + b"0]", RADAR_TOPIC + m.radar)
                big = {"radar": m.radar, "t": m.t + 0.001, "tracks": [
                    {"id": k, "state": [1, 1, 0, 0], "cov": np.eye(4).tolist()}
                    for k in range(251)]}  # fmt: skip
                svc.receive(json.dumps(big).encode(), RADAR_TOPIC + m.radar)
        svc.close()
        return svc

    clean, noisy = run(False), run(True)
    assert noisy.stats.wrong_topic == noisy.stats.unknown_radar == noisy.stats.too_large // 2
    assert noisy.stats.wrong_topic > 200 and noisy.stats.accepted == clean.stats.accepted
    assert len(clean.slots) == len(noisy.slots) > 50
    for a, b in zip(clean.slots, noisy.slots, strict=True):
        assert a.t == b.t and np.array_equal(a.ids, b.ids) and np.array_equal(a.states, b.states)


def test_the_live_view_draws_the_floor_plan_zones_and_their_counts_in_a_browser() -> None:
    """With a site: the page fits the view to the floor plan, draws the rooms, each radar's
    field of view and the zones, lists every zone with its count, and follows the counts."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    from oracle_radar.io.site import parse_site
    from oracle_radar.service.zones import ZoneWatch, site_json

    desk, door = [[0, 0], [2, 0], [2, 2], [0, 2]], [[6, 3], [7, 3], [7, 4], [6, 4]]
    room = [[0, 0], [7, 0], [7, 4], [0, 4]]
    site = parse_site({"name": "lab", "floor": room, "zones": {"desk": desk, "door": door}})
    watch = ZoneWatch(site)
    radars = {"r1": {"x": 0.05, "y": 2.0, "theta_deg": -90.0}}
    view = LiveView("127.0.0.1", 0, dict, lambda: radars, dict,
                    site=lambda: site_json(site), zones=watch.as_dict)  # fmt: skip
    browser = _browser()
    zone_items = "return [...document.querySelectorAll('li.zone')].map(li => [li.dataset.name, li.dataset.count])"  # noqa: E501
    painted = "return [...document.getElementById('view').getContext('2d').getImageData(0, 0, 640, 480).data].filter((v, i) => i % 4 == 3 && v).length"  # noqa: E501
    try:
        browser.get(f"http://127.0.0.1:{view.port}/")
        WebDriverWait(browser, 10).until(lambda b: b.execute_script(zone_items))
        assert browser.execute_script(zone_items) == [["desk", "0"], ["door", "0"]]
        WebDriverWait(browser, 10).until(
            lambda b: b.execute_script("return (site.floor || []).length")
        )
        # the floor fills most of the canvas (the view is fitted to the plan)
        assert browser.execute_script(painted) > 0.5 * 640 * 480
        watch.update(1.0, [4, 5], [[1.0, 1.0], [1.5, 0.5]])
        WebDriverWait(browser, 10).until(
            lambda b: b.execute_script(zone_items) == [["desk", "2"], ["door", "0"]]
        )
        assert "desk: 2 people" in browser.find_element(By.ID, "zones").text
        classes = browser.execute_script(
            "return [...document.querySelectorAll('li.zone')].map(li => li.className)"
        )
        assert classes == ["zone present", "zone"]
    finally:
        browser.quit()
        view.close()


def test_node_and_service_over_mqtt_over_websocket(walk, tmp_path) -> None:
    """A broker listening for MQTT over WebSocket only (amqtt: this machine's mosquitto has
    no WebSocket support), a node and the service both on --transport websockets: every
    track set is fused."""
    from oracle_radar.service.broker import free_port

    port = free_port()
    conf = tmp_path / "amqtt.yaml"
    conf.write_text(
        f"listeners:\n  default:\n    type: ws\n    bind: 127.0.0.1:{port}\n"
        "plugins:\n  amqtt.plugins.authentication.AnonymousAuthPlugin:\n"
        "    allow_anonymous: true\n"
    )
    broker = subprocess.Popen(
        [str(Path(sys.executable).with_name("amqtt")), "-c", str(conf)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        deadline = time.time() + 20
        while True:  # until it listens
            try:
                import socket

                socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
                break
            except OSError:
                assert time.time() < deadline and broker.poll() is None, "amqtt did not start"
                time.sleep(0.1)
        addr = f"127.0.0.1:{port}"
        serve = _oracle_bg(
            "serve", "--poses", str(walk / "poses-r1.json"), "--slot", "0.0667", "--broker", addr,
            "--transport", "websockets", "--idle-exit", "1.5", "--max-latency", "0.5",
        )  # fmt: skip
        assert "fusing radars" in serve.stdout.readline()
        n = sum(m.has_tracks for m in read_recording(walk / "recording.jsonl"))
        node = run_oracle("node", "--broker", addr, "--transport", "websockets",
                          "--replay", str(walk / "recording.jsonl"))  # fmt: skip
        assert node.returncode == 0, node.stderr
        out, err = serve.communicate(timeout=30)
        assert serve.returncode == 0, err
        assert f"received {n} messages" in out
    finally:
        broker.terminate()
        broker.wait(10)


@pytest.mark.skipif(
    not (shutil.which("mosquitto") and shutil.which("openssl")),
    reason="needs mosquitto (accounts, ACL, TLS) and openssl (the test's certificates)",
)
def test_bench_live_through_a_broker_with_accounts_acl_and_tls() -> None:
    """oracle bench live --secure: the lab through a broker as oracle broker-setup writes it,
    each radar on its own account, TLS: every track set arrives and live equals offline."""
    from oracle_radar.bench.live import live_latency
    from oracle_radar.bench.speed import lab_scenario

    r = live_latency(lab_scenario(4.0), secure=True)
    assert "accounts, an ACL and TLS" in r.broker
    assert r.same_output and r.messages > 200 and r.slots > 40
    # the same messages replayed in process gave the same slots (else it raises), and
    # the service's own CPU time is part of its process's
    assert 0 < r.busy_cpu_s < r.cpu_s and r.paced_cpu_s > 0 and r.burst_cpu_s > 0


def test_bench_view_probes_a_page_that_keeps_up() -> None:
    """oracle bench view, a few seconds of it: the page draws the slots published (the view
    sends the latest: under load a slot that came while the one before was on its way may
    be skipped, never more than a few)."""
    _browser().quit()  # (skips, saying why, where there is no Chromium)
    from oracle_radar.bench.view import format_view, run_view

    points = run_view(minutes=0.1, rate_hz=15.0, every_s=2.0)
    assert len(points) >= 3 and points[-1].published >= 80
    last = points[-1]
    assert last.published - 5 <= last.drawn <= last.published and last.heap_mb > 0
    assert "| behind |" in format_view(points)


def test_the_recording_keeps_each_payload_as_it_came_and_reads_back_the_same_messages(
    tmp_path,
) -> None:
    """A payload that holds exactly its message (any layout of the JSON: blanks, field
    order, numbers written as the node wrote them) is recorded as it came with the arrival
    time added; one that holds more, or less, than the message the service took (a bad
    track dropped, a field kept aside, its own ``rx``, a line break) is recorded anew.
    Either way the recording reads back as the messages the service fused, to the bit, one
    line each."""
    from oracle_radar.models.pose import Pose2D

    now = [100.0]
    rec = tmp_path / "rec.jsonl"
    svc = FusionService({"r1": Pose2D()}, FusionConfig(slot_s=0.1), clock=lambda: now[0],
                        record=rec)  # fmt: skip
    cov = [[0.1, 0, 0, 0], [0, 0.1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    bad = [[1.0, 0, 0, 0], [0, -1.0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]  # not PSD
    track = {"id": 3, "state": [1.5, 2.25, 0.1, -0.2], "cov": cov}
    payloads = [
        b' { "t" : 1.0e0, "radar":"r1", "tracks": [{"id":3,"state":[15e-1, 2.25, 0.1, -2E-1],'
        b'"cov":[[0.1,0,0,0],[0,0.1,0,0],[0,0,1,0],[0,0,0,1]]}] }  ',
        json.dumps(
            {
                "radar": "r1",
                "t": 1.1,
                "frame": 7,
                "tracks": [track],
                "points": [[1.0, 2.0], [1.5, 2.5]],
            }
        ).encode(),
        json.dumps(
            {"radar": "r1", "t": 1.2, "tracks": [track, {**track, "id": 4, "cov": bad}]}
        ).encode(),
        json.dumps({"radar": "r1", "t": 1.3, "tracks": [track], "source": "a"}).encode(),
        json.dumps({"radar": "r1", "t": 1.4, "tracks": [track], "rx": 5.0}).encode(),
        json.dumps({"radar": "r1", "t": 1.5, "tracks": [track]}, indent=1).encode(),
    ]
    took = []
    svc.on_message = took.append
    for p in payloads:
        now[0] += 0.1
        svc.receive(p, RADAR_TOPIC + "r1")
    svc.close()
    assert len(took) == len(payloads) and svc.stats.malformed == 0
    lines = rec.read_text(encoding="utf-8").splitlines()
    assert len(lines) == len(payloads)
    assert lines[0] == payloads[0].decode().strip()[:-1] + f',"rx":{took[0].rx!r}}}'
    assert lines[1].startswith(payloads[1].decode()[:-1] + ',"rx":')
    for k in (2, 3, 4, 5):  # a track dropped, a field kept aside, an rx of its own, a line
        assert not lines[k].startswith(payloads[k].decode()[:-1]), k
    assert '"id":4' not in lines[2] and json.loads(lines[4])["rx"] == took[4].rx
    back = read_recording(rec)
    assert len(back) == len(took)
    for a, b in zip(back, took, strict=True):
        assert (a.radar, a.t, a.frame, a.rx) == (b.radar, b.t, b.frame, b.rx)
        for f in ("track_ids", "states", "covs", "points"):
            x, y = getattr(a, f), getattr(b, f)
            assert (x is None) == (y is None) and (x is None or np.array_equal(x, y)), f


def test_the_services_timer_wakes_when_the_next_slot_falls_due() -> None:
    """``next_wait``: before any message the timer sleeps its longest; after one, until the
    next slot's deadline (its end plus ``max_latency_s``) and a millisecond, and the tick
    then puts that slot out; never longer than the longest sleep."""
    from oracle_radar.models.pose import Pose2D
    from oracle_radar.service.fusion import next_wait

    now = [100.0]
    cfg = FusionConfig(slot_s=0.1, max_latency_s=0.1)
    svc = FusionService({"r1": Pose2D()}, cfg, clock=lambda: now[0])
    assert svc.next_due is None and next_wait(svc, 0.25) == 0.25
    svc.receive(_set("r1", 100.0), RADAR_TOPIC + "r1")
    for _ in range(3):
        due = svc.next_due
        assert due == pytest.approx(svc.center.tau(svc.center.m) + 0.1)
        wait = next_wait(svc, 0.25)
        assert wait == pytest.approx(max(due - now[0], 0.0) + 1e-3) and wait < 0.25
        assert next_wait(svc, 1e-4) == 1e-4
        slots = svc.n_slots
        now[0] += wait
        svc.tick()
        assert svc.n_slots == slots + 1 and svc.next_due == pytest.approx(due + 0.1)
        assert svc.next_due > now[0]


def test_posted_messages_fused_at_the_ticks_give_what_receiving_each_gives() -> None:
    """``post`` leaves each message, stamped as it came, for the next tick, which fuses
    them as one batch: the slots, the counters and the recording are those of ``receive``
    one message at a time, malformed, oversized, duplicate and misaddressed ones among
    them."""
    from oracle_radar.service.fusion import MAX_MESSAGE_BYTES
    from oracle_radar.service.node import encode
    from oracle_radar.sim.simulate import Scenario, simulate

    sim = simulate(Scenario(setup=1, trajectory="free", n_people=2, duration_s=8, seed=3))
    poses = sim.poses.relative_to("r1").poses
    sets = [m for m in sim.messages if m.has_tracks]
    arrivals = []
    for k, m in enumerate(sets):
        p = encode(m.replace(rx=None))
        arrivals.append((m.rx, RADAR_TOPIC + m.radar, p))
        if k % 17 == 0:
            arrivals.append((m.rx + 1e-4, RADAR_TOPIC + m.radar, p))  # a duplicate
        if k % 23 == 0:
            arrivals.append((m.rx + 2e-4, RADAR_TOPIC + m.radar, b'{"radar": "r1", "t": '))
        if k % 29 == 0:
            arrivals.append((m.rx + 3e-4, RADAR_TOPIC + "r9", p))  # another radar's set
        if k % 31 == 0:
            arrivals.append((m.rx + 4e-4, RADAR_TOPIC + m.radar, b" " * (MAX_MESSAGE_BYTES + 1)))

    def run(tmp: Path, post: bool):
        now = [arrivals[0][0]]
        svc = FusionService(poses, FusionConfig(slot_s=1 / 15), clock=lambda: now[0],
                            record=tmp / f"{post}.jsonl")  # fmt: skip
        tick = arrivals[0][0]
        for rx, topic, p in arrivals:
            while tick + 0.03 < rx:
                tick += 0.03
                now[0] = tick
                svc.tick()
            now[0] = rx
            if post:
                svc.post(p, topic)
            else:
                svc.receive(p, topic)
        now[0] += 1.0
        svc.tick()
        svc.close()
        return svc

    with tempfile.TemporaryDirectory() as tmp:
        a, b = run(Path(tmp), False), run(Path(tmp), True)
        assert (Path(tmp) / "False.jsonl").read_bytes() == (Path(tmp) / "True.jsonl").read_bytes()
    assert a.stats == b.stats and a.received == b.received == len(arrivals)
    assert a.stats.malformed > 0 and a.stats.duplicate > 0 and a.stats.too_large > 0
    assert a.stats.wrong_topic > 0
    assert len(a.slots) == len(b.slots) > 100
    for x, y in zip(a.slots, b.slots, strict=True):
        assert x.t == y.t and np.array_equal(x.ids, y.ids) and np.array_equal(x.states, y.states)
