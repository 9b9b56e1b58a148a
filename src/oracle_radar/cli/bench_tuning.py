"""``oracle bench tune-baselines``, ``tune-fusion``, ``false-positives`` and ``misses``:
the studies that choose settings, on the protocol's *tune* and *validate* splits or the
older tuning sequences, never on *test* (docs/methodology.md)."""

from __future__ import annotations

import argparse

from oracle_radar.cli.common import CliError, _write_json


def cmd_bench_tune_baselines(a: argparse.Namespace) -> int:
    from oracle_radar.bench.baselines import tune_baselines

    rows = tune_baselines(a.workers, split=a.split)
    print("| baseline | settings | MOTA % | MOTP m | IDF1 % | runs |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        kw = ", ".join(f"{k}={v:g}" for k, v in r["settings"].items())
        print(
            f"| {r['baseline']} | {kw} | {r['mota']:.1f} | {r['motp_m']:.3f} | "
            f"{r['idf1']:.1f} | {r['runs']} |"
        )
    _write_json(a.json, rows)
    return 0


def cmd_bench_tune_fusion(a: argparse.Namespace) -> int:
    from oracle_radar.bench.tuning import tune_fusion

    try:
        people = tuple(int(n) for n in a.people.split(","))
    except ValueError:
        raise CliError(f"--people: not a comma-separated list of numbers: {a.people!r}") from None
    try:
        rows = tune_fusion(
            a.workers,
            a.slot_ratio,
            people,
            a.seeds,
            split=a.split,
            variants=tuple(a.variants.split(",")),
            radars=a.radars,
            only=tuple(w for w in (a.only or "").split(",") if w),
        )
    except ValueError as exc:
        raise CliError(
            f"--slot-ratio / --people / --seeds / --split / --variants / --radars / --only: {exc}"
        ) from None
    print(
        "| fusion center | MOTA % | MOTP m | IDF1 % | false positives % | reported ids "
        "| started | runs |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['variant']} | {r['mota']:.1f} | {r['motp_m']:.3f} | {r['idf1']:.1f} | "
            f"{r['false_positives']:.1f} | {r['ids']:.1f} | {r['started']:.1f} | {r['runs']} |"
        )
    _write_json(a.json, rows)
    return 0


def cmd_bench_false_positives(a: argparse.Namespace) -> int:
    from oracle_radar.bench.tuning import false_positive_context, false_positive_frames, kinds_table

    try:
        people = tuple(int(n) for n in a.people.split(","))
        frames, n_seqs = false_positive_frames(
            a.split,
            people,
            tuple(a.variants.split(",")),
            tuple(a.trackers.split(",")),
            a.workers,
        )
    except ValueError as exc:
        raise CliError(f"--split / --people / --variants / --trackers: {exc}") from None
    rows, context = kinds_table(frames, n_seqs), false_positive_context(frames)
    print(f"{len(frames)} false-positive track-frames in {n_seqs} sequences")
    print("| kind | in the room | track lived >= 2 s | track-frames | share % |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['kind']} | {'yes' if r['in_room'] else 'no'} | "
            f"{'yes' if r['lived_2s'] else 'no'} | {r['track_frames']} | {r['share']:.1f} |"
        )
    print()
    print("| what | value | track-frames | share % |")
    print("|---|---|---|---|")
    for r in context:
        print(f"| {r['aspect']} | {r['value']} | {r['track_frames']} | {r['share']:.1f} |")
    _write_json(a.json, {"kinds": rows, "context": context})
    return 0


def cmd_bench_misses(a: argparse.Namespace) -> int:
    from oracle_radar.bench.misses import miss_causes

    try:
        rows, n_seqs, n = miss_causes(
            a.split,
            people=tuple(int(k) for k in a.people.split(",")),
            variants=tuple(a.variants.split(",")),
            trackers=tuple(a.trackers.split(",")),
            workers=a.workers,
        )
    except ValueError as exc:
        raise CliError(f"--split / --people / --variants / --trackers: {exc}") from None
    print(f"{n} missed person-frames in {n_seqs} sequences")
    print("| what the slot held near the person | person-frames | share % |")
    print("|---|---|---|")
    for r in rows:
        print(f"| {r['cause']} | {r['person_frames']} | {r['share']:.1f} |")
    _write_json(a.json, rows)
    return 0


def add_tuning(b) -> None:
    """``oracle bench tune-baselines`` and ``oracle bench tune-fusion``."""
    for name, func, text in (
        (
            "tune-baselines",
            cmd_bench_tune_baselines,
            "choose the baselines' settings on tuning sequences (not the benchmark's)",
        ),
        (
            "tune-fusion",
            cmd_bench_tune_fusion,
            "the fusion center's association variants on the baselines' tuning sequences",
        ),
    ):
        s = b.add_parser(name, help=text)
        s.add_argument("--workers", type=int, default=2)
        s.add_argument("--json", help="also write the table as JSON to this file")
        if name == "tune-baselines":
            s.add_argument(
                "--split",
                choices=("tune", "validate"),
                help="the protocol's split to tune on (3 people, the real variant, setups 1 "
                "and 2); default: the older tuning sequences of the simulator's classic model",
            )
        if name == "tune-fusion":
            s.add_argument(
                "--split",
                choices=("tune", "validate"),
                help="the protocol's split instead (its sequences of --people with every "
                "per-radar tracker; the test split chooses nothing); default: the older "
                "tuning sequences of the simulator's classic model",
            )
            s.add_argument(
                "--variants",
                default="real",
                help="with --split: the simulator variants, comma-separated (default real)",
            )
            s.add_argument(
                "--slot-ratio",
                type=float,
                default=1.0,
                help="slot length T_c in radar frame periods (default 1)",
            )
            s.add_argument(
                "--radars",
                type=int,
                default=3,
                help="fuse r1-r3 (3, the default) or each pair of them (2: three runs a "
                "sequence) or each alone (1)",
            )
            s.add_argument(
                "--only",
                help="just the variants whose names contain one of these comma-separated "
                "words (e.g. default,newcomers)",
            )
            s.add_argument(
                "--people",
                default="3",
                help="numbers of people, comma-separated: 12 sequences each (default 3)",
            )
            s.add_argument(
                "--seeds",
                type=int,
                default=1,
                help="seeds of each: 5000+, 6000+, ... (default 1; the benchmark's are 0-1999)",
            )
        s.set_defaults(func=func)


def add_false_positives(b) -> None:
    """``oracle bench false-positives``."""
    s = b.add_parser(
        "false-positives",
        help="where the fusion center's false positives are (duplicates, offsets, phantoms)",
        description="The default fusion center on a split's sequences (radars r1-r3, true "
        "poses): every fused track-frame that matches nobody, by kind, in or outside the "
        "room, and by its track's life. Not on the test split.",
    )
    _study_args(s)
    s.set_defaults(func=cmd_bench_false_positives)


def _study_args(s) -> None:
    """The options of a study of the default fusion center on a split's sequences."""
    s.add_argument("--split", choices=("tune", "validate"), default="tune")
    s.add_argument("--people", default="3", help="comma-separated (default 3)")
    s.add_argument("--variants", default="real", help="comma-separated (default real)")
    s.add_argument("--trackers", default="ours", help="comma-separated (default ours)")
    s.add_argument("--workers", type=int, default=1)
    s.add_argument("--json", help="also write the rows as JSON to this file")


def add_misses(b) -> None:
    """``oracle bench misses``."""
    s = b.add_parser(
        "misses",
        help="why the fusion center misses people (nothing to fuse, or a track held back)",
        description="The default fusion center on a split's sequences (radars r1-r3, true "
        "poses): every person-frame no fused track matches, by what the slot held near the "
        "person: no radar's track, a central track held back by a report filter (which), "
        "or one matched to someone else. Not on the test split.",
    )
    _study_args(s)
    s.set_defaults(func=cmd_bench_misses)
