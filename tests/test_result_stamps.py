"""Every producer of results/ stamps what it writes with the code version, in the form
``make check-results`` reads (``rovlib.studies.stamps``; docs/reproducing.md, "Is a published
result fresh?"). Each test runs the producer on the smallest input it takes (or its writing
function, where the input is hours of flights) and reads the output back through
``results_check.stamps_of``, the reader the check itself uses: the truth is that reader's verdict,
not the writer's own idea of its stamp."""

import csv
import importlib.util
import json
import sys
from pathlib import Path

import numpy as np

from rovlib.studies import cache, campaigns, envelope, experiments, outofsample, stamps
from rovlib.studies.results_check import stamps_of

ROOT = Path(__file__).resolve().parents[1]
CODE = cache.code_version()


def script(folder: str, name: str):
    """benchmarks/NAME.py or results/NAME.py, scripts rather than modules, loaded by path."""
    path = ROOT / folder / f"{name}.py"
    # results' scripts import each other by name (publish, peers), benchmarks' benchmark_cli
    sys.path.insert(0, str(path.parent))
    spec = importlib.util.spec_from_file_location(f"{folder}_{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def fresh(path: Path) -> bool:
    return stamps_of(path).status(CODE) == "fresh"


def test_shared_is_the_one_version_or_none():
    assert stamps.shared(["a" * 16, "a" * 16 + " "]) == "a" * 16
    mixed = stamps.shared(["a" * 16, "b" * 16])
    assert mixed == "a" * 16 + "+" + "b" * 16  # no version: results_check reads it as unstamped
    assert stamps.shared([]) == "" and stamps.shared(["", " "]) == ""
    assert stamps.unstamp(stamps.stamp({"cell": 1, "code": "old"})) == {"cell": 1}
    assert list(stamps.stamp({"cell": 1})) == ["code", "cell"]


def flights_file(path: Path, code: str, seeds=(0, 1)) -> Path:
    row = experiments.TABLES[3][0]
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, campaigns.FLIGHT_COLUMNS)
        writer.writeheader()
        for column in ("stereo-paper", "laser"):
            for seed in seeds:
                writer.writerow({"scenario": row.scenario, "speed_m_s": row.speed,
                                 "column": column, "seed": seed, "duration_s": "", "code": code,
                                 "iae_heading": 1.0, "iae_surge": 1.0 + seed, "iae_distance": 1.0,
                                 "loop_ms_mean": 10.0, "loop_ms_median": 9.0, "loop_ms_p99": 20.0,
                                 "loops": 751, "vision_valid_fraction": 1.0, "bottom_contacts": 0})
    return path


def test_the_tables_carry_the_code_of_their_flights(tmp_path):
    # results/publish.py writes tables.csv (rovlib experiment --out the orbslam3 tables) through
    # experiments.flight_table: its code column is the flights', not the publisher's
    publish = script("results", "publish")
    readme = tmp_path / "README.md"
    readme.write_text("<!-- campaign:begin -->\n<!-- campaign:end -->\n")
    for code, status in ((CODE, "fresh"), ("0123456789abcdef", "stale")):
        tables = tmp_path / "tables.csv"
        assert publish.main([str(flights_file(tmp_path / "f.csv", code)), "--readme",
                             str(readme), "--tables", str(tables)]) == 0
        found = stamps_of(tables)
        assert found.status(CODE) == status and found.versions == {code: 2}  # two columns
        assert stamps_of(readme).status(CODE) == status  # the page names the same version
    # a row averaging flights of two codes is of neither: unstamped, never fresh
    flights = [{**f, "code": CODE if f["seed"] == "0" else "0123456789abcdef"}
               for f in csv.DictReader(open(flights_file(tmp_path / "f.csv", CODE)))]
    assert {r["code"] for r in experiments.flight_table(flights)} == {
        "+".join(sorted([CODE, "0123456789abcdef"]))}


def test_the_envelope_study_stamps_its_json_and_page(tmp_path):
    # one cell, three frames, no peer: the smallest study the command flies
    out, page = tmp_path / "envelope.json", tmp_path / "envelope.md"
    assert envelope.main(["--conditions", "pool", "--distances", "0.45", "--speed", "0.2",
                          "--frames", "3", "--no-peer", "--json", str(out),
                          "--markdown", str(page)]) == 0
    assert fresh(out) and fresh(page)
    # the stamped file reads back as the study's cells alone (--previous, published)
    assert envelope.main(["--conditions", "pool", "--distances", "0.45", "--speed", "0.2",
                          "--frames", "3", "--no-peer", "--previous", str(out),
                          "--markdown", str(page)]) == 0
    assert "| pool 0.45 m 0.2 m/s |" in page.read_text().split("before → after")[1]


def test_the_outofsample_study_stamps_its_json_and_page(monkeypatch, tmp_path):
    # the flights are minutes even at a few frames: the writing path, its run replaced
    cellname = outofsample.CELLS[0].name
    metrics = {k: [1.0, 0.5, 1.5] for k in ("valid", "surge_med", "surge_p90", "wrong")}
    result = {cellname: {"fast": {**metrics, "intervals": 3}}}
    monkeypatch.setattr(outofsample, "run", lambda *a, **k: result)
    monkeypatch.setattr(outofsample, "done_when", lambda r, m="fast": [])
    monkeypatch.setattr(outofsample, "table", lambda r: "table")
    monkeypatch.setattr(outofsample, "summary", lambda r, *a: "summary")
    out, page = tmp_path / "outofsample_development.json", tmp_path / "outofsample.md"
    assert outofsample.main(["--no-peer", "--json", str(out)]) == 0
    assert fresh(out)
    assert json.loads(out.read_text())[cellname] == result[cellname]
    # the stamped development split is read as its cells (--development)
    assert outofsample.main(["--split", "test", "--no-peer", "--markdown", str(page),
                             "--development", str(out)]) == 0
    assert fresh(page) and page.read_text().count("## The development split") == 1


def test_the_published_studies_read_without_their_stamp(monkeypatch, tmp_path):
    (tmp_path / "results").mkdir()
    cells = {"pool 0.2 m 0.1 m/s": {"fast": {"valid": 100.0}}}
    (tmp_path / "results" / "envelope.json").write_text(json.dumps(stamps.stamp(cells)))
    (tmp_path / "results" / "outofsample_test.json").write_text(json.dumps(stamps.stamp(cells)))
    monkeypatch.setattr(envelope, "TOP", tmp_path)
    assert envelope.published() == cells and outofsample.published("test") == cells


def test_the_peer_benchmark_stamps_its_json(monkeypatch, tmp_path):
    # the ORB-SLAM3 peer is minutes to start: the command with its run replaced by one result
    peer = script("benchmarks", "peer")
    errors = {c: 0.001 for c in (*peer.COMPONENTS, "distance")}
    one = {"frames": 2, "scenario": "survey", "start_s": 0.0, "error_median": errors,
           "error_p90": errors, "valid_share": 1.0, "distance_valid_share": 1.0,
           "wall_ms": {"median": 1.0, "p99": 2.0}, "cpu_ms_median": 1.0}
    result = {"rovlib fast": one, "orbslam3 stereo": {**one, "vocabulary": "v", "load_s": 1.0,
                                                      "lost_frames": 0, "failure": ""}}
    monkeypatch.setattr(peer.orbslam3, "peer_python", lambda: (sys.executable, ""))
    monkeypatch.setattr(peer, "run", lambda *a: result)
    out = tmp_path / "bench_peer_survey.json"
    assert peer.main(["--frames", "2", "--json", str(out)]) == 0
    assert fresh(out) and stamps.unstamp(json.loads(out.read_text())) == result


def test_the_identification_benchmark_stamps_and_never_reads_another_codes_log(monkeypatch,
                                                                              tmp_path):
    ident = script("benchmarks", "identification")
    # a log flown by other code has another name: a rerun at this code flies it again
    assert ident.log_path(tmp_path, "videoray", "identification", 1, CODE) != \
        ident.log_path(tmp_path, "videoray", "identification", 1, "0123456789abcdef")
    # each hull's flights are 304 s of closed loop: the command over no hull writes the page's
    # head and the document, which is where the stamps are
    monkeypatch.setattr(ident, "HULLS", ())
    out = tmp_path / "identification"
    assert ident.main(["--test-seeds", "4", "--jobs", "1", "--logs", str(tmp_path / "logs"),
                       "--out", str(out)]) == 0
    assert fresh(out.with_suffix(".json")) and fresh(out.with_suffix(".md"))


def test_hull_transfer_resumes_only_this_codes_flights_and_stamps_its_page(monkeypatch,
                                                                         tmp_path):
    hull = script("benchmarks", "hull_transfer")
    flown = []

    def fly(h, c, s, models):  # the 60 s flight replaced by its record
        flown.append((h, c, s))
        return {"hull": h, "controller": c, "seed": s, "heading_rms_deg": 0.3,
                "surge_mean_mm_s": 0.1, "surge_rms_mm_s": 1.0, "distance_rms_mm": 1.0,
                "valid": 0.99}
    monkeypatch.setattr(hull, "fly", fly)
    out, page = tmp_path / "hull_transfer.jsonl", tmp_path / "hull_transfer.md"
    old = {**fly("videoray", "paper", 1, None), "code": "0123456789abcdef"}
    mine = {**fly("videoray", "paper", 2, None), "code": CODE}
    out.write_text(json.dumps(old) + "\n" + json.dumps(mine) + "\n")
    page.write_text("# prose\n<!-- table:begin -->\nold table\n<!-- table:end -->\nafter\n")
    flown.clear()
    assert hull.main(["--seeds", "1,2", "--hulls", "videoray", "--controllers", "paper",
                      "--out", str(out), "--md", str(page)]) == 0
    assert flown == [("videoray", "paper", 1)]  # other code's seed 1 again, seed 2 kept
    assert fresh(out) and stamps_of(out).versions == {CODE: 2}
    text = page.read_text()
    assert fresh(page) and text.startswith("# prose\n") and text.endswith("after\n")
    assert "old table" not in text and "| videoray | paper | 0.30 (0.30–0.30) |" in text


def test_hull_transfer_flies_again_what_a_refitted_model_would_change(monkeypatch, tmp_path):
    hull = script("benchmarks", "hull_transfer")
    flown = []

    def fly(h, c, s, models):  # the 60 s flight replaced by its record
        flown.append((c, s))
        return {"hull": h, "controller": c, "seed": s, "heading_rms_deg": 0.3,
                "surge_mean_mm_s": 0.1, "surge_rms_mm_s": 1.0, "distance_rms_mm": 1.0,
                "valid": 0.99}
    monkeypatch.setattr(hull, "fly", fly)
    models, out = tmp_path / "identified", tmp_path / "hull_transfer.jsonl"
    models.mkdir()
    (models / "videoray.yaml").write_text("the first fit\n")
    argv = ["--seeds", "1", "--hulls", "videoray", "--controllers",
            "paper;rovlib, identified;rovlib, identified x0.5", "--models", str(models),
            "--out", str(out)]
    assert hull.main(argv) == 0 and len(flown) == 3
    flown.clear()
    assert hull.main(argv) == 0 and flown == []  # the same code and model: nothing again
    (models / "videoray.yaml").write_text("a refitted model\n")
    assert hull.main(argv) == 0
    # the two flights that read the file again, the paper's preset (no model) kept
    assert sorted(flown) == [("rovlib, identified", 1), ("rovlib, identified x0.5", 1)]
    assert len(out.read_text().splitlines()) == 3


def test_the_monocular_summaries_carry_their_logs_code(tmp_path):
    peers = script("results", "peers")
    logs = tmp_path / "flights_orbslam3_mono_logs"
    logs.mkdir()
    for seed in (0, 1):  # seed 1 is not summarised, so its code does not count
        code = CODE if seed == 0 else "0123456789abcdef"
        np.savez(logs / f"survey_0.2_orbslam3-mono-imu_{seed}_60_{code}.npz",
                 summary=np.array(json.dumps({"initialised": True, "peer_frames": 9})))
    summaries = peers.summaries_from(logs)
    path = tmp_path / "flights_orbslam3_mono_summaries.json"
    path.write_text(json.dumps(summaries))
    assert fresh(path)
    assert stamps.unstamp(summaries) == {
        "orbslam3-mono-imu survey 0.2": {"initialised": True, "peer_frames": 9}}
