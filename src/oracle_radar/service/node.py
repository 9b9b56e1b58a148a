"""A radar node: what runs beside each radar, publishing its messages on the bus.

Sources: a recording replayed at its recorded pace (timestamps moved to now, as if the
radars were live), a TI or HLK-LD2450 capture replayed the same way, or the UART of a TI
radar or an HLK-LD2450 read live (a serial device; each frame stamped with the node's clock
when it is complete).
Messages with points and no tracks go through the per-radar tracker first, so the bus
carries track sets.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from oracle_radar.io.ld2450 import LD2450Parser, LD2450Stats, ld2450_messages
from oracle_radar.io.recording import RadarMessage, message_to_dict
from oracle_radar.io.ti import TIParser, TIStats, ti_messages
from oracle_radar.sensor.tracker import TrackerConfig, track_messages
from oracle_radar.service.bus import RADAR_TOPIC


def encode(msg: RadarMessage) -> bytes:
    """A radar message as the bytes of one MQTT message (the recording format's JSON)."""
    return json.dumps(message_to_dict(msg, point_decimals=4), separators=(",", ":")).encode()


def paced(
    messages: Iterable[RadarMessage],
    *,
    clock: Callable[[], float] = time.time,
    sleep: Callable[[float], None] = time.sleep,
) -> Iterator[RadarMessage]:
    """Messages at their recorded pace (by ``rx`` where a message has it, else ``t``), each
    restamped ``t + (start - first)`` so that it looks live; ``rx`` is dropped (the fusion
    service stamps its own)."""
    start = first = None
    for msg in messages:
        when = msg.rx if msg.rx is not None else msg.t
        if first is None:
            start, first = clock(), when
        wait = start + (when - first) - clock()
        if wait > 0:
            sleep(wait)
        yield msg.replace(t=msg.t + (start - first), rx=None)


def serial_frames(read: Callable[[], bytes], parser) -> Iterator:
    """The frames of a radar's UART: ``read()`` returns the bytes available (b"" when none
    came in its timeout) and raises EOFError at the end of the stream; ``parser`` (a
    :class:`~oracle_radar.io.ti.TIParser` or :class:`~oracle_radar.io.ld2450.LD2450Parser`)
    turns them into frames as they complete."""
    while True:
        try:
            data = read()
        except EOFError:
            break
        yield from parser.feed(data)
    yield from parser.close()


def serial_ti_messages(
    read: Callable[[], bytes],
    radar: str,
    *,
    clock: Callable[[], float] = time.time,
    stats: TIStats | None = None,
    **kw,
) -> Iterator[RadarMessage]:
    """Radar messages from a TI data port (:func:`serial_frames`), each frame stamped with
    ``clock()`` once it is complete; ``kw`` as :func:`ti_messages`."""
    parser = TIParser(stats=stats if stats is not None else TIStats())
    return ti_messages(serial_frames(read, parser), radar, clock=clock, **kw)


def serial_ld2450_messages(
    read: Callable[[], bytes],
    radar: str,
    *,
    clock: Callable[[], float] = time.time,
    stats: LD2450Stats | None = None,
    mirror_x: bool = False,
) -> Iterator[RadarMessage]:
    """Radar messages (the targets as points) from an HLK-LD2450's UART
    (:func:`serial_frames`), each frame stamped with ``clock()`` once it is complete."""
    parser = LD2450Parser(stats=stats if stats is not None else LD2450Stats())
    return ld2450_messages(serial_frames(read, parser), radar, clock=clock, mirror_x=mirror_x)


def serial_reader(
    device: str,
    baud: int = 921600,
    *,
    eof_idle_s: float | None = None,
    reopen_s: float | None = None,
    on_reopen: Callable[[], None] | None = None,
    say: Callable[[str], None] = lambda text: print(text, flush=True),
) -> Callable[[], bytes]:
    """A ``read()`` for :func:`serial_frames` on a serial device (pyserial): the
    bytes waiting (b"" after 0.1 s without any); EOFError when the device goes away or,
    with ``eof_idle_s``, once bytes have come and then none for that long. OSError when
    the device cannot be opened.

    ``reopen_s``: a device that goes away (unplugged, the radar rebooting) is waited for
    up to that long, reopened when it is back (``on_reopen()`` then, e.g. to configure a TI
    radar again), and read on; ``say`` hears of both. Only after that long does the read
    end (EOFError)."""
    import serial

    def open_port():
        return serial.Serial(device, baud, timeout=0.1)

    try:
        state = {"port": open_port()}
    except serial.SerialException as exc:
        raise OSError(f"{device}: {exc}") from None
    last: list[float | None] = [None]  # when bytes last came

    def reopen() -> None:
        try:
            state["port"].close()
        except (serial.SerialException, OSError):
            pass
        say(f"{device}: gone; waiting up to {reopen_s:g} s for it to come back")
        deadline = time.monotonic() + reopen_s
        while time.monotonic() < deadline:
            try:
                state["port"] = open_port()
            except (serial.SerialException, OSError):
                time.sleep(0.2)
                continue
            say(f"{device}: back, reading again")
            last[0] = None
            if on_reopen is not None:
                on_reopen()
            return
        raise EOFError

    def read() -> bytes:
        try:
            port = state["port"]
            data = port.read(max(1, port.in_waiting))
        except (serial.SerialException, OSError):
            if not reopen_s:
                raise EOFError from None
            reopen()
            return b""
        now = time.monotonic()
        if data:
            last[0] = now
        elif eof_idle_s is not None and last[0] is not None and now - last[0] >= eof_idle_s:
            raise EOFError
        return data

    return read


def teed(read: Callable[[], bytes], fh) -> Callable[[], bytes]:
    """``read`` that also writes every byte it returns to the binary file ``fh`` (a capture
    for ``oracle import-ti`` / ``import-ld2450``), flushed as it comes."""

    def read_and_save() -> bytes:
        data = read()
        if data:
            fh.write(data)
            fh.flush()
        return data

    return read_and_save


class RadarConfigError(RuntimeError):
    """A radar refused its configuration, or did not answer."""


def ti_commands(path: str | Path) -> list[tuple[int, str]]:
    """The CLI commands of a TI ``.cfg`` file with their line numbers (blank lines and
    ``%`` comments left out)."""
    try:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise RadarConfigError(f"{path}: cannot open: {exc.strerror or exc}") from None
    out = []
    for k, line in enumerate(text.splitlines(), 1):
        cmd = " ".join(line.split("%", 1)[0].split())
        if cmd:
            out.append((k, cmd))
    return out


def configure_ti(
    write: Callable[[bytes], object],
    readline: Callable[[], bytes],
    commands: list[tuple[int, str]],
    *,
    source: str = "cfg",
    timeout_s: float = 3.0,
    clock: Callable[[], float] = time.monotonic,
) -> int:
    """Send a chirp configuration to a TI radar's CLI port, one command at a time, each
    answered before the next: TI's CLI echoes the command after its prompt
    (``mmwDemo:/>``) and answers ``Done``, ``Error <code>`` or ``'<cmd>' is not recognized
    as a CLI command``. ``readline()`` returns a line, or b"" when none came in its own
    timeout. Returns how many commands were sent; RadarConfigError names the cfg line of
    a command refused or not answered within ``timeout_s``."""
    for k, cmd in commands:
        write((cmd + "\n").encode())
        deadline = clock() + timeout_s
        while True:
            answer = readline().decode("ascii", errors="replace").strip()
            answer = answer.rsplit("/>", 1)[-1].strip()  # after the prompt
            if answer == "Done":
                break
            if answer.startswith("Error") or "not recognized" in answer:
                raise RadarConfigError(f"{source}:{k}: the radar answered {answer!r} to {cmd!r}")
            if clock() > deadline:
                raise RadarConfigError(f"{source}:{k}: no answer to {cmd!r} in {timeout_s:g} s")
    return len(commands)


def configure_ti_radar(
    device: str, cfg: str | Path, baud: int = 115200, timeout_s: float = 3.0
) -> Callable[[], None]:
    """Configure a TI radar over its CLI port (a serial device, pyserial) from a ``.cfg``
    file (:func:`configure_ti`); returns a ``stop()`` that sends ``sensorStop`` and closes
    the port. OSError when the device cannot be opened."""
    import serial

    commands = ti_commands(cfg)
    try:
        port = serial.Serial(device, baud, timeout=0.1)
    except serial.SerialException as exc:
        raise OSError(f"{device}: {exc}") from None
    port.reset_input_buffer()  # a boot banner or an old prompt
    try:
        configure_ti(port.write, port.readline, commands, source=str(cfg), timeout_s=timeout_s)
    except BaseException:
        port.close()
        raise

    def stop() -> None:
        try:
            port.write(b"sensorStop\n")
            port.flush()
        except (serial.SerialException, OSError):
            pass  # the radar is gone: nothing to stop
        port.close()

    return stop


def run_node(
    messages: Iterable[RadarMessage],
    publish: Callable[[str, bytes], None],
    *,
    tracker: TrackerConfig | None = None,
    keep_static: bool = False,
) -> int:
    """Publish each message (tracked first when it has only points; ``keep_static``: see
    :func:`~oracle_radar.sensor.tracker.track_messages`) on ``oracle/radar/<name>``;
    returns how many were published."""
    from oracle_radar.fusion import kernels

    kernels.warm_up()  # now, not in the first frames: a paced replay would publish late
    n = 0
    for msg in track_messages(messages, tracker, keep_static=keep_static):
        if msg.has_tracks:
            publish(RADAR_TOPIC + msg.radar, encode(msg))
            n += 1
    return n
