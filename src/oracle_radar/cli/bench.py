"""``oracle bench ...`` of accuracy: the paper's tables, the protocol's splits, zones,
realism and the digest (the reports are in :mod:`oracle_radar.bench`; the tuning studies
are in :mod:`.bench_tuning`, the running system's and real data's in :mod:`.bench_system`)."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from oracle_radar.cli.common import (
    CliError,
    _add_consistency_check,
    _calibration_settings,
    _consistency,
    _fusion_settings,
    _refine_eps,
    _write_json,
)


def cmd_bench_calibration(a: argparse.Namespace) -> int:
    from oracle_radar.bench.calibration import (
        calibration_scenarios,
        format_calibration,
        format_clock,
        run_calibration_bench,
        summarize_calibration,
    )

    scores = run_calibration_bench(
        calibration_scenarios(
            seeds=range(a.first_seed, a.first_seed + a.seeds), duration_s=a.duration
        ),
        a.workers,
    )
    summary = summarize_calibration(scores)
    print(format_calibration(summary))
    print(format_clock(summary))
    _write_json(a.json, summary)
    return 0


def cmd_bench_fusion(a: argparse.Namespace) -> int:
    from oracle_radar.bench.calibration import calibration_scenarios
    from oracle_radar.bench.fusion import (
        METHODS,
        best_single_check,
        error_mix,
        format_sweep,
        format_tab2,
        run_fusion_bench,
        run_slot_sweep,
        summarize_sweep,
        summarize_tab2,
    )

    scen = calibration_scenarios(seeds=range(a.seeds), duration_s=a.duration)
    report = {}
    if not a.sweep_only:
        scores = run_fusion_bench(scen, a.workers, rules=METHODS)
        for rule in METHODS:
            summary = summarize_tab2(scores, rule)
            print(f"fusion rule: {rule}")
            print(format_tab2(summary))
            report[rule] = {f"{n}p-{k}r-{lab}": v for (n, k, lab), v in summary.items()}
        for lab in ("GT", "SF"):
            wins, runs = best_single_check(scores, label=lab)
            print(
                f"3 people, 3 radars, {lab} poses: fused MOTA above the best single radar of "
                f"the combination in {wins} of {runs} runs"
            )
            report[f"beats_best_single_{lab}"] = [wins, runs]
            mix = error_mix(scores, label=lab)
            print(
                f"3 people, 3 radars, {lab} poses, % of person-frames: "
                + ", ".join(f"{k} {v:.1f}" for k, v in mix.items())
            )
            report[f"error_mix_{lab}"] = mix
    if not a.no_sweep:
        sweep = summarize_sweep(run_slot_sweep(scen, a.workers))
        print("slot length sweep (radars r1, r2, r3, true poses):")
        print(format_sweep(sweep))
        report["sweep"] = {str(k): v for k, v in sweep.items()}
    _write_json(a.json, report)
    return 0


def _int_list(text: str, option: str) -> tuple[int, ...]:
    try:
        return tuple(int(x) for x in text.split(","))
    except ValueError:
        raise CliError(f"{option}: not a comma-separated list of numbers: {text!r}") from None


def cmd_bench_split(a: argparse.Namespace) -> int:
    """`oracle bench accuracy --split NAME`: the held-out campaign on one split."""
    from oracle_radar.bench.protocol import run_split, write_split_report
    from oracle_radar.bench.splits import split_scenarios
    from oracle_radar.sim.people import TRAJECTORY_KINDS

    baselines = () if a.no_stonesoup or a.calibration_only else ("stonesoup", "stonesoup-chernoff")
    if baselines:
        _need_stonesoup()
    walks = tuple(a.walks.split(",")) if a.walks else TRAJECTORY_KINDS
    unknown = [w for w in walks if w not in TRAJECTORY_KINDS]
    if unknown:
        raise CliError(
            f"--walks: unknown walk {unknown[0]!r} (the walks: {', '.join(TRAJECTORY_KINDS)})"
        )
    try:
        scen = split_scenarios(
            a.split,
            trackers=tuple(a.trackers.split(",")),
            people=_int_list(a.people, "--people"),
            setups=_int_list(a.setups, "--setups"),
            variants=tuple(a.variants.split(",")),
            kinds=walks,
        )
    except ValueError as exc:
        raise CliError(str(exc)) from None
    bad = {s.tracker_kind for s in scen} - {"ours", "plain", "firmware"}
    if not scen or bad:
        raise CliError("--trackers / --people / --setups / --variants / --walks select no sequence")
    fusion = {**(_consistency(a) or {}), **_fusion_settings(a.fusion_set)}
    res = run_split(
        a.split,
        scen,
        a.workers,
        () if a.calibration_only else baselines,
        fusion=fusion or None,
        calibration_only=a.calibration_only,
        calibration=_calibration_settings(a.calibration_set) or None,
    )
    data = write_split_report(res, a.output, shlex.join(["oracle", *a.argv]))
    print("\n".join(data["targets"]))
    print(f"wrote {Path(a.output) / 'report.md'} and results.json")
    return 0


def _need_stonesoup() -> None:
    try:
        import stonesoup  # noqa: F401
    except ImportError:
        raise CliError(
            "the Stone Soup baseline needs Stone Soup: "
            "pip install '.[bench]' in the oracle-radar folder (or pass --no-stonesoup)"
        ) from None


def cmd_bench_accuracy(a: argparse.Namespace) -> int:
    from oracle_radar.bench.accuracy import paper_dataset, quick_dataset, run_accuracy
    from oracle_radar.bench.report import write_report

    if a.split is not None:
        return cmd_bench_split(a)
    if a.calibration_set:
        raise CliError("--calibration-set works with --split only")
    baselines = ("naive",) if a.no_stonesoup else ("naive", "stonesoup")
    if "stonesoup" in baselines:
        try:
            import stonesoup  # noqa: F401
        except ImportError:
            print(
                "error: the Stone Soup baseline needs Stone Soup: "
                "pip install '.[bench]' in the oracle-radar folder (or pass --no-stonesoup)",
                file=sys.stderr,
            )
            return 2
    if a.duration is not None and not a.duration > 0:
        print(f"error: --duration must be > 0 s, not {a.duration:g}", file=sys.stderr)
        return 2
    if a.quick:
        scen = quick_dataset(a.duration or 20.0)
    else:
        scen = paper_dataset(a.sequences, a.duration or 40.0)
    if a.refine_eps is not None:
        import dataclasses

        try:
            scen = [
                dataclasses.replace(
                    s,
                    tracker=dataclasses.replace(s.tracker, refine_eps_m=_refine_eps(a.refine_eps)),
                )
                for s in scen
            ]
        except ValueError as exc:
            print(f"error: --refine-eps: {exc}", file=sys.stderr)
            return 2
    fusion = {**(_consistency(a) or {}), **_fusion_settings(a.fusion_set)}
    res = run_accuracy(scen, a.workers, baselines, fusion=fusion or None)
    data = write_report(res, a.output, shlex.join(["oracle", *a.argv]))
    print("\n".join(data["targets"]))
    print(f"wrote {Path(a.output) / 'report.md'} and results.json, figures beside it")
    return 0


def cmd_bench_digest(a: argparse.Namespace) -> int:
    from oracle_radar.bench.digest import digest_scenarios, format_digest, run_digest

    d = run_digest(workers=a.workers, duration_s=a.duration)
    print(format_digest(d, len(digest_scenarios(a.duration))))
    if a.json:
        _write_json(a.json, d)
    return 0


def cmd_bench_zones(a: argparse.Namespace) -> int:
    import dataclasses

    from oracle_radar.bench.zones import format_zones, run_zones

    scores = run_zones(a.split, workers=a.workers)
    print(f"{len({s.seed for s in scores})} sequences of the {a.split} split")
    print(format_zones(scores))
    _write_json(a.json, [dataclasses.asdict(s) for s in scores])
    return 0


def cmd_bench_realism(a: argparse.Namespace) -> int:
    import dataclasses

    from oracle_radar.bench.realism import (
        format_by_kind,
        format_table,
        realism_scenarios,
        run_realism,
        summarize,
    )
    from oracle_radar.bench.splits import variant

    base = dataclasses.replace(variant(a.variant), tracker_kind=a.tracker)
    scen = realism_scenarios(seeds=range(a.seeds), duration_s=a.duration, base=base)
    scores = run_realism(scen, workers=a.workers)
    summary = summarize(scores)
    print(format_table(summary))
    print()
    print(format_by_kind(scores))
    _write_json(a.json, summary)
    return 0


def add_digest(b) -> None:
    """``oracle bench digest``."""
    s = b.add_parser(
        "digest",
        help="fingerprints (SHA-256) of the fusion center's outputs under many settings: "
        "a change that prints the same lines computed the same thing bit for bit",
    )
    s.add_argument("--duration", type=float, default=20.0, help="seconds per sequence (20)")
    s.add_argument("--workers", type=int, default=2)
    s.add_argument("--json", help="also write the digests as JSON to this file")
    s.set_defaults(func=cmd_bench_digest)


def add_zones(b) -> None:
    """``oracle bench zones``."""
    s = b.add_parser(
        "zones",
        help="zone counts and presence against the truth (3 people, radars r1-r3 "
        "self-calibrated, on the floor plan by r1's place)",
    )
    s.add_argument("--split", choices=("tune", "validate", "test"), default="test")
    s.add_argument("--workers", type=int, default=2)
    s.add_argument("--json", help="also write every zone's scores as JSON to this file")
    s.set_defaults(func=cmd_bench_zones)


def add_realism(b) -> None:
    """``oracle bench realism``."""
    s = b.add_parser("realism", help="per-radar tracker on the simulator vs the paper's 1R column")
    s.add_argument("--seeds", type=int, default=1, help="seeds per setup x trajectory x people")
    s.add_argument("--duration", type=float, default=40.0)
    s.add_argument(
        "--variant",
        choices=("classic", "real", "ghosts"),
        default="classic",
        help="the simulator's variant (oracle_radar.bench.splits.VARIANTS; default classic: the "
        "model the earlier defaults were chosen on; real: the evaluation protocol's)",
    )
    s.add_argument(
        "--tracker",
        choices=("ours", "plain", "firmware"),
        default="ours",
        help="the per-radar tracker (plain: CV Kalman, GNN, 3-of-5; firmware: TI-like tracks)",
    )
    s.add_argument("--workers", type=int, default=2)
    s.add_argument("--json", help="also write the summary as JSON to this file")
    s.set_defaults(func=cmd_bench_realism)


def add_calibration(b) -> None:
    """``oracle bench calibration``."""
    s = b.add_parser("calibration", help="the paper's Tab. 1 on the simulator (old/new/ours)")
    s.add_argument("--seeds", type=int, default=1, help="seeds per setup x trajectory x people")
    s.add_argument(
        "--first-seed", type=int, default=0, help="repetition index of the first seed (default 0)"
    )
    s.add_argument("--duration", type=float, default=40.0)
    s.add_argument("--workers", type=int, default=2)
    s.add_argument("--json", help="also write the summary as JSON to this file")
    s.set_defaults(func=cmd_bench_calibration)


def add_fusion(b) -> None:
    """``oracle bench fusion``."""
    s = b.add_parser("fusion", help="the paper's Tab. 2 / Fig. 8 and Fig. 10 on the simulator")
    s.add_argument("--seeds", type=int, default=1, help="seeds per setup x trajectory x people")
    s.add_argument("--duration", type=float, default=40.0)
    s.add_argument("--workers", type=int, default=2)
    s.add_argument("--no-sweep", action="store_true", help="skip the T_c / T_s sweep")
    s.add_argument("--sweep-only", action="store_true", help="only the T_c / T_s sweep")
    s.add_argument("--json", help="also write the results as JSON to this file")
    s.set_defaults(func=cmd_bench_fusion)


def add_accuracy(b) -> None:
    """``oracle bench accuracy``."""
    s = b.add_parser(
        "accuracy",
        help="the paper's campaign (Tab. 1, 2, Fig. 8, 10, 11) and peer baselines: a report",
    )
    s.add_argument("-o", "--output", default="oracle-report", help="report folder (oracle-report)")
    s.add_argument(
        "--split",
        choices=("tune", "validate", "test"),
        help="the held-out campaign on one split of the evaluation protocol (docs/methodology.md): "
        "four layouts, six walks, 1-3 people, the simulator's real and ghost-heavy variants, "
        "each per-radar tracker; every headline figure comes from --split test. Without it: "
        "the paper's campaign on the simulated lab",
    )
    s.add_argument(
        "--trackers",
        default="ours,plain,firmware",
        help="with --split: the per-radar trackers (ours, plain, firmware; default all)",
    )
    s.add_argument("--people", default="1,2,3", help="with --split: numbers of people")
    s.add_argument("--setups", default="1,2,3,4", help="with --split: radar layouts")
    s.add_argument("--variants", default="real,ghosts", help="with --split: simulator variants")
    s.add_argument("--walks", help="with --split: the walks (default all six)")
    s.add_argument(
        "--calibration-only",
        action="store_true",
        help="with --split: the self-calibration's placements alone, no fusion (a third of "
        "the time)",
    )
    s.add_argument("--quick", action="store_true", help="two 20 s sequences (about a minute)")
    s.add_argument("--sequences", type=int, default=55, help="sequences (default: the paper's 55)")
    s.add_argument("--duration", type=float, help="seconds per sequence (40; with --quick 20)")
    s.add_argument("--workers", type=int, default=2)
    s.add_argument(
        "--no-stonesoup", action="store_true", help="skip the Stone Soup baseline (an extra)"
    )
    s.add_argument(
        "--refine-eps",
        type=float,
        metavar="M",
        help="the simulated radars' tracker clusters again with this radius every cluster "
        "wider than one person (TrackerConfig.refine_eps_m; default 0.25; 0: off)",
    )
    _add_consistency_check(
        s,
        "fuse with the check that takes a sensor track off a central track another "
        "radar disagrees with (as oracle fuse --consistency-check; default: off; the "
        "paper's association never has it)",
    )
    s.add_argument(
        "--fusion-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a FusionConfig setting for our association's methods (repeatable; none for "
        "None), e.g. --fusion-set gate=50 --fusion-set gate_slot_s=none: a study of a "
        "setting on the whole campaign (the paper's association keeps its own)",
    )
    s.add_argument(
        "--calibration-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="with --split: a CalibrationConfig setting for the self-calibration "
        "(repeatable), e.g. --calibration-set min_pairs=2: a study of a setting",
    )
    s.set_defaults(func=cmd_bench_accuracy)


# END
