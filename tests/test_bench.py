"""Benchmarks agree with the commands a user runs on the same sequence."""

from __future__ import annotations

import json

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


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    d = tmp_path_factory.mktemp("bench")
    _oracle(
        "simulate",
        "--setup",
        "1",
        "--trajectory",
        "free",
        "--people",
        "2",
        "--duration",
        "12",
        "--seed",
        "5",
        "-o",
        str(d),
    )
    return d


def test_fusion_bench_matches_the_cli(simulated, tmp_path, monkeypatch) -> None:
    """Oracle: the same sequence through `oracle fuse` and `oracle evaluate` (CSV rounding
    to 0.1 mm is the only difference allowed)."""
    monkeypatch.setenv("ORACLE_CACHE", str(tmp_path / "cache"))
    (score,) = score_fusion(SC, combos=[("r1", "r2", "r3")], calibrate=False)
    _oracle(
        "fuse",
        str(simulated / "recording.jsonl"),
        "--poses",
        str(simulated / "poses.json"),
        "--frame",
        "r1",
        "--radars",
        "r1,r2,r3",
        "-o",
        str(tmp_path / "f.csv"),
    )
    r = json.loads(
        _oracle(
            "evaluate",
            "--truth",
            str(simulated / "truth.csv"),
            "--truth-poses",
            str(simulated / "poses.json"),
            "--tracks",
            str(tmp_path / "f.csv"),
            "--json",
        )
    )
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
