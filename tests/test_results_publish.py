"""results/publish.py: the campaign section of results/README.md and results/tables.csv written from a
flights file, every number computed from it, and nothing touched when the input is wrong."""

import csv
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from rovlib.studies import campaigns, experiments

ROOT = Path(__file__).resolve().parents[1]


def results_script(name: str):
    """results/NAME.py, a script rather than a package module, loaded by its path."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "results" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def publish():
    return results_script("publish")


def flights_file(path, iae, code="abc"):
    row = experiments.TABLES[3][0]  # u = 0.1 m/s, variable course: IAE of surge
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, campaigns.FLIGHT_COLUMNS)
        writer.writeheader()
        for column, values in iae.items():
            for seed, value in enumerate(values):
                writer.writerow({"scenario": row.scenario, "speed_m_s": row.speed, "column": column,
                                 "seed": seed, "duration_s": "", "code": code, "iae_heading": 1.0,
                                 "iae_surge": value, "iae_distance": 1.0, "loop_ms_mean": 10.0,
                                 "loop_ms_median": 9.0, "loop_ms_p99": 20.0, "loops": 751,
                                 "vision_valid_fraction": 1.0, "bottom_contacts": 0})
    return path


def test_publishes_means_intervals_and_paired_verdicts(publish, tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text("head\n<!-- campaign:begin -->\nold\n<!-- campaign:end -->\ntail\n")
    flights = flights_file(tmp_path / "flights.csv", {"stereo-paper": [2.0, 2.1, 2.2],
                                                       "stereo-descriptor": [1.0, 1.1, 1.2],
                                                       "laser": [2.0, 2.1, 2.2]})
    assert publish.main([str(flights), "--readme", str(readme), "--tables", str(tmp_path / "t.csv")]) == 0
    text = readme.read_text()
    assert text.startswith("head\n") and text.endswith("tail\n") and "old" not in text
    assert "9 flights (9 rows in the file), code version `abc`" in text
    assert "| stereo-descriptor | – | 0, 1, 2 | – | – |" in text and "| laser | – | 0, 1, 2 | – | – |" in text
    assert "1.1 ± 0.25" in text  # mean of 1.0, 1.1, 1.2; t(0.975, 2) x 0.1 / sqrt(3) = 0.248
    # paired on log IAE: stereo-descriptor over stereo-paper 1/2, 1.1/2.1, 1.2/2.2, tight enough
    # for Holm over the surge family's two tests (stereo-descriptor, laser); laser equals the
    # reference in every seed: no difference, not shown
    assert ("stereo-descriptor has a lower surge IAE than stereo-paper in 1 of 1 flights "
            "(Holm-adjusted p < 0.05 in 1).") in text
    assert ("laser has a lower surge IAE than stereo-paper in 0 of 1 flights (Holm-adjusted p < "
            "0.05 in 0); not shown to differ in any.") in text
    assert text.index("The paper's key claim") < text.index("stereo-descriptor has a lower")
    # Table 6: the flights file has no CPU time (code before it was measured): said, not invented
    assert "CPU time was not measured by the code that flew" in text
    rows = list(csv.DictReader(open(tmp_path / "t.csv")))
    assert {r["column"]: float(r["iae_surge"]) for r in rows} == pytest.approx(
        {"stereo-paper": 2.1, "stereo-descriptor": 1.1, "laser": 2.1})
    assert {r["paper_rows"] for r in rows} == {"T3.1"}


def test_refuses_mixed_code_versions_and_leaves_the_readme(publish, tmp_path):
    readme = tmp_path / "README.md"
    original = "<!-- campaign:begin -->\nold\n<!-- campaign:end -->\n"
    readme.write_text(original)
    flights = flights_file(tmp_path / "flights.csv", {"laser": [2.0, 2.1]})
    text = flights.read_text().splitlines()
    text[-1] = text[-1].replace(",abc,", ",other,")
    flights.write_text("\n".join(text) + "\n")
    with pytest.raises(SystemExit, match="2 code versions"):
        publish.main([str(flights), "--readme", str(readme), "--tables", str(tmp_path / "t.csv")])
    assert readme.read_text() == original and not (tmp_path / "t.csv").exists()
    assert list(tmp_path.glob("*.partial")) == []


@pytest.fixture(scope="module")
def peers():
    return results_script("peers")


def test_the_peers_page_is_rewritten_between_its_markers_only(peers, tmp_path):
    import shutil

    for name, _ in peers.SOURCES:
        shutil.copy(ROOT / "results" / name, tmp_path / name)
    page = tmp_path / "page.md"
    page.write_text(f"before\n{peers.BEGIN}\nstale-section\n{peers.END}\nafter\n")
    assert peers.main(["--page", str(page)]) == 0
    text = page.read_text()
    assert text.startswith("before\n") and text.endswith("after\n") and "stale-section" not in text
    # the flights' own numbers: the stereo peer's Table 3 flight at 0.1 m/s, variable course,
    # its surge IAE averaged over the seeds it flew
    runs = [float(r["iae_surge"]) for r in csv.DictReader(open(tmp_path / "flights_orbslam3.csv"))
            if r["scenario"] == "variable-surge" and float(r["speed_m_s"]) == 0.1]
    assert f"| {sum(runs) / len(runs):.4g}" in text.replace(" (", "|").replace(" ±", "|")
    # a page without its markers, or a flights file of two code versions: refused, untouched
    page.write_text("no markers\n")
    with pytest.raises(SystemExit):
        peers.main(["--page", str(page)])
    assert page.read_text() == "no markers\n"
    rows = list(csv.DictReader(open(tmp_path / "flights_orbslam3.csv")))
    rows[0]["code"] = "other"
    with open(tmp_path / "flights_orbslam3.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    page.write_text(f"{peers.BEGIN}\n{peers.END}\n")
    with pytest.raises(SystemExit, match="code versions"):
        peers.main(["--page", str(page)])
    assert page.read_text() == f"{peers.BEGIN}\n{peers.END}\n"


def peer_flights(folder, surge: dict):
    """The three flights files peers.py reads, one flight (Table 3, 0.1 m/s, variable course):
    each column's surge IAE by seed (0, 1, ...) from ``surge``; heading and distance IAEs that differ between
    columns only by noise (a seeded draw, so nothing but surge is shown)."""
    import numpy as np

    rng = np.random.default_rng(7)
    row = experiments.TABLES[3][0]
    files = {"flights.csv": {}, "flights_orbslam3.csv": {}, "flights_orbslam3_mono.csv": {}}
    for column, values in surge.items():
        name = ("flights_orbslam3.csv" if column == "orbslam3-stereo" else
                "flights_orbslam3_mono.csv" if column.startswith("orbslam3") else "flights.csv")
        files[name][column] = values
    for name, columns in files.items():
        with open(folder / name, "w", newline="") as f:
            writer = csv.DictWriter(f, campaigns.FLIGHT_COLUMNS)
            writer.writeheader()
            for column, values in columns.items():
                for seed, value in enumerate(values):
                    writer.writerow({
                        "scenario": row.scenario, "speed_m_s": row.speed, "column": column,
                        "seed": seed, "duration_s": "", "code": "abc",
                        "iae_heading": 300 * (1 + 0.05 * rng.standard_normal()),
                        "iae_surge": value,
                        "iae_distance": 0.04 * (1 + 0.05 * rng.standard_normal()),
                        "loop_ms_mean": 40.0, "loop_ms_median": 39.0, "loop_ms_p99": 80.0,
                        "loops": 751, "vision_valid_fraction": 0.99 if seed else 0.97,
                        "bottom_contacts": 0})


def test_the_peers_page_tests_each_real_set_up_over_its_paired_seeds(peers, tmp_path):
    from scipy import stats

    paper, fast, real = [1.0, 1.2, 0.9], [1.4, 1.5, 1.35], [2.0, 2.5, 1.75]
    peer_flights(tmp_path, {"stereo-paper": paper + [1.1, 1.0], "stereo-fast": fast + [1.4, 1.4],
                            "orbslam3-stereo": real})
    page = tmp_path / "page.md"
    page.write_text(f"{peers.BEGIN}\n{peers.END}\n")
    assert peers.main(["--page", str(page)]) == 0
    text = page.read_text()
    # rovlib's columns are taken at the peer's seeds 0-2 only (their seeds 3 and 4 left out)
    assert "`flights.csv`: 10 flights, seeds 0–4" in text and "Every column below at seeds 0–2" in text
    # stereo-paper is the real set-up's IAE over 2.0, 2.08, 1.94: the paired t-test on log IAE
    # (SciPy's, independent of rovlib's) gives p below 0.05 / 3, so Holm over the family of three
    # (one flight, three IAEs) shows it; stereo-fast's ratios 0.7, 0.6, 0.77 vary too much
    p_paper = stats.ttest_rel(np.log(paper), np.log(real)).pvalue
    p_fast = stats.ttest_rel(np.log(fast), np.log(real)).pvalue
    assert p_paper < 0.05 / 3 < p_fast < 0.05
    assert ("stereo-paper against orbslam3-stereo (3 paired tests, Holm): stereo-paper's IAE shown "
            "lower in 1, shown higher in 0, not shown to differ in 2.") in text
    assert ("stereo-fast against orbslam3-stereo (3 paired tests, Holm): stereo-fast's IAE shown "
            "lower in 0, shown higher in 0, not shown to differ in 3.") in text
    assert "| stereo-paper | orbslam3-stereo | surge | 1 | 1 (1) | 0 (0) | 0 | 0 |" in text
    # the real set-up's flights: lowest and highest valid share over its three seeds
    assert "| orbslam3-stereo | variable-surge | 0.1 | 3 | 97.0–99.0 % | – | 0 |" in text


def test_the_peers_page_says_one_seed_gives_no_test(peers, tmp_path):
    peer_flights(tmp_path, {"stereo-paper": [1.0], "orbslam3-stereo": [2.0]})
    page = tmp_path / "page.md"
    page.write_text(f"{peers.BEGIN}\n{peers.END}\n")
    assert peers.main(["--page", str(page)]) == 0
    text = page.read_text()
    assert "* stereo-paper against orbslam3-stereo: one seed a flight, no test." in text
    assert "shown lower" not in text
