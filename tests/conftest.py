from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

#: The shared folder beside the repository (override with ORACLE_SHARED=/path/to/shared).
SHARED = Path(os.environ.get("ORACLE_SHARED", Path(__file__).resolve().parents[2] / "shared"))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def shared_data() -> Path:
    d = SHARED / "data"
    if not d.is_dir():  # the real recordings are part of the suite: fail, never skip
        pytest.fail(f"shared data not found at {d}; set ORACLE_SHARED to the shared folder")
    return d


def run_oracle(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """Run the ``oracle`` command as a user does (a subprocess of this interpreter)."""
    return subprocess.run(
        [sys.executable, "-m", "oracle_radar.cli", *args],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
    )


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def broker(tmp_path_factory):
    """A real MQTT broker on loopback for the session: mosquitto when it is installed (CI
    installs it), else amqtt (a broker from PyPI, in the test extra). Yields host:port."""
    import shutil
    import socket
    import time

    d = tmp_path_factory.mktemp("broker")
    port = _free_port()
    if shutil.which("mosquitto"):
        conf = d / "mosquitto.conf"
        conf.write_text(f"listener {port} 127.0.0.1\nallow_anonymous true\n")
        cmd = ["mosquitto", "-c", str(conf)]
    else:
        conf = d / "amqtt.yaml"
        conf.write_text(
            f"listeners:\n  default:\n    type: tcp\n    bind: 127.0.0.1:{port}\n"
            "plugins:\n  amqtt.plugins.authentication.AnonymousAuthPlugin:\n"
            "    allow_anonymous: true\n"
        )
        cmd = [str(Path(sys.executable).with_name("amqtt")), "-c", str(conf)]
    log = open(d / "broker.log", "w")
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
    deadline = time.time() + 20
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
            break
        except OSError:
            if proc.poll() is not None or time.time() > deadline:
                proc.kill()
                pytest.fail(
                    f"the MQTT broker ({cmd[0]}) did not start: {(d / 'broker.log').read_text()}"
                )
            time.sleep(0.1)
    yield f"127.0.0.1:{port}"
    proc.terminate()
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
    log.close()
