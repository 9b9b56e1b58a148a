"""A local MQTT broker for tests and benchmarks: mosquitto when it is installed, else
amqtt (a broker on PyPI), on loopback, on a free port. A deployment runs its own broker."""

from __future__ import annotations

import getpass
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

    def __init__(
        self,
        folder: str | Path,
        timeout_s: float = 20.0,
        port: int | None = None,
        config: str | Path | None = None,
        bridge_to: str | None = None,
    ):
        """``config``: a mosquitto configuration of one's own (e.g. :func:`write_broker_setup`'s,
        listening on ``port`` on loopback) instead of an anonymous listener; ``bridge_to``:
        ``host:port`` of a site's central broker this (anonymous, mosquitto) broker bridges
        to (:func:`bridge_lines`)."""
        d = Path(folder)
        d.mkdir(parents=True, exist_ok=True)
        if config is not None and (port is None or not shutil.which("mosquitto")):
            raise RuntimeError("a broker of one's own configuration needs mosquitto and its port")
        if bridge_to is not None and not shutil.which("mosquitto"):
            raise RuntimeError("a bridge needs mosquitto")
        port = port or free_port()
        if config is not None:
            self.kind = "mosquitto"
            cmd = ["mosquitto", "-c", str(config)]
        elif shutil.which("mosquitto"):
            self.kind = "mosquitto"
            conf = d / "mosquitto.conf"
            # persistence: the sessions that ask for it (and their queued messages) outlive
            # a restart of the broker in the same folder
            conf.write_text(
                f"listener {port} 127.0.0.1\nallow_anonymous true\npersistence true\n"
                "set_tcp_nodelay true\n"
                f"persistence_location {d.resolve()}/\nautosave_interval 1\n"
                # (started as root, mosquitto would become 'mosquitto', who cannot write here)
                f"user {getpass.getuser()}\n"
                + ("" if bridge_to is None else "\n".join(bridge_lines(d.name, bridge_to)) + "\n")
            )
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

    def kill(self) -> None:
        """Stop the broker as a crash would (SIGKILL): it saves nothing on the way out."""
        self.proc.kill()
        self.proc.wait(10)
        self._log.close()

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


# --------------------------------------------------------------------------- a site's broker

#: The account of the fusion services (every area's and the building map's): it reads every
#: radar and the areas' slots and publishes the fused tracks, a site's tracks, zones and
#: availability, and their Home Assistant discovery.
FUSION_ACCOUNT = "fusion"
#: The account of another broker bridged to this one (an area's broker near its radars):
#: it carries every radar's messages both ways and the areas' slots.
BRIDGE_ACCOUNT = "bridge"
#: The account of Home Assistant (or any dashboard): it reads what the fusion publishes
#: and Home Assistant's own discovery topics, and writes only Home Assistant's status.
VIEWER_ACCOUNT = "homeassistant"


def bridge_lines(
    name: str,
    address: str,
    *,
    username: str | None = None,
    password: str | None = None,
    tls_ca: str | None = None,
) -> list[str]:
    """mosquitto's configuration for bridging an area's broker (the one its radars and
    its fusion service use) to the site's central broker at ``address`` (``host:port``,
    where ``oracle map`` runs): every radar's messages both ways (a radar two areas see
    reaches both brokers), the areas' slots out to the centre. ``try_private`` keeps a
    message from coming back the way it went; the bridge keeps its session, so what it
    queued while the centre was away goes once it is back. ``username``/``password``: the
    central broker's :data:`BRIDGE_ACCOUNT` (``tls_ca``: its CA, for TLS)."""
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise ValueError(f"a bridge's address is host:port, not {address!r}")
    lines = [
        f"connection {name}",
        f"address {host}:{port}",
        "cleansession false",
        "try_private true",
        "restart_timeout 1 10",
        "topic oracle/radar/# both 1",
        "topic oracle/+/areas/# out 1",
    ]
    if username is not None:
        lines += [f"remote_username {username}", f"remote_password {password or ''}"]
    if tls_ca is not None:
        lines.append(f"bridge_cafile {Path(tls_ca).resolve()}")
    return lines


def mosquitto_hash(password: str, salt: bytes | None = None, iterations: int = 101) -> str:
    """A password as mosquitto 2's password file holds it (what ``mosquitto_passwd``
    writes): ``$7$ITERATIONS$SALT$HASH``, PBKDF2-HMAC-SHA512 with a 12-byte salt, both in
    base64."""
    import base64
    import hashlib
    import secrets

    salt = secrets.token_bytes(12) if salt is None else salt
    digest = hashlib.pbkdf2_hmac("sha512", password.encode(), salt, iterations)
    b64 = base64.b64encode
    return f"$7${iterations}${b64(salt).decode()}${b64(digest).decode()}"


def write_broker_setup(
    folder: str | Path,
    radars: list[str],
    *,
    port: int | None = None,
    bind: str = "0.0.0.0",
    tls_cert: str | None = None,
    tls_key: str | None = None,
    tls_ca: str | None = None,
    require_certificate: bool = False,
    run_as: str | None = None,
) -> dict[str, Path]:
    """A mosquitto setup for a site: one account per radar node (allowed to publish on its
    own topic ``oracle/radar/<name>`` and nothing else), one for the fusion services
    (:data:`FUSION_ACCOUNT`: reads every radar and every area's slots, publishes
    ``oracle/fused`` and a site's ``oracle/<site>/...`` topics and Home Assistant's
    discovery) and one for Home Assistant (:data:`VIEWER_ACCOUNT`: reads them, writes only
    ``homeassistant/status``); anonymous clients refused; with
    ``tls_cert`` / ``tls_key`` (the broker's certificate; ``tls_ca`` the CA that signed the
    clients' certificates where ``require_certificate``) a TLS listener (port 8883 unless
    given), else plain (1883). Writes ``mosquitto.conf``, ``passwd`` (hashed), ``acl`` and
    ``accounts/<name>.password`` (mode 0600: each account's password, for its machine's
    ``--password-file``). mosquitto started as root runs as the user ``mosquitto``
    (``run_as`` another): that user must be able to read ``passwd`` and ``acl`` (mode 0640:
    ``chgrp mosquitto passwd acl``). Returns ``{account: password file}``."""
    import os
    import secrets

    from oracle_radar.service.bus import FUSED_TOPIC, RADAR_TOPIC

    d = Path(folder)
    if (tls_cert is None) != (tls_key is None):
        raise ValueError("a TLS listener needs the broker's certificate and its key")
    if require_certificate and tls_ca is None:
        raise ValueError("asking clients for certificates needs the CA that signs them")
    names = list(dict.fromkeys(radars))
    bad = [
        r
        for r in names
        if not r
        or any(c in r for c in "/#+ \t\n")
        or r in (FUSION_ACCOUNT, VIEWER_ACCOUNT, BRIDGE_ACCOUNT)
    ]
    if bad:
        raise ValueError(f"radar names that cannot be accounts and topics: {bad}")
    (d / "accounts").mkdir(parents=True, exist_ok=True)
    files, hashed = {}, []
    for account in [FUSION_ACCOUNT, VIEWER_ACCOUNT, BRIDGE_ACCOUNT, *names]:
        password = secrets.token_urlsafe(18)
        path = d / "accounts" / f"{account}.password"
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as fh:
            fh.write(password + "\n")
        files[account] = path
        hashed.append(f"{account}:{mosquitto_hash(password)}")
    passwd = d / "passwd"
    passwd.write_text("\n".join(hashed) + "\n")
    passwd.chmod(0o640)
    acl = [
        f"user {FUSION_ACCOUNT}",
        f"topic read {RADAR_TOPIC}#",
        f"topic write {FUSED_TOPIC}",
        "topic readwrite oracle/+/areas/#",  # an area's slots, for the building map
        "topic write oracle/+/tracks",
        "topic write oracle/+/zones/#",
        "topic write oracle/+/status",
        "topic write homeassistant/#",
        "",
        f"user {VIEWER_ACCOUNT}",
        f"topic read {FUSED_TOPIC}",
        "topic read oracle/+/tracks",
        "topic read oracle/+/zones/#",
        "topic read oracle/+/status",
        "topic read homeassistant/#",
        "topic write homeassistant/status",
        "",
        f"user {BRIDGE_ACCOUNT}",
        f"topic readwrite {RADAR_TOPIC}#",
        "topic readwrite oracle/+/areas/#",
        "",
    ]
    for r in names:
        acl += [f"user {r}", f"topic write {RADAR_TOPIC}{r}", f"topic read {FUSED_TOPIC}", ""]
    (d / "acl").write_text("\n".join(acl))
    tls = tls_cert is not None
    conf = [
        "# written by oracle broker-setup: one account per radar node, one for the service",
        "per_listener_settings false",
        *([f"user {run_as}"] if run_as else []),
        "allow_anonymous false",
        "max_packet_size 262144",  # (a track set of 100 tracks is about 30 kB)
        # each message at once (with Nagle's algorithm a small message may wait up to 40 ms
        # for the acknowledgement of the one before)
        "set_tcp_nodelay true",
        "persistence true",  # the service's session and its queued messages outlive a restart
        f"persistence_location {d.resolve()}/",
        "autosave_interval 1",
        f"password_file {(d / 'passwd').resolve()}",
        f"acl_file {(d / 'acl').resolve()}",
        f"listener {port or (8883 if tls else 1883)} {bind}",
    ]
    if tls:
        conf += [f"certfile {Path(tls_cert).resolve()}", f"keyfile {Path(tls_key).resolve()}"]
        if tls_ca is not None:
            conf.append(f"cafile {Path(tls_ca).resolve()}")
        conf.append(f"require_certificate {'true' if require_certificate else 'false'}")
    (d / "mosquitto.conf").write_text("\n".join(conf) + "\n")
    return files


def make_certificates(folder: str | Path, host: str = "127.0.0.1") -> dict[str, str]:
    """A throw-away CA and a broker certificate it signed for ``host`` (an IP address), made
    with the ``openssl`` command (for tests and benchmarks on loopback; a site uses its own
    CA). Returns the paths ``{"ca", "cert", "key"}``."""
    d = Path(folder)
    d.mkdir(parents=True, exist_ok=True)
    if not shutil.which("openssl"):
        raise RuntimeError("making certificates needs the openssl command")
    (d / "ext").write_text(f"subjectAltName=IP:{host}\n")
    for args in (
        ["req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out",
         "ca.pem", "-days", "2", "-subj", "/CN=oracle-radar test CA"],
        ["req", "-newkey", "rsa:2048", "-nodes", "-keyout", "server.key", "-out",
         "server.csr", "-subj", f"/CN={host}"],
        ["x509", "-req", "-in", "server.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
         "-CAcreateserial", "-out", "server.pem", "-days", "2", "-extfile", "ext"],
    ):  # fmt: skip
        subprocess.run(["openssl", *args], cwd=d, check=True, capture_output=True)
    return {"ca": str(d / "ca.pem"), "cert": str(d / "server.pem"), "key": str(d / "server.key")}
