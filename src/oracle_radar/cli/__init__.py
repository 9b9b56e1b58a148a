"""The ``oracle`` command: parses arguments and calls the library; nothing else. One module
per command group (:mod:`.data`, :mod:`.pipeline`, :mod:`.live`, :mod:`.bench`,
:mod:`.bench_tuning` and :mod:`.bench_system`), each with its commands' parsers
(``add_NAME``) and their ``cmd_NAME``; :mod:`.common` holds what they share."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from oracle_radar import __version__
from oracle_radar.cli import bench, bench_system, bench_tuning, data, live, pipeline
from oracle_radar.cli.common import CliError, _consistency, _fusion_settings
from oracle_radar.io.errors import FormatError

__all__ = [
    "CliError",
    "_consistency",
    "_fusion_settings",
    "build_parser",
    "main",
    "reference_markdown",
]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="oracle",
        description="People tracking with self-calibrating networks of mmWave radars.",
    )
    p.add_argument("--version", action="version", version=f"oracle-radar {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    data.add_simulate(sub)
    data.add_track(sub)
    data.add_import_ti(sub)
    data.add_import_ld2450(sub)
    live.add_serve(sub)
    live.add_map(sub)
    live.add_broker_setup(sub)
    live.add_node(sub)
    data.add_evaluate(sub)
    pipeline.add_calibrate(sub)
    pipeline.add_fuse(sub)
    pipeline.add_demo(sub)
    b = sub.add_parser("bench", help="benchmarks").add_subparsers(
        dest="bench", required=True, metavar="BENCH"
    )
    bench_system.add_watch(b)
    bench_system.add_mirror(b)
    bench_system.add_modules(b)
    bench.add_digest(b)
    bench_system.add_view(b)
    bench_system.add_soak(b)
    bench.add_zones(b)
    bench.add_realism(b)
    bench.add_calibration(b)
    bench.add_fusion(b)
    bench.add_accuracy(b)
    bench_tuning.add_tuning(b)
    bench_system.add_realdata(b)
    bench_system.add_speed(b)
    bench_system.add_commands(b)
    bench_tuning.add_false_positives(b)
    bench_tuning.add_misses(b)
    bench_system.add_live(b)
    bench_system.add_building(b)
    return p


def reference_markdown(width: int = 100) -> str:
    """The CLI reference (docs/cli.md): every command's ``--help``, at a fixed width."""
    import os

    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(width)
    try:
        parser = build_parser()
        parts = [("oracle", parser)]
        stack = [("oracle", parser)]
        while stack:
            prefix, p = stack.pop(0)
            for action in p._actions:
                if isinstance(action, argparse._SubParsersAction):
                    for name, sp in action.choices.items():
                        parts.append((f"{prefix} {name}", sp))
                        stack.append((f"{prefix} {name}", sp))
        out = []
        for name, p in parts:
            out.append(f"### `{name}`\n\n```\n{p.format_help().rstrip()}\n```\n")
        return "\n".join(out)
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    a = parser.parse_args(argv)
    a.argv = argv
    try:
        return int(a.func(a) or 0)
    except (FormatError, CliError) as exc:
        print(f"oracle: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0
