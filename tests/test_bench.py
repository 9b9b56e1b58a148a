"""Benchmarks agree with the commands a user runs on the same sequence."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import run_oracle
from oracle_radar.bench.calibration import score_calibration, summarize_calibration
from oracle_radar.bench.fusion import format_tab2, score_fusion, summarize_tab2
from oracle_radar.bench.realism import score_sequence
from oracle_radar.sim.simulate import Scenario

SC = Scenario(setup=1, trajectory="free", n_people=2, duration_s=12.0, seed=5)


def _oracle(*args):
    p = run_oracle(*args)
    assert p.returncode == 0, p.stderr
    return p.stdout


def _fuse_and_evaluate(sim, out, *fuse_args) -> dict:
    """`oracle fuse` of a simulated folder (output in r1's frame), then `oracle evaluate`."""
    _oracle(
        "fuse",
        str(sim / "recording.jsonl"),
        "--poses",
        str(sim / "poses.json"),
        "--frame",
        "r1",
        *fuse_args,
        "-o",
        str(out),
    )
    return json.loads(
        _oracle(
            "evaluate",
            "--truth",
            str(sim / "truth.csv"),
            "--truth-poses",
            str(sim / "poses.json"),
            "--tracks",
            str(out),
            "--json",
        )
    )


def _simulate(out, setup, trajectory, people, seed, duration=None) -> None:
    args = ["simulate", "--setup", str(setup), "--trajectory", trajectory]
    args += ["--people", str(people), "--seed", str(seed), "-o", str(out)]
    if duration is not None:
        args += ["--duration", str(duration)]
    _oracle(*args)


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    d = tmp_path_factory.mktemp("bench")
    _simulate(d, 1, "free", 2, 5, duration=12)
    return d


def test_fusion_bench_matches_the_cli(simulated, tmp_path, monkeypatch) -> None:
    """Oracle: the same sequence through `oracle fuse` and `oracle evaluate` (CSV rounding
    to 0.1 mm is the only difference allowed)."""
    monkeypatch.setenv("ORACLE_CACHE", str(tmp_path / "cache"))
    (score,) = score_fusion(SC, combos=[("r1", "r2", "r3")], calibrate=False)
    r = _fuse_and_evaluate(simulated, tmp_path / "f.csv", "--radars", "r1,r2,r3")
    assert score.mota == pytest.approx(r["mota"], abs=0.01)
    assert score.motp_m == pytest.approx(r["motp_m"], abs=0.002)
    table = format_tab2(summarize_tab2([score]))
    assert "| 2 | 3 | GT |" in table


def test_calibration_bench_matches_the_cli(simulated, tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("ORACLE_CACHE", str(tmp_path / "cache"))
    ours = [s for s in score_calibration(SC, variants=["ours"])]
    _oracle(
        "calibrate",
        str(simulated / "recording.jsonl"),
        "-o",
        str(tmp_path / "p.json"),
        "--reference",
        "r1",
    )
    from oracle_radar.io.poses import read_poses
    from oracle_radar.metrics.calibration import pose_errors

    err = pose_errors(read_poses(tmp_path / "p.json"), read_poses(simulated / "poses.json"))
    for s in ours:
        if s.status == "ok":
            assert s.position_m == pytest.approx(err[s.radar]["position_m"], abs=1e-4)
    summary = summarize_calibration(ours)
    assert summary[2]["ours"]["radars"] == 3


def test_realism_bench_scores_every_radar(tmp_path, monkeypatch) -> None:
    scores = score_sequence(SC)
    assert [s.radar for s in scores] == ["r1", "r2", "r3", "r4"]
    assert all(0 < s.mota <= 1 and s.objects > 0 for s in scores)


# --------------------------------------------------------------------------- bench accuracy


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    d = tmp_path_factory.mktemp("report")
    _oracle("bench", "accuracy", "--quick", "--duration", "8", "-o", str(d))
    return d


def test_accuracy_report_has_every_table_and_figure(quick_report) -> None:
    md = (quick_report / "report.md").read_text()
    for heading in (
        "## Targets",
        "## Tab. 1",
        "## Tab. 2 / Fig. 8",
        "## Tab. 2 with the paper's association",
        "## Tab. 2 with covariance intersection",
        "## Fig. 10: slot length, GT poses, paper's association",
        "## Fig. 10: slot length, GT poses",
        "## Fig. 11",
        "## Peer baselines",
    ):
        assert heading in md, heading
    for png in ("tab1", "fig8", "fig10", "fig11", "baselines"):
        data = (quick_report / f"{png}.png").read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000, png
        assert f"({png}.png)" in md
    res = json.loads((quick_report / "results.json").read_text())
    assert len(res["dataset"]) == 2
    assert {seq["duration_s"] for seq in res["dataset"]} == {8.0}  # --duration with --quick
    assert {"tab1", "tab2", "fig10", "fig11", "baselines", "runs", "machine"} <= set(res)
    methods = {r["rule"] for r in res["runs"]["fusion"]}
    assert methods == {"decorrelation", "ci", "paper", "naive", "stonesoup"}
    # a table cell is the mean of its runs
    cell = res["tab2"]["decorrelation"]["3-3-GT"]
    runs = [
        r
        for r in res["runs"]["fusion"]
        if r["n_people"] == 3
        and len(r["radars"]) == 3
        and r["poses"] == "GT"
        and r["rule"] == "decorrelation"
    ]
    assert cell["runs"] == len(runs) == 4
    assert cell["mota"] == pytest.approx(sum(100 * r["mota"] for r in runs) / 4)
    # and a slot-sweep row, IDF1 and switches too
    row = res["fig10"]["GT"]["10.0"]
    runs = [
        r
        for r in res["runs"]["sweep"]
        if r["slot_ratio"] == 10.0 and r["poses"] == "GT" and r["rule"] == "decorrelation"
    ]
    assert row["runs"] == len(runs) == 2
    assert row["idf1"] == pytest.approx(sum(100 * r["idf1"] for r in runs) / 2)
    assert row["switches"] == pytest.approx(sum(r["switches"] for r in runs) / 2)
    assert f"| {row['idf1']:.1f} | {row['switches']:.2f} | 2 |" in md


@pytest.mark.parametrize(
    ("rule", "args"),
    [("ci", ("--fusion", "ci")), ("paper", ("--association", "paper"))],
)
def test_accuracy_report_matches_oracle_evaluate(quick_report, tmp_path, rule, args) -> None:
    """Oracle: one run of the report redone with `oracle simulate`, `fuse`, `evaluate`."""
    res = json.loads((quick_report / "results.json").read_text())
    seq = res["dataset"][0]
    (run,) = [
        r
        for r in res["runs"]["fusion"]
        if r["seed"] == seq["seed"]
        and r["radars"] == ["r1", "r2", "r4"]
        and r["poses"] == "GT"
        and r["rule"] == rule
    ]
    sim = tmp_path / "sim"
    _simulate(sim, seq["setup"], seq["trajectory"], seq["people"], seq["seed"], seq["duration_s"])
    r = _fuse_and_evaluate(sim, tmp_path / "f.csv", "--radars", "r1,r2,r4", *args)
    assert run["mota"] == pytest.approx(r["mota"], abs=0.01)
    assert run["motp_m"] == pytest.approx(r["motp_m"], abs=0.002)
    assert run["idf1"] == pytest.approx(r["idf1"], abs=0.01)


def test_accuracy_refuses_a_duration_that_is_not_positive(tmp_path) -> None:
    p = run_oracle("bench", "accuracy", "--quick", "--duration", "0", "-o", str(tmp_path))
    assert p.returncode == 2 and "--duration must be > 0 s" in p.stderr
    assert not (tmp_path / "report.md").exists()


def test_speed_quick_writes_a_consistent_report(tmp_path) -> None:
    """The report's lab run is the lab (its size, a plausible MOTA) and its fused output is
    what `oracle fuse` gives on the same sequence; the peer ran on 10 s of it."""
    from oracle_radar.bench.speed import lab_scenario
    from oracle_radar.sim.cache import cache_dir, cached_simulate

    out = tmp_path / "speed"
    _oracle("bench", "speed", "--quick", "--repeats", "1", "-o", str(out))
    res = json.loads((out / "speed.json").read_text())
    (lab,) = res["fusion"]
    assert (lab["radars"], lab["people"], lab["duration_s"]) == (4, 3, 40.0)
    assert 0 < lab["slot_p50_ms"] <= lab["slot_p99_ms"]
    assert 0.5 < lab["mota"] <= 1.0
    ss = res["stonesoup"]
    assert ss["data_s"] == 10.0 and ss["track_sets"] < lab["track_sets"]
    assert res["tracker"]["frames_per_s"] > 0 and res["calibration_s"] > 0
    whole = res["commands"]  # whole processes on 20 and 40 s of the lab
    assert (whole["short_s"], whole["long_s"]) == (20.0, 40.0) and whole["track_sets"] > 500
    assert 0 < whole["bare_decode_s"] and 0 < whole["reader_s"] < whole["fuse_short_s"]
    assert whole["per_short_s"] + whole["startup_s"] == pytest.approx(whole["fuse_short_s"])
    assert "## Whole commands" in (out / "speed.md").read_text()
    assert (out / "speed.png").read_bytes()[:4] == b"\x89PNG"
    assert "x real time" in (out / "speed.md").read_text()
    # the timed run's output is what `oracle fuse` gives on the same sequence (the lab,
    # which the bench left in its cache)
    cached = sorted((cache_dir() / "sim").glob("*.pkl"))
    seq = cached_simulate(lab_scenario())
    assert sorted((cache_dir() / "sim").glob("*.pkl")) == cached  # a hit, not a rerun
    sim = tmp_path / "lab"
    seq.write(sim)
    r = _fuse_and_evaluate(sim, tmp_path / "f.csv", "--slot", repr(1 / 15))
    assert lab["mota"] == pytest.approx(r["mota"], abs=0.01)


def test_the_paper_dataset_has_55_sequences_over_every_cell() -> None:
    from collections import Counter

    from oracle_radar.bench.accuracy import paper_dataset
    from oracle_radar.bench.calibration import calibration_scenarios

    ds = paper_dataset()
    assert len(ds) == 55 and len({s.seed for s in ds}) == 55
    cells = Counter((s.setup, s.trajectory, s.n_people) for s in ds)
    assert len(cells) == 36 and sum(v == 2 for v in cells.values()) == 19
    assert all(cells[(s, k, 3)] == 2 for s in (1, 2) for k in {c[1] for c in cells})
    assert {s.duration_s for s in ds} == {40.0}
    # its first 36 are the sequences of `oracle bench calibration` / `fusion`
    assert {s.seed for s in ds[:36]} == {s.seed for s in calibration_scenarios()}


def test_tune_fusion_never_chooses_on_the_test_split() -> None:
    from oracle_radar.bench.tuning import tune_fusion

    with pytest.raises(ValueError, match="test split chooses nothing"):
        tune_fusion(split="test")
    from oracle_radar.bench.tuning import false_positive_kinds

    with pytest.raises(ValueError, match="test split chooses nothing"):
        false_positive_kinds("test")


def test_tune_fusion_rejects_a_slot_ratio_that_is_not_positive() -> None:
    from oracle_radar.bench.tuning import tune_fusion

    with pytest.raises(ValueError, match="slot_ratio"):
        tune_fusion(slot_ratio=0.0)


def test_tuning_sequences_never_share_a_seed_with_the_benchmark() -> None:
    """Every tuning sequence, for any number of people and seed repetition the CLI can ask
    for, is disjoint from the benchmark's 55 (and from each other); the default set is
    unchanged (3 people, seeds 5000+)."""
    from oracle_radar.bench.accuracy import paper_dataset
    from oracle_radar.bench.baselines import tuning_dataset

    bench = {s.seed for s in paper_dataset()}
    tune = [s for rep in range(5) for n in (1, 2, 3, 4) for s in tuning_dataset(n, rep=rep)]
    assert len({s.seed for s in tune}) == len(tune) == 240
    assert not bench & {s.seed for s in tune}
    assert [s.seed for s in tuning_dataset(3)] == [
        5000 + 100 * st + 30 + k for st in (1, 2) for k in range(6)
    ]


@pytest.mark.parametrize("kw", [{"people": ()}, {"people": (0,)}, {"seeds": 0}])
def test_tune_fusion_rejects_an_empty_tuning_set(kw) -> None:
    from oracle_radar.bench.tuning import tune_fusion

    with pytest.raises(ValueError, match="people"):
        tune_fusion(**kw)


@pytest.mark.parametrize(
    ("kw", "what"), [({"radars": 4}, "radars"), ({"only": ("no such",)}, "no variant")]
)
def test_tune_fusion_rejects_radars_or_variants_it_has_not(kw, what) -> None:
    from oracle_radar.bench.tuning import tune_fusion

    with pytest.raises(ValueError, match=what):
        tune_fusion(**kw)


def test_tune_fusion_on_pairs_fuses_each_pair_of_r1_to_r3() -> None:
    """With two radars a sequence gives one row per pair and variant asked for; the pairs'
    runs differ from the three radars' run, and a pair's default run is the fusion of that
    pair's messages alone."""
    from oracle_radar.bench.baselines import tuning_inputs
    from oracle_radar.bench.tuning import _tune_fusion_one
    from oracle_radar.fusion import FusionConfig, fuse_messages, slots_to_table
    from oracle_radar.metrics.evaluate import evaluate_in_world

    names = ("GNN (the default)", "GNN, covariance intersection")
    pairs = _tune_fusion_one(SC, radars=2, names=names)
    three = _tune_fusion_one(SC, radars=3, names=names)
    assert [r[0] for r in pairs] == list(names) * 3 and len(three) == 2
    sim, poses, msgs, T = tuning_inputs(SC)
    sub = {r: poses[r] for r in ("r1", "r3")}
    slots, _ = fuse_messages([m for m in msgs if m.radar in sub], sub, FusionConfig(slot_s=T))
    r = evaluate_in_world(sim.truth, sim.poses.poses["r1"], slots_to_table(slots))
    assert pairs[2][1] == r.mota  # the pairs come in order: (r1, r2), (r1, r3), (r2, r3)
    assert {p[1] for p in pairs[::2]} != {three[0][1]}


def test_fusion_settings_replace_our_methods_defaults_not_the_papers() -> None:
    """``oracle bench accuracy --consistency-check`` reaches our association's methods
    through ``method_config``; the paper's association keeps its own settings."""
    from oracle_radar.bench.fusion import METHODS, method_config
    from oracle_radar.fusion.config import CONSISTENCY_GATE, FusionConfig

    assert FusionConfig().consistency_gate is None  # off by default
    on = {"consistency_gate": CONSISTENCY_GATE}
    for m in ("decorrelation", "ci"):
        assert method_config(m, 0.1).consistency_gate == FusionConfig().consistency_gate
        assert method_config(m, 0.1, on).consistency_gate == CONSISTENCY_GATE
        assert method_config(m, 0.1, on).rule == m and method_config(m, 0.1, on).slot_s == 0.1
    assert method_config("paper", 0.1, {"slot_s": 9.0}) == FusionConfig.paper(slot_s=0.1)
    assert set(METHODS) == {"decorrelation", "ci", "paper"}


# --------------------------------------------------------------------------- the protocol


def test_the_three_splits_are_disjoint_from_each_other_and_the_old_sets() -> None:
    """No seed in two splits, nor in the paper campaign's or the old tuning sequences';
    every split holds the same cells (4 layouts x 6 walks x 1-3 people real, 3 people
    ghost-heavy)."""
    from oracle_radar.bench.accuracy import paper_dataset
    from oracle_radar.bench.baselines import tuning_dataset
    from oracle_radar.bench.splits import SPLITS, split_scenarios

    old = {s.seed for s in paper_dataset()}
    old |= {s.seed for rep in range(2) for n in (1, 2, 3) for s in tuning_dataset(n, rep=rep)}
    seeds = {}
    for split in SPLITS:
        sc = split_scenarios(split)
        seeds[split] = {s.seed for s in sc}
        assert len(sc) == len(seeds[split]) == 4 * 6 * 3 + 4 * 6
        cells = {(s.setup, s.trajectory, s.n_people, s.multipath.episode_rate_hz) for s in sc}
        assert len(cells) == len(sc)
        assert not seeds[split] & old
    assert not seeds["tune"] & seeds["validate"]
    assert not seeds["tune"] & seeds["test"]
    assert not seeds["validate"] & seeds["test"]
    # one sequence per tracker, the same otherwise
    both = split_scenarios("test", trackers=("ours", "plain"), people=(1,), setups=(2,))
    assert [s.tracker_kind for s in both[:2]] == ["ours", "plain"]
    assert both[0].seed == both[1].seed


def test_the_test_split_s_generator_settings_are_written_out_not_defaults() -> None:
    """Every field of the radar, multipath and timing models is given explicitly, so that
    changing a default in the code does not change the frozen split."""
    import dataclasses

    from oracle_radar.bench.splits import VARIANTS, split_scenarios, variant_of
    from oracle_radar.sim.multipath import MultipathModel
    from oracle_radar.sim.radar import RadarModel
    from oracle_radar.sim.timing import TimingModel

    for radar, multipath, timing in VARIANTS.values():
        assert set(radar) == {f.name for f in dataclasses.fields(RadarModel)}
        assert set(timing) == {f.name for f in dataclasses.fields(TimingModel)}
        if multipath is not None:
            assert set(multipath) == {f.name for f in dataclasses.fields(MultipathModel)}
    # the classic variant is the simulator's defaults (today's model)
    assert variant_of(Scenario()) == "classic"
    names = {variant_of(s) for s in split_scenarios("test")}
    assert names == {"real", "ghosts"}


def test_a_placement_is_gross_or_honest_by_its_errors_and_stated_stds() -> None:
    from oracle_radar.bench.protocol import Placement

    head = (1, "free", 3, 0, "real", "ours", ("r1", "r2"), "r2")
    good = Placement(*head, True, "", 0.05, 1.0, 0.02, 0.5)
    assert not good.gross and good.honest  # 0.05 <= 3 * 0.02, 1.0 <= 3 * 0.5
    over = Placement(*head, True, "", 0.07, 1.0, 0.02, 0.5)
    assert not over.gross and not over.honest  # within 0.5 m, but beyond its own 3 stds
    gross = Placement(*head, True, "", 0.2, 6.0, 1.0, 3.0)
    assert gross.gross and gross.honest  # off, and saying so
    refused = Placement(*head, False, "no pair")
    assert not refused.gross and not refused.honest


def test_split_campaign_records_agree_with_the_cli(tmp_path, monkeypatch) -> None:
    """One short sequence of the tune split: its fusion score of r1-r3 with the true poses
    is what `oracle fuse` + `oracle evaluate` give; every subset placement is accounted
    for; the summary counts runs and wins as the records say."""
    import dataclasses

    from oracle_radar.bench.protocol import calibration_table, fusion_table, score_sequence
    from oracle_radar.bench.splits import split_scenarios
    from oracle_radar.sim.cache import cached_simulate

    monkeypatch.setenv("ORACLE_CACHE", str(tmp_path / "cache"))
    sc = dataclasses.replace(split_scenarios("tune", people=(2,), setups=(1,))[3], duration_s=8)
    recs = score_sequence(sc)
    places = [r for k, r in recs if k == "placement"]
    fusion = [r for k, r in recs if k == "fusion"]
    # subsets with r1: 1 of 4 radars (3 placements), 3 of 3 (2 each), 3 of 2 (1 each)
    assert len(places) == 3 + 3 * 2 + 3 * 1
    assert all(p.placed or p.reason for p in places)
    assert {len(s.radars) for s in fusion} == {1, 2, 3, 4}
    sim = cached_simulate(sc)
    sim.write(tmp_path / "seq")
    gt = next(s for s in fusion if s.radars == ("r1", "r2", "r3") and s.poses == "GT")
    r = _fuse_and_evaluate(tmp_path / "seq", tmp_path / "f.csv", "--radars", "r1,r2,r3")
    assert gt.mota == pytest.approx(r["mota"], abs=0.01)
    rows = fusion_table(fusion)
    row = next(r for r in rows if (r["method"], r["poses"], r["radars"]) == ("ours", "GT", 3))
    sel = [s for s in fusion if s.rule == "ours" and s.poses == "GT" and len(s.radars) == 3]
    assert row["runs"] == len(sel) == 3
    own = {s.radars[0]: s.mota for s in fusion if s.rule == "single"}
    assert row["beats_best_single"] == sum(s.mota > max(own[x] for x in s.radars) for s in sel)
    cal = calibration_table(places)[-1]
    assert cal["placements"] == len(places) and cal["placed"] + cal["refused"] == len(places)
    # every combination has a self-calibrated run, of the radars the full calibration placed
    full = {p.radar for p in places if len(p.radars) == 4 and p.placed} | {"r1"}
    sf = [s for s in fusion if s.poses == "SF"]
    assert len(sf) == 7 and all(s.placed == len(full & set(s.radars)) for s in sf)
    assert [r for _, r in score_sequence(sc, calibration_only=True)] == places
    # a study's calibration settings reach every placement's calibration
    strict = score_sequence(sc, calibration_only=True, calibration={"min_pairs": 99})
    assert not any(r.placed for _, r in strict)
    assert all("trajectory pair" in r.reason for _, r in strict)


def test_zone_scores_count_the_people_in_each_zone_on_a_short_walk() -> None:
    from dataclasses import replace

    from oracle_radar.bench.splits import variant
    from oracle_radar.bench.zones import _held, format_zones, score_zones, zones_for
    from oracle_radar.sim.scenario import L_ROOM, Room

    z = zones_for(Room())
    assert set(z) == {"desk", "door", "corridor"} and z["door"].max(axis=0).tolist() == [7, 4]
    assert L_ROOM.polygon().shape[0] == 6 and zones_for(L_ROOM)["door"].max(axis=0)[1] == 1.0
    held = _held(np.array([1, 0, 0, 0, 1, 0]), np.arange(6) * 0.5, hold_s=1.0)
    assert held.tolist() == [True, True, True, False, True, True]  # off 1 s after the last
    sc = replace(variant("real"), setup=1, trajectory="circular", n_people=2, duration_s=12.0,
                 seed=777)  # fmt: skip
    scores = score_zones(sc)
    assert {s.zone for s in scores} == set(z)
    n = sum(s.slots for s in scores)
    assert n > 3 * 100 and sum(s.exact for s in scores) > 0.6 * n
    assert "| all |" in format_zones(scores)


def test_false_positives_by_what_fed_them_and_when() -> None:
    """The study's fusion center that keeps each slot's feeds fuses exactly as the default
    one; each false-positive track-frame says how many of the three radars fed it, and the
    context rows count them from those frames (every frame once per aspect)."""
    from oracle_radar.bench.baselines import tuning_inputs
    from oracle_radar.bench.tuning import (
        PHASES,
        _FeedsKept,
        _fp_kinds_one,
        false_positive_context,
        kinds_table,
    )
    from oracle_radar.fusion import FusionConfig, fuse_messages

    _, poses, msgs, T = tuning_inputs(SC)
    plain, _ = fuse_messages(msgs, poses, FusionConfig(slot_s=T))
    kept, center = fuse_messages(msgs, poses, FusionConfig(slot_s=T), center_type=_FeedsKept)
    assert [s.t for s in kept] == [s.t for s in plain]
    for a, b in zip(kept, plain, strict=True):
        assert np.array_equal(a.ids, b.ids) and np.array_equal(a.states, b.states)
        assert set(center.feeds[a.t]) == set(a.ids.tolist())
    frames = _fp_kinds_one(SC)
    assert all(0 <= f[3] <= 3 and f[5] in PHASES for f in frames)
    assert all(f[4] is None or f[0].startswith("duplicate") for f in frames)
    made = [
        (0, True, PHASES[0]), (1, True, PHASES[1]), (1, None, PHASES[1]), (3, False, PHASES[3])
    ]  # fmt: skip
    rows = false_positive_context([("k", True, True, n, s, p) for n, s, p in made])
    got = {(r["aspect"], r["value"]): r["track_frames"] for r in rows}
    assert got[("radars that fed it in its slot", "1")] == 2
    assert got[("radars that fed it in its slot", "2+")] == 1
    assert got[("...a duplicate, one of them also feeding the person's matched track", "1")] == 1
    assert got[("place in its track's life", PHASES[1])] == 2
    assert sum(v for (a, _), v in got.items() if a == "place in its track's life") == 4
    assert sum(r["track_frames"] for r in kinds_table(frames, 1)) == len(frames)


def test_misses_by_what_the_slot_held_near_the_person() -> None:
    """The misses study's fusion center fuses exactly as the default one, and the tracks
    it records as reported (fate "") are exactly those the slot reports; each cause of
    :func:`miss_cause` on a slot built for it."""
    import dataclasses

    from oracle_radar.bench.baselines import tuning_inputs
    from oracle_radar.bench.misses import CAUSES, _misses_one, _Recorded, miss_cause
    from oracle_radar.bench.splits import split_scenarios
    from oracle_radar.fusion import FusionConfig, fuse_messages

    # three people walking side by side (tune's parallel walk, its first 15 s): every
    # report filter holds some track back in it
    sc = split_scenarios("tune", trackers=("ours",), people=(3,), variants=("real",))[1]
    sc = dataclasses.replace(sc, duration_s=15.0)
    _, poses, msgs, T = tuning_inputs(sc)
    plain, _ = fuse_messages(msgs, poses, FusionConfig(slot_s=T))
    kept, center = fuse_messages(msgs, poses, FusionConfig(slot_s=T), center_type=_Recorded)
    assert [s.t for s in kept] == [s.t for s in plain]
    held: set[str] = set()
    for a, b in zip(kept, plain, strict=True):
        assert np.array_equal(a.ids, b.ids) and np.array_equal(a.states, b.states)
        _, _, fate = center.slots[a.t]
        ids = center.ids[a.t]
        assert set(ids[[f == "" for f in fate]].tolist()) == set(center.reported_ids[a.t].tolist())
        held.update(fate)
    assert held == {"", "Unfed", "Newcomers", "MirrorImages", "PairBounces", "SharedArea"}
    causes = _misses_one(sc)
    assert all(0 <= k < len(CAUSES) for k in causes)

    p = np.array([0.0, 0.0])
    far = np.array([[3.0, 3.0]])
    none = np.zeros((0, 2))
    assert miss_cause(p, none, none, [], np.zeros(0, bool)) == 0
    assert miss_cause(p, far, far, [""], np.array([False])) == 0
    near = np.array([[0.2, 0.0]])
    assert miss_cause(p, near, none, [], np.zeros(0, bool)) == 7  # nothing central near it
    # a reported track near the person, matched to someone else
    assert miss_cause(p, near, near, [""], np.array([True])) == 1
    for name, k in (("Unfed", 2), ("Newcomers", 3), ("MirrorImages", 4), ("SharedArea", 5)):
        assert miss_cause(p, near, near, [name], np.array([False])) == k
        assert miss_cause(p, none, near, [name], np.array([False])) == k  # coasting
    assert miss_cause(p, near, near, ["Unconfirmed"], np.array([False])) == 6
    # the nearer of two held back names the cause; a taken reported one comes first
    two = np.array([[0.4, 0.0], [0.1, 0.0]])
    assert miss_cause(p, near, two, ["Unfed", "MirrorImages"], np.zeros(2, bool)) == 4
    assert miss_cause(p, near, two, ["", "MirrorImages"], np.array([True, False])) == 1
