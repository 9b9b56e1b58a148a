"""Helpers the ``oracle`` command's modules share: errors, option groups, small parsers."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path


class CliError(Exception):
    """A one-line reason for a non-zero exit."""


def _radars(value: str | None) -> list[str] | None:
    if value is None:
        return None
    names = [v.strip() for v in value.split(",") if v.strip()]
    if not names:
        raise CliError("--radars needs at least one radar name")
    return names


def _add_tracker_options(s: argparse.ArgumentParser) -> None:
    s.add_argument(
        "--tracker",
        choices=("cloud", "ld2450"),
        help="what the points are: a radar's point cloud, several points per person, "
        "clustered (cloud, the default), or an HLK-LD2450's targets, one point per person "
        "(ld2450, the default for an LD2450 source)",
    )
    s.add_argument(
        "--static-doppler",
        type=float,
        metavar="MPS",
        help="drop points whose |doppler| is at most MPS m/s before tracking: static-clutter "
        "removal for radars configured without it (0: the zero-doppler bin only; by default "
        "that bin is dropped for a radar whose first points are mostly at zero doppler)",
    )
    s.add_argument(
        "--keep-static",
        action="store_true",
        help="keep the zero-doppler points of a radar whose points are mostly at zero doppler "
        "(by default its zero-doppler bin is dropped before tracking, and a note says so)",
    )
    s.add_argument(
        "--refine-eps",
        type=float,
        metavar="M",
        help="cluster again with this radius (m) every cluster wider than one person, to "
        "divide people who walk abreast (TrackerConfig.refine_eps_m; default 0.25 for point "
        "clouds; 0: off)",
    )


def _add_ti_options(s: argparse.ArgumentParser, radar_required: bool) -> None:
    """A TI radar's name, configuration and mounting (``import-ti``, ``node``)."""
    s.add_argument("--radar", required=radar_required, help="the radar's name")
    s.add_argument("--cfg", help="the chirp configuration (.cfg): frame period, elevation tilt")
    s.add_argument("--frame-period", type=float, metavar="S", help="seconds between frames")
    s.add_argument(
        "--elevation-tilt",
        type=float,
        metavar="DEG",
        help="downward tilt of the radar, levelled out of points and tracks (default: the "
        "cfg's sensorPosition, else 0)",
    )
    s.add_argument(
        "--points-only",
        action="store_true",
        help="the points, for oracle's tracker, not TI's tracks",
    )


def _add_mirror_option(s: argparse.ArgumentParser) -> None:
    s.add_argument(
        "--mirror-x",
        action="store_true",
        help="an HLK-LD2450 whose x points left when looking along its boresight",
    )


def _refine_eps(value: float) -> float | None:
    """``--refine-eps``: 0 turns the finer clustering off."""
    return None if value == 0 else value


def _tracker_config(a: argparse.Namespace, default: str = "cloud"):
    import dataclasses

    from oracle_radar.io.ld2450 import TRACKER as LD2450_TRACKER
    from oracle_radar.sensor.tracker import TrackerConfig

    base = LD2450_TRACKER if (a.tracker or default) == "ld2450" else TrackerConfig()
    try:
        base = dataclasses.replace(base, static_doppler_mps=a.static_doppler)
    except ValueError as exc:
        raise CliError(f"--static-doppler: {exc}") from None
    if a.refine_eps is not None:
        try:
            base = dataclasses.replace(base, refine_eps_m=_refine_eps(a.refine_eps))
        except ValueError as exc:
            raise CliError(f"--refine-eps: {exc}") from None
    return base


def _keep_static(a: argparse.Namespace, default: str = "cloud") -> bool:
    """Whether a radar's zero-doppler points are kept however many they are: asked for, or
    an HLK-LD2450 (its points are targets, and a person standing still has speed 0)."""
    return a.keep_static or (a.tracker or default) == "ld2450"


def _note_clouds(
    tally: dict[str, list], a: argparse.Namespace, tracker, dropped: dict[str, float]
) -> None:
    """A note per radar whose zero-doppler bin was dropped (``dropped``: radar -> share of
    zero-doppler points), or, with ``--keep-static``, that would have been,
    and, where ``tracker`` clusters finer, per radar whose clouds are stacked frames, from a
    :func:`~oracle_radar.sensor.static.count_static` tally."""
    from oracle_radar.sensor.static import STATIC_AUTO_SHARE

    for r, share in dropped.items():
        print(
            f"oracle: note: {100 * share:.0f} % of radar {r}'s first points have zero doppler "
            "(static clutter the radar did not remove): its zero-doppler bin is dropped "
            "before tracking (--keep-static keeps it)",
            file=sys.stderr,
        )
    for r, (n, zero, clouds, stacked) in tally.items():
        if a.static_doppler is None and a.keep_static and zero > STATIC_AUTO_SHARE * n:
            print(
                f"oracle: note: {100 * zero / n:.0f} % of radar {r}'s points have zero doppler "
                "(static clutter the radar did not remove); kept (--keep-static)",
                file=sys.stderr,
            )
        if tracker.refine_eps_m is not None and stacked > 0.5 * clouds:
            print(
                f"oracle: note: {stacked} of radar {r}'s {clouds} clouds repeat most of the "
                "cloud before (several frames stacked into each); the tracker does not "
                "cluster those finer (--refine-eps)",
                file=sys.stderr,
            )


def _recording(a: argparse.Namespace, radars=None):
    """The messages of ``a.recording``: a bad line (cut, malformed, a damaged ``.gz``) is
    skipped and named afterwards (:func:`_say_skipped`); with ``--strict`` the first one
    stops the command with its file, line and field."""
    from oracle_radar.io.recording import iter_recording

    a.skipped_lines = []
    mode = "raise" if getattr(a, "strict", False) else "skip"
    return iter_recording(a.recording, radars=radars, on_error=mode, errors=a.skipped_lines)


def _say_skipped(a: argparse.Namespace) -> None:
    errs = getattr(a, "skipped_lines", [])
    if errs:
        some = errs if len(errs) <= 5 else [*errs[:4], "...", errs[-1]]  # (the last: why it ends)
        shown = "; ".join(str(e) for e in some)
        print(
            f"oracle: warning: {len(errs)} bad line(s) of {a.recording} skipped (--strict "
            f"stops at the first): {shown}",
            file=sys.stderr,
        )


def _ti_settings(a: argparse.Namespace, need_period: bool) -> tuple[float | None, float]:
    """(frame period s, downward tilt deg) of a TI radar: the options, else its --cfg."""
    from oracle_radar.io.ti import read_ti_config

    cfg = read_ti_config(a.cfg) if a.cfg else None
    period = a.frame_period if a.frame_period is not None else cfg and cfg.frame_period_s
    if need_period and (not period or period <= 0):
        raise CliError("the frame period is unknown: give --frame-period or a --cfg with frameCfg")
    tilt = a.elevation_tilt
    if tilt is None:
        tilt = cfg.elevation_tilt_deg if cfg and cfg.elevation_tilt_deg is not None else 0.0
    return period, tilt


def _live():
    """The service modules, or a clear reason why they cannot run."""
    try:
        import paho.mqtt.client  # noqa: F401
    except ImportError:
        raise CliError(
            "the live service needs paho-mqtt: pip install '.[live]' in the oracle-radar folder"
        ) from None
    from oracle_radar.service import bus

    return bus


def _consistency(a: argparse.Namespace) -> dict | None:
    """The FusionConfig settings of ``--consistency-check`` (None: the defaults)."""
    from oracle_radar.fusion.config import CONSISTENCY_GATE

    return {"consistency_gate": CONSISTENCY_GATE} if a.consistency_check else None


def _max_latency(a: argparse.Namespace) -> float:
    if not 0 <= a.max_latency < math.inf:
        raise CliError("--max-latency must be a finite number of seconds >= 0")
    return a.max_latency


def _floor(site):
    """A site's floor as the fusion center's boundary (None: no floor given)."""
    if not site.floor:
        return None
    return tuple(tuple(map(tuple, p.tolist())) for p in site.floor)


def _add_consistency_check(s: argparse.ArgumentParser, help: str) -> None:
    """The ``--consistency-check`` / ``--no-consistency-check`` switch (off by default) of
    the commands that fuse; :func:`_consistency` reads it."""
    s.add_argument(
        "--consistency-check", action=argparse.BooleanOptionalAction, default=False, help=help
    )


def _add_max_latency(s: argparse.ArgumentParser) -> None:
    """``--max-latency S`` (FusionConfig.max_latency_s) of ``oracle fuse`` and ``oracle serve``:
    the one is the other's replay only with the same value."""
    s.add_argument(
        "--max-latency",
        type=float,
        default=0.1,
        metavar="S",
        help="a slot is fused this long after its end on the fusion center's clock (default "
        "0.1); a track set that arrives later is late and not fused. Raise it for radars "
        "whose messages take longer to arrive (Wi-Fi, a loaded machine); every slot comes "
        "out that much later",
    )


def _write_json(path: str | None, obj: object) -> None:
    """The benchmarks' ``--json FILE``: write ``obj`` there when asked."""
    if path:
        Path(path).write_text(json.dumps(obj, indent=2) + "\n", encoding="utf-8")


def _fusion_settings(pairs: Sequence[str]) -> dict:
    """``--fusion-set KEY=VALUE`` strings as :class:`FusionConfig` settings
    (:func:`_config_settings`); the slot and rule the benchmark sets itself are refused."""
    from oracle_radar.fusion import FusionConfig

    return _config_settings(pairs, FusionConfig, "--fusion-set", {"slot_s", "rule"})


def _calibration_settings(pairs: Sequence[str]) -> dict:
    """``--calibration-set KEY=VALUE`` strings as :class:`CalibrationConfig` settings."""
    from oracle_radar.calibration import CalibrationConfig

    return _config_settings(pairs, CalibrationConfig, "--calibration-set", set())


def _config_settings(pairs: Sequence[str], cls: type, flag: str, fixed: set[str]) -> dict:
    """``KEY=VALUE`` strings as settings of the dataclass ``cls``: ``none`` is None,
    ``true`` / ``false`` booleans, then an int, a float or the text; unknown keys, and
    those in ``fixed``, are refused, and so is a set the class itself refuses."""
    import dataclasses

    names = {f.name for f in dataclasses.fields(cls)} - fixed
    out: dict = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or key not in names:
            raise CliError(
                f"{flag} {pair!r}: not KEY=VALUE with KEY a {cls.__name__} setting "
                f"({', '.join(sorted(names))})"
            )
        low = text.strip().lower()
        if low == "none":
            value = None
        elif low in ("true", "false"):
            value = low == "true"
        else:
            try:
                value = int(text)
            except ValueError:
                try:
                    value = float(text)
                except ValueError:
                    value = text
        out[key] = value
    try:
        cls(**out)
    except (TypeError, ValueError) as exc:
        raise CliError(f"{flag}: {exc}") from None
    return out
