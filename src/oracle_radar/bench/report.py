"""The report folder of `oracle bench accuracy`: Markdown, PNG figures and one JSON file.

``report.md`` holds every table beside the paper's numbers, with the command and the machine;
``results.json`` holds the data of every table and figure and every individual run, so each
number can be traced to one sequence and re-run with `oracle simulate` / `fuse` / `evaluate`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
from pathlib import Path

import numpy as np

from oracle_radar.bench.accuracy import (
    FIG11_COMBOS,
    AccuracyResults,
    summarize_baselines,
    summarize_fig11,
)
from oracle_radar.bench.calibration import format_calibration, summarize_calibration
from oracle_radar.bench.fusion import (
    PAPER_TAB2,
    best_single_check,
    error_mix,
    format_sweep,
    format_tab2,
    summarize_sweep,
    summarize_tab2,
)

METHOD_NAMES = {
    "decorrelation": "ours: GNN association, information decorrelation",
    "ci": "ours: GNN association, covariance intersection",
    "paper": "ORACLE as published: the paper's association, decorrelation",
    "naive": "naive nearest-neighbour merge",
    "stonesoup": "Stone Soup GNN, tracks as detections",
    "best single radar": "best single radar of the combination",
}


def machine() -> dict[str, str | int]:
    import numpy
    import scipy

    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count() or 0,
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
    }


def _clean(obj):
    """JSON-safe: tuples of keys joined, NaN as null."""
    if isinstance(obj, dict):
        return {
            ("-".join(map(str, k)) if isinstance(k, tuple) else str(k)): _clean(v)
            for k, v in obj.items()
        }
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, np.floating | np.integer):
        return _clean(obj.item())
    return obj


def format_baselines(summary: dict) -> str:
    lines = [
        "| people | poses | method | MOTA % (mean) | MOTA % (median) | MOTP m | IDF1 % "
        "| beats best single radar | runs |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for (n, label), row in summary.items():
        for m, s in row.items():
            beats = "-" if m == "best single radar" else f"{s['beats_best_single']}/{s['runs']}"
            motp = "-" if not np.isfinite(s["motp"]) else f"{s['motp']:.3f}"
            idf1 = "-" if not np.isfinite(s["idf1"]) else f"{s['idf1']:.1f}"
            lines.append(
                f"| {n} | {label} | {METHOD_NAMES.get(m, m)} | {s['mota']:.1f} | "
                f"{s['mota_median']:.1f} | {motp} | {idf1} | {beats} | {s['runs']} |"
            )
    return "\n".join(lines)


def format_fig11(summary: dict) -> str:
    names = list(FIG11_COMBOS)
    lines = [
        "| trajectory | "
        + " | ".join(f"{n}: MOTA % / MOTP m (median)" for n in names)
        + " | runs |",
        "|---|" + "---|" * len(names) + "---|",
    ]
    for kind, row in summary.items():
        cells = []
        for n in names:
            s = row.get(n)
            cells.append("-" if s is None else f"{s['mota_median']:.1f} / {s['motp_median']:.3f}")
        runs = max((s["runs"] for s in row.values()), default=0)
        lines.append(f"| {kind} | " + " | ".join(cells) + f" | {runs} |")
    return "\n".join(lines)


# --------------------------------------------------------------------------- figures


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_tab1(res: AccuracyResults, path: Path) -> None:
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    variants = ["old", "new", "ours"]
    people = sorted({s.n_people for s in res.calibration})
    for ax, key, unit in (
        (axes[0], "position_m", "position error (m)"),
        (axes[1], "orientation_deg", "orientation error (deg)"),
    ):
        data, pos, labels = [], [], []
        for i, n in enumerate(people):
            for j, v in enumerate(variants):
                x = [
                    getattr(s, key)
                    for s in res.calibration
                    if s.n_people == n and s.variant == v and s.status == "ok"
                ]
                data.append(x if x else [np.nan])
                pos.append(i * 4 + j)
                labels.append(f"{n}p {v}")
        ax.boxplot(data, positions=pos, widths=0.7, showfliers=True)
        ax.set_xticks(pos, labels, rotation=60, fontsize=7)
        ax.set_yscale("log")
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
    fig.suptitle("Tab. 1: self-calibration error (radars r2-r4 against r1)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_fig8(tab2: dict, path: Path) -> None:
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    people = sorted({n for n, _, _ in tab2})
    for n in people:
        for label, ls in (("GT", "-"), ("SF", "--")):
            ks = sorted(k for m, k, lab in tab2 if m == n and (lab == label or k == 1))
            if not ks:
                continue
            rows = [tab2.get((n, k, label), tab2.get((n, k, "GT"))) for k in ks]
            axes[0].plot(ks, [r["mota"] for r in rows], ls, marker="o", label=f"{n}p {label}")
            axes[1].plot(ks, [r["motp"] for r in rows], ls, marker="o", label=f"{n}p {label}")
        pk = [k for k in (1, 2, 3) if (n, k) in PAPER_TAB2]
        axes[0].plot(pk, [PAPER_TAB2[(n, k)][0] for k in pk], ":", marker="x", color="grey")
        axes[1].plot(pk, [PAPER_TAB2[(n, k)][1] for k in pk], ":", marker="x", color="grey")
    axes[0].set_ylabel("MOTA %")
    axes[1].set_ylabel("MOTP m")
    for ax in axes:
        ax.set_xlabel("fused radars")
        ax.set_xticks([1, 2, 3, 4])
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=2)
    fig.suptitle("Fig. 8 / Tab. 2: accuracy vs radars (grey x: the paper, SF)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_fig10(sweeps: dict, path: Path) -> None:
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for label, sw in sweeps.items():
        r = sorted(sw)
        axes[0].plot(r, [sw[x]["mota"] for x in r], marker="o", label=label)
        axes[1].plot(r, [sw[x]["motp"] for x in r], marker="o", label=label)
    for ax, lab in ((axes[0], "MOTA %"), (axes[1], "MOTP m")):
        ax.set_xscale("log")
        ax.set_xlabel("T_c / T_s")
        ax.set_ylabel(lab)
        ax.axvspan(0.5, 10, color="green", alpha=0.06)
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle("Fig. 10: slot length (r1, r2, r3); shaded: the target range [0.5, 10]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_fig11(fig11: dict, path: Path) -> None:
    plt = _plt()
    kinds = list(fig11)
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    names = list(FIG11_COMBOS)
    for row, (key, lab) in enumerate((("mota_runs", "MOTA %"), ("motp_runs", "MOTP m"))):
        data, pos = [], []
        for i, k in enumerate(kinds):
            for j, n in enumerate(names):
                s = fig11[k].get(n)
                vals = [v for v in (s[key] if s else []) if v is not None and np.isfinite(v)]
                data.append(vals if vals else [np.nan])
                pos.append(i * 4 + j)
        bp = axes[row].boxplot(data, positions=pos, widths=0.7, patch_artist=True)
        colors = ["#9ecae1", "#fdae6b", "#a1d99b"]
        for b, c in zip(bp["boxes"], colors * len(kinds), strict=True):
            b.set_facecolor(c)
        axes[row].set_ylabel(lab)
        axes[row].grid(alpha=0.3)
    axes[1].set_xticks([i * 4 + 1 for i in range(len(kinds))], kinds)
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in ["#9ecae1", "#fdae6b", "#a1d99b"]]
    axes[0].legend(handles, names, fontsize=8)
    fig.suptitle("Fig. 11: setup-1, self-calibrated poses, by trajectory kind")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_baselines(base: dict, path: Path) -> None:
    plt = _plt()
    keys = list(base)
    methods = [m for m in METHOD_NAMES if any(m in base[k] for k in keys)]
    fig, ax = plt.subplots(figsize=(9, 3.6))
    w = 0.8 / max(len(methods), 1)
    for j, m in enumerate(methods):
        ax.bar(
            np.arange(len(keys)) + j * w,
            [base[k].get(m, {}).get("mota", np.nan) for k in keys],
            w,
            label=METHOD_NAMES[m],
        )
    ax.set_xticks(np.arange(len(keys)) + 0.4 - w / 2, [f"{n}p {lab}" for n, lab in keys])
    ax.set_ylabel("MOTA % (3 radars)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, axis="y")
    fig.suptitle("Peer baselines on the same sensor tracks and poses")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------- the report


def write_report(res: AccuracyResults, out_dir: str | Path, command: str) -> dict:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tab1 = summarize_calibration(res.calibration)
    tab2 = {rule: summarize_tab2(res.fusion, rule) for rule in ("decorrelation", "ci", "paper")}
    sweeps = {lab: summarize_sweep(res.sweep, lab) for lab in ("GT", "SF")}
    sweeps = {k: v for k, v in sweeps.items() if v}
    paper_sweeps = {
        f"{lab}, paper's association": summarize_sweep(res.sweep, lab, "paper")
        for lab in ("GT", "SF")
    }
    paper_sweeps = {k: v for k, v in paper_sweeps.items() if v}
    fig11 = summarize_fig11(res.fusion)
    base = summarize_baselines(res.fusion)
    checks = {}
    for lab in ("GT", "SF"):
        wins, runs = best_single_check(res.fusion, label=lab)
        checks[f"beats_best_single_3p3r_{lab}"] = [wins, runs]
        checks[f"error_mix_3p3r_{lab}"] = error_mix(res.fusion, label=lab)
    targets = _targets(tab1, tab2, sweeps, checks)

    plot_tab1(res, out / "tab1.png")
    plot_fig8(tab2["decorrelation"], out / "fig8.png")
    if sweeps:
        plot_fig10({**sweeps, **paper_sweeps}, out / "fig10.png")
    if fig11:
        plot_fig11(fig11, out / "fig11.png")
    if base:
        plot_baselines(base, out / "baselines.png")

    mach = machine()
    md = [
        "# oracle-radar accuracy report",
        "",
        f"Command: `{command}`",
        "",
        f"Machine: {mach['processor']}, {mach['cpus']} CPUs, {mach['platform']}, Python "
        f"{mach['python']}, NumPy {mach['numpy']}, SciPy {mach['scipy']}.",
        "",
        f"Dataset: {len(res.scenarios)} simulated sequences "
        f"({', '.join(sorted({f'{s.duration_s:g} s' for s in res.scenarios}))}); every run is "
        "listed in `results.json`.",
        "",
        "## Targets",
        "",
        *[f"- {t}" for t in targets],
        "",
        "## Tab. 1: self-calibration (radars r2-r4 against r1)",
        "",
        format_calibration(tab1),
        "",
        "![Tab. 1](tab1.png)",
        "",
        "## Tab. 2 / Fig. 8: fused accuracy, information decorrelation",
        "",
        'Our default association (`FusionConfig(association="gnn")`: association filters '
        "and a global-nearest-neighbour assignment every slot).",
        "",
        format_tab2(tab2["decorrelation"]),
        "",
        "![Fig. 8](fig8.png)",
        "",
        "## Tab. 2 with the paper's association (`oracle fuse --association paper`)",
        "",
        format_tab2(tab2["paper"]),
        "",
        "## Tab. 2 with covariance intersection (`--fusion ci`)",
        "",
        format_tab2(tab2["ci"]),
        "",
    ]
    for lab, sw in {**sweeps, **paper_sweeps}.items():
        poses, _, method = lab.partition(", ")
        what = f"{poses} poses" + (f", {method}" if method else "")
        md += [f"## Fig. 10: slot length, {what} (paper: > 90 % on [0.8, 5])", ""]
        md += [format_sweep(sw), ""]
    if sweeps:
        md += ["![Fig. 10](fig10.png)", ""]
    if fig11:
        md += [
            "## Fig. 11: facing vs perpendicular radars (setup-1, SF poses)",
            "",
            "The paper: perpendicular radars generally beat facing ones in MOTA and all three "
            "are always best; median MOTP within 0.20-0.25 m.",
            "",
            format_fig11(fig11),
            "",
            "![Fig. 11](fig11.png)",
            "",
        ]
    if base:
        md += [
            "## Peer baselines (all 3-radar combinations, T_c = T_s)",
            "",
            format_baselines(base),
            "",
            "![baselines](baselines.png)",
            "",
        ]
    md += [
        "## The 3-person, 3-radar error mix (% of person-frames)",
        "",
        *[
            f"- {lab}: "
            + ", ".join(f"{k} {v:.1f}" for k, v in checks[f"error_mix_3p3r_{lab}"].items())
            for lab in ("GT", "SF")
            if checks[f"error_mix_3p3r_{lab}"]
        ],
        "",
    ]
    (out / "report.md").write_text("\n".join(md))

    data = {
        "command": command,
        "machine": mach,
        "dataset": [
            {
                "setup": s.setup,
                "trajectory": s.trajectory,
                "people": s.n_people,
                "duration_s": s.duration_s,
                "seed": s.seed,
            }
            for s in res.scenarios
        ],
        "targets": targets,
        "tab1": tab1,
        "tab2": tab2,
        "fig10": sweeps,
        "fig10_paper_association": paper_sweeps,
        "fig11": fig11,
        "baselines": base,
        "checks": checks,
        "runs": {
            "calibration": [dataclasses.asdict(s) for s in res.calibration],
            "fusion": [dataclasses.asdict(s) for s in res.fusion],
            "sweep": [dataclasses.asdict(s) for s in res.sweep],
        },
    }
    (out / "results.json").write_text(json.dumps(_clean(data), separators=(",", ":")))
    return data


def _targets(tab1: dict, tab2: dict, sweeps: dict, checks: dict) -> list[str]:
    """The issues' targets, each with the measured value and MET / NOT met."""
    lines = []

    def verdict(ok: bool) -> str:
        return "met" if ok else "NOT met"

    ours = tab1.get(3, {}).get("ours")
    if ours:
        ok = (
            ours["position_median_m"] <= 0.06
            and ours["orientation_median_deg"] <= 0.5
            and ours["gross_failures"] == 0
            and ours["not_placed"] == 0
        )
        lines.append(
            f"calibration, 3 people: median {ours['position_median_m']:.3f} m / "
            f"{ours['orientation_median_deg']:.2f} deg, {ours['gross_failures']} gross failures, "
            f"{ours['not_placed']} not placed (target <= 0.06 m, <= 0.5 deg, none): "
            f"{verdict(ok)}"
        )
    sf = tab2["decorrelation"].get((3, 3, "SF"))
    if sf:
        ok = sf["mota"] >= 95 and sf["motp"] <= 0.15
        lines.append(
            f"fusion, 3 people, 3 radars, self-calibrated: MOTA {sf['mota']:.1f} %, MOTP "
            f"{sf['motp']:.3f} m (target >= 95 %, <= 0.15 m): {verdict(ok)}"
        )
        wins, runs = checks["beats_best_single_3p3r_SF"]
        lines.append(
            f"fused MOTA above the best single radar in {wins}/{runs} runs (target: all): "
            f"{verdict(runs > 0 and wins == runs)}"
        )
    for lab, sw in sweeps.items():
        best = max(s["mota"] for s in sw.values())
        inside = [r for r in sw if 0.5 <= r <= 10]
        if inside:
            worst = min(sw[r]["mota"] for r in inside)
            lines.append(
                f"slot sweep ({lab}): MOTA on [0.5, 10] within {best - worst:.1f} points of its "
                f"best {best:.1f} % (target <= 3): {verdict(best - worst <= 3)}"
            )
    return lines
