from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

#: Property-based tests draw the same examples on every run (seeded by each test's name):
#: a failure is one every run sees, not a draw of one CI run.
settings.register_profile("seeded", derandomize=True)
settings.load_profile("seeded")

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


@pytest.fixture(scope="session")
def broker(tmp_path_factory):
    """A real MQTT broker on loopback for the session: mosquitto when it is installed (CI
    installs it), else amqtt (a broker from PyPI, in the test extra). Yields host:port."""
    from oracle_radar.service.broker import LocalBroker

    try:
        b = LocalBroker(tmp_path_factory.mktemp("broker"))
    except RuntimeError as exc:
        pytest.fail(str(exc))
    yield b.address
    b.close()
