"""The benchmark scripts run and report what they promise (their numbers are not asserted: timing is
measured by running them, not by tests)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from rovlib.core import timing
from rovlib.vision import enhance

TOP = Path(__file__).resolve().parents[1]


def test_round_robin_interleaves_and_summarises():
    order = []
    calls = {"a": lambda: order.append("a"), "b": lambda: order.append("b")}
    result = timing.round_robin(calls, repeats=3)
    assert order == ["a", "b"] * 4  # one warm-up each, then turns
    assert set(result) == {"a", "b"}
    for stats in result.values():
        assert stats["runs"] == 3 and 0 <= stats["median"] <= stats["p95"] <= stats["max"]
    with pytest.raises(ValueError):
        timing.round_robin(calls, repeats=0)


def test_summary_percentiles_against_numpy_definition():
    stats = timing.summary_ms(range(1, 101))
    assert stats["median"] == 50.5 and stats["max"] == 100
    assert stats["p95"] == pytest.approx(95.05) and stats["p99"] == pytest.approx(99.01)


def test_enhancement_benchmark_reports_every_method_and_orb(tmp_path):
    out = tmp_path / "bench.json"
    subprocess.run([sys.executable, str(TOP / "benchmarks" / "enhancement.py"), "--repeats", "2",
                    "--orb-repeats", "1", "--json", str(out)], check=True, capture_output=True)
    result = json.loads(out.read_text())
    assert result["size"] == [768, 576]
    for method in enhance.METHODS:
        assert f"{method} / euvp grey" in result["enhancement_ms"]
    assert "orb 1000 detect+describe / subvo grey" in result["orb_ms"]
    assert result["targets_ms"] == {"enhancement": 2.0, "detection_and_matching": 150.0}


@pytest.mark.slow
def test_pipeline_benchmark_reports_every_configuration_and_stage(tmp_path):
    out = tmp_path / "pipeline.json"
    subprocess.run([sys.executable, str(TOP / "benchmarks" / "pipeline.py"), "--frames", "3",
                    "--json", str(out)], check=True, capture_output=True)
    result = json.loads(out.read_text())
    assert {"fast ccoeff", "paper ccoeff", "paper sqdiff"} <= set(result)
    for r in result.values():
        assert set(r["stages_ms"]) == {"rectify", "enhance", "detect", "stereo", "triangulate",
                                       "track", "solve", "total"}
        assert r["stages_ms"]["total"]["median"] > 0


@pytest.mark.slow
def test_control_presets_benchmark_flies_both_presets_and_reports_the_ratio(tmp_path):
    out = tmp_path / "control.jsonl"
    done = subprocess.run([sys.executable, str(TOP / "benchmarks" / "control_presets.py"),
                           "--seeds", "0", "--measurement", "truth", "--only", "step-heading",
                           "--jobs", "1", "--out", str(out)], check=True, capture_output=True,
                          text=True)
    records = [json.loads(line) for line in out.read_text().splitlines()]
    assert sorted(r["preset"] for r in records) == ["paper", "rovlib"]
    ratio = records[1]["heading"] / records[0]["heading"] if records[0]["preset"] == "paper" \
        else records[0]["heading"] / records[1]["heading"]
    assert f"step-heading 0.1 m/s, heading: rovlib/paper IAE {ratio:.2f}-{ratio:.2f}" in done.stdout
    again = subprocess.run([sys.executable, str(TOP / "benchmarks" / "control_presets.py"),
                            "--seeds", "0", "--measurement", "truth", "--only", "step-heading",
                            "--out", str(out)], check=True, capture_output=True, text=True)
    assert "0 flights to fly" in again.stderr and len(out.read_text().splitlines()) == 2
