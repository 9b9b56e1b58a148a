"""A local MQTT broker for tests and benchmarks: mosquitto when it is installed, else
amqtt (a broker on PyPI), on loopback, on a free port. A deployment runs its own broker."""

from __future__ import annotations

import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LocalBroker:
    """``with LocalBroker(folder) as b: b.address`` (``"127.0.0.1:PORT"``, a free port unless
    ``port`` is given); ``b.kind`` is ``"mosquitto"`` or ``"amqtt"``."""

    def __init__(self, folder: str | Path, timeout_s: float = 20.0, port: int | None = None):
        d = Path(folder)
        d.mkdir(parents=True, exist_ok=True)
        port = port or free_port()
        if shutil.which("mosquitto"):
            self.kind = "mosquitto"
            conf = d / "mosquitto.conf"
            conf.write_text(f"listener {port} 127.0.0.1\nallow_anonymous true\n")
            cmd = ["mosquitto", "-c", str(conf)]
        else:
            self.kind = "amqtt"
            conf = d / "amqtt.yaml"
            conf.write_text(
                f"listeners:\n  default:\n    type: tcp\n    bind: 127.0.0.1:{port}\n"
                "plugins:\n  amqtt.plugins.authentication.AnonymousAuthPlugin:\n"
                "    allow_anonymous: true\n"
            )
            cmd = [str(Path(sys.executable).with_name("amqtt")), "-c", str(conf)]
        self.address = f"127.0.0.1:{port}"
        self._log_path = d / "broker.log"
        self._log = open(self._log_path, "w")
        try:
            self.proc = subprocess.Popen(cmd, stdout=self._log, stderr=subprocess.STDOUT)
        except OSError as exc:
            self._log.close()
            raise RuntimeError(f"cannot start {cmd[0]}: {exc}") from None
        deadline = time.time() + timeout_s
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
                return
            except OSError:
                if self.proc.poll() is not None or time.time() > deadline:
                    self.close()
                    log = self._log_path.read_text()
                    raise RuntimeError(
                        f"the MQTT broker ({self.kind}) did not start: {log}"
                    ) from None
                time.sleep(0.1)

    def close(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self._log.close()

    def __enter__(self) -> LocalBroker:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
