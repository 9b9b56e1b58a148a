"""The tables of README.md and docs/results.md, rendered from the results files that the
benchmarks write (docs/heldout, docs/accuracy, docs/speed), so that a page cannot drift
from the run it cites.

A page marks each generated block with ``<!-- generated:NAME -->`` ...
``<!-- /generated:NAME -->``; :func:`updated` renders every block of a page anew from the
files (``python tools/update_docs.py`` writes the pages, ``tests/test_docs.py`` checks them).
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path

_BLOCK = re.compile(r"<!-- generated:([\w-]+) -->\n.*?<!-- /generated:\1 -->", re.S)


def _load(root: Path, rel: str) -> dict:
    path = root / rel
    try:
        return _nan(json.loads(path.read_text(encoding="utf-8")))
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: the results file a generated block reads") from None


def _nan(obj):
    """The results files write NaN as null: NaN again, for the formatters."""
    if isinstance(obj, dict):
        return {k: _nan(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_nan(v) for v in obj]
    return float("nan") if obj is None else obj


def _keyed(summary: dict, *types: type) -> dict:
    """A summary whose tuple keys JSON joined with "-" (``"3-2-SF"``), keyed by tuples
    again (the formatters' keys), each part converted by ``types``."""
    out = {}
    for key, value in summary.items():
        parts = key.split("-", len(types) - 1)
        out[tuple(t(p) for t, p in zip(types, parts, strict=True))] = value
    return out


# --------------------------------------------------------------------------- test split


def _heldout(root: Path) -> dict:
    return _load(root, "docs/heldout/results.json")


def heldout_targets(root: Path) -> str:
    return "\n".join(f"- {t}" for t in _heldout(root)["targets"])


def heldout_fusion(root: Path) -> str:
    from oracle_radar.bench.protocol import format_fusion_table

    return format_fusion_table(_heldout(root)["fusion_table"], (3,))


def heldout_calibration(root: Path) -> str:
    from oracle_radar.bench.protocol import format_calibration_table

    return format_calibration_table(_heldout(root)["calibration_table"])


def _cell(rows: list[dict], **where) -> dict:
    """The row of a results table with these values; a missing one is an error naming it."""
    for r in rows:
        if all(r[k] == v for k, v in where.items()):
            return r
    raise KeyError(f"docs/heldout/results.json: no row {where}")


#: The README's names of the per-radar trackers, in its order.
TRACKERS = {"ours": "ours", "firmware": "TI-firmware-like", "plain": "plain"}


def readme_headline(root: Path) -> str:
    """One row per per-radar tracker: 3 people, 3 radars, ``real``; MOTA with both poses,
    MOTP, IDF1 and false positives self-calibrated, and the best single radar."""
    rows = _heldout(root)["fusion_table"]
    lines = [
        "| per-radar tracker | MOTA SF | MOTA GT | MOTP SF | IDF1 SF | false positives SF "
        "| each radar alone (MOTA) | target |",
        "|---|---|---|---|---|---|---|---|",
    ]
    target = "95 % / 0.15 m / 85 %"
    for tracker, name in TRACKERS.items():
        common = {"variant": "real", "tracker": tracker, "people": 3}
        sf = _cell(rows, **common, method="ours", poses="SF", radars=3)
        gt = _cell(rows, **common, method="ours", poses="GT", radars=3)
        one = _cell(rows, **common, method="single", radars=1)
        lines.append(
            f"| {name} | {sf['mota']:.1f} % | {gt['mota']:.1f} % | {sf['motp_m']:.3f} m "
            f"| {sf['idf1']:.1f} % | {sf['fp_pct']:.1f} % | {one['mota']:.1f} % | {target} |"
        )
        target = ""
    return "\n".join(lines)


def readme_figures(root: Path) -> str:
    """The README's bullets of figures beside the headline table: fewer people, more
    radars, the ghost-heavy variant, identity switches and the self-calibration."""
    d = _heldout(root)
    rows, cal = d["fusion_table"], d["calibration_table"]

    def cell(**kw) -> dict:
        base = {"variant": "real", "tracker": "ours", "method": "ours", "poses": "SF"}
        return _cell(rows, **{**base, "people": 3, "radars": 3, **kw})

    every = _cell(cal, variant="all", tracker="all")
    ghosts = [r for r in cal if r["variant"] == "ghosts"]
    ghost_gross = sum(r["gross"] for r in ghosts)
    ghost_share = sum(r["placements"] for r in ghosts) / max(every["placements"], 1)
    return "\n".join(
        [
            f"- With fewer people it does well: 1 person {cell(people=1)['mota']:.1f} %, 2 "
            f"people {cell(people=2)['mota']:.1f} % (ours, SF, 3 radars); 4 radars with 3 "
            f"people {cell(radars=4)['mota']:.1f} % (SF) / "
            f"{cell(radars=4, poses='GT')['mota']:.1f} % (GT). With the ghost-heavy variant "
            f"(three times the wall ghosts) 3 people fall to "
            f"{cell(variant='ghosts')['mota']:.1f} %.",
            f"- Identities: {cell()['switches']:.0f} switches per 40 s run with 3 people "
            f"(ours, SF), IDF1 {cell()['idf1']:.1f} %, where people pass close.",
            f"- **Self-calibration**: {every['placed']} of {every['placements']} placements "
            f"made (the other {every['refused']} refused, each with its reason), median error "
            f"{every['median_m']:.3f} m / {every['median_deg']:.2f} deg; {every['gross']} "
            f"placements off by more than 0.5 m or 5 deg (worst {every['worst_m']:.1f} m / "
            f"{every['worst_deg']:.0f} deg; {ghost_gross} of them in the ghost-heavy cells, "
            f"which hold {100 * ghost_share:.0f} % of the placements); the true error within 3 "
            f"of the placement's stated std in {every['honest_pct']:.1f} %.",
        ]
    )


# --------------------------------------------------------------------------- the paper's campaign


def _campaign(root: Path) -> dict:
    return _load(root, "docs/accuracy/results.json")


def campaign_targets(root: Path) -> str:
    return "\n".join(f"- {t}" for t in _campaign(root)["targets"])


def readme_campaign(root: Path) -> str:
    """The README's sentence on the paper's campaign (3 people, 3 radars, self-calibrated)."""
    cell = _campaign(root)["tab2"]["decorrelation"]["3-3-SF"]
    return (
        "On the paper's own campaign (the classic simulator, `oracle bench accuracy -o "
        "docs/accuracy`, 55 sequences, [docs/accuracy/report.md](docs/accuracy/report.md)) "
        f"MOTA is {cell['mota']:.1f} % with 3 people and 3 radars self-calibrated; the "
        "defaults were tuned on those cells, so that figure flatters."
    )


def campaign_tab1(root: Path) -> str:
    from oracle_radar.bench.calibration import format_calibration

    return format_calibration({int(n): v for n, v in _campaign(root)["tab1"].items()})


def campaign_tab2(root: Path) -> str:
    from oracle_radar.bench.fusion import format_tab2

    tab2 = _campaign(root)["tab2"]["decorrelation"]
    return format_tab2(_keyed(tab2, int, int, str))


def campaign_fig10(root: Path) -> str:
    from oracle_radar.bench.fusion import format_sweep

    parts = []
    for label, sweep in _campaign(root)["fig10"].items():
        parts += [f"{label} poses:", "", format_sweep({float(k): v for k, v in sweep.items()})]
        parts.append("")
    return "\n".join(parts[:-1])


def campaign_baselines(root: Path) -> str:
    from oracle_radar.bench.report import format_baselines

    return format_baselines(_keyed(_campaign(root)["baselines"], int, str))


# --------------------------------------------------------------------------- speed


def _speed(root: Path) -> dict:
    return _load(root, "docs/speed/speed.json")


def speed_fusion(root: Path) -> str:
    from oracle_radar.bench.speed import FusionSpeed, format_fusion_speed

    return format_fusion_speed([FusionSpeed(**r) for r in _speed(root)["fusion"]])


def speed_parts(root: Path) -> str:
    d = _speed(root)
    trk = d["tracker"]
    lines = [
        f"- per-radar tracker (DBSCAN + Kalman + m/n), radar r1 of the lab: {trk['frames']} "
        f"frames, {trk['points']} points in {trk['total_s']:.3f} s: "
        f"{trk['frames_per_s']:.0f} frames/s",
        f"- calibration of 4 radars from 40 s of 3-person tracks: {d['calibration_s']:.3f} s "
        "(target <= 0.2 s)",
    ]
    if d.get("stonesoup"):  # the same fusion work in Stone Soup, as the speed report has it
        from oracle_radar.bench.speed import PeerSpeed, format_peer

        lines += ["", format_peer(PeerSpeed(**d["stonesoup"]))]
    return "\n".join(lines)


def speed_commands(root: Path) -> str:
    from oracle_radar.bench.command import CommandSpeed, format_command_speed

    c = dict(_speed(root)["commands"])
    c.pop("per_short_s", None), c.pop("startup_s", None)  # derived: CommandSpeed's own
    return format_command_speed(CommandSpeed(**c))


#: Every generated block, by the name a page gives it.
BLOCKS: dict[str, Callable[[Path], str]] = {
    "readme-headline": readme_headline,
    "readme-figures": readme_figures,
    "heldout-targets": heldout_targets,
    "heldout-fusion": heldout_fusion,
    "heldout-calibration": heldout_calibration,
    "readme-campaign": readme_campaign,
    "campaign-targets": campaign_targets,
    "campaign-tab1": campaign_tab1,
    "campaign-tab2": campaign_tab2,
    "campaign-fig10": campaign_fig10,
    "campaign-baselines": campaign_baselines,
    "speed-fusion": speed_fusion,
    "speed-parts": speed_parts,
    "speed-commands": speed_commands,
}


def updated(text: str, root: Path) -> str:
    """``text`` with every generated block rendered anew from the results files under
    ``root`` (the repository); an unknown block name is an error naming it."""

    def render(m: re.Match) -> str:
        name = m.group(1)
        if name not in BLOCKS:
            raise KeyError(f"unknown generated block {name!r} (known: {', '.join(BLOCKS)})")
        return f"<!-- generated:{name} -->\n{BLOCKS[name](root)}\n<!-- /generated:{name} -->"

    return _BLOCK.sub(render, text)
