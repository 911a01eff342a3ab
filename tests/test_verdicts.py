"""rovlib.studies.verdicts and the flight layout of rovlib.studies.experiments: the paper's 15 rows as
9 flights, each flight counted once, paired tests against SciPy's t distribution by hand, Holm's
families, and the sentences read back against counts made by hand."""

import math

import numpy as np
import pytest
from scipy import stats as scipy_stats

from rovlib.control import missions
from rovlib.studies import experiments, verdicts


def flight(column, scenario, speed, seed, heading=100.0, surge=1.0, distance=0.1, **more):
    return {"column": column, "scenario": scenario, "speed_m_s": speed, "seed": seed,
            "duration_s": "", "iae_heading": heading, "iae_surge": surge,
            "iae_distance": distance, "loop_ms_mean": 10.0, "bottom_contacts": 0, **more}


def test_the_papers_fifteen_rows_are_nine_flights():
    rows = [(t, i) for t, table in experiments.TABLES.items() for i in range(len(table))]
    assert len(rows) == 15 and len(experiments.FLIGHTS) == 9
    # every row of the paper in exactly one flight, each flight one scenario as flown and speed
    assert sorted(r for f in experiments.FLIGHTS for r in f.rows) == sorted(rows)
    for f in experiments.FLIGHTS:
        for t, i in f.rows:
            row = experiments.TABLES[t][i]
            assert (missions.flown_as(row.scenario), row.speed) == (f.scenario, f.speed)
    shared = {f.paper_rows for f in experiments.FLIGHTS if len(f.rows) > 1}
    assert shared == {"T2.3, T3.3, T4.3", "T2.4, T3.4, T4.4", "T5.1, T5.2, T5.3"}
    constant = next(f for f in experiments.FLIGHTS if f.paper_rows == "T2.3, T3.3, T4.3")
    # the paper's values of that flight: Table 2 row 3 (heading), Table 3 row 3, Table 4 row 3
    assert [constant.paper(q, "stereo") for q in experiments.QUANTITIES] == [28.432, 21.2, 63.5]
    heading_only = next(f for f in experiments.FLIGHTS if f.paper_rows == "T2.1")
    assert math.isnan(heading_only.paper("surge", "laser")) and \
        heading_only.paper("heading", "laser") == 93.058


def test_a_file_with_a_row_per_paper_row_counts_each_flight_once():
    # older code: the constant flight at 0.1 m/s written as three rows, the same IAEs
    rows = [flight("laser", s, 0.1, 0, loops=601) for s in
            ("constant-heading", "constant-surge", "constant-distance")]
    rows.append(flight("laser", "constant-surge", 0.1, 1, surge=1.2))
    unique = experiments.unique_flights(rows)
    assert [(f["scenario"], f["seed"]) for f in unique] == [("constant-heading", 0),
                                                           ("constant-heading", 1)]
    table = experiments.flight_table(rows)
    assert len(table) == 1 and table[0]["seeds"] == 2
    assert table[0]["iae_surge"] == pytest.approx(1.1) and table[0]["paper_rows"] == \
        "T2.3, T3.3, T4.3"
    # the paper's layout reads the same flight for its three rows, each seed once
    assert [r["seeds"] for r in experiments.aggregate(rows)] == [2, 2, 2]


def test_a_comparison_is_a_paired_t_test_on_log_iae():
    # one flight, three seeds; laser's surge IAE over stereo-paper's by the factors 1.2, 1.15, 1.25
    ours = (1.0, 2.0, 4.0)
    rows = [flight("stereo-paper", "variable-surge", 0.1, k, surge=v) for k, v in enumerate(ours)]
    rows += [flight("laser", "variable-surge", 0.1, k, surge=v * f)
             for k, (v, f) in enumerate(zip(ours, (1.2, 1.15, 1.25)))]
    (c,) = verdicts.compare(rows, "laser", "stereo-paper", ("surge",))
    d = np.log([1.2, 1.15, 1.25])
    t = d.mean() / (d.std(ddof=1) / math.sqrt(3))
    assert c["seeds"] == 3 and c["ratio"] == pytest.approx(math.exp(d.mean()))
    assert c["p"] == pytest.approx(2 * scipy_stats.t.sf(abs(t), 2))
    # unpaired, the seeds' spread (a factor of 4) would swamp the same 20 %; paired, it does not
    assert c["p"] < 0.05 < scipy_stats.ttest_ind(np.log(ours), np.log(ours) + d).pvalue


def five_seed_family():
    """stereo-fast against stereo-paper on the surge IAE of three flights over five seeds: 30 %
    lower and tight (variable course 0.1; p 1.5e-7), 4 % lower and looser (variable course 0.2;
    p 0.028), 3 % higher and loose (variable distance 0.1; p 0.14)."""
    base = (1.0, 1.5, 2.0, 2.5, 3.0)
    factors = {("variable-surge", 0.1): (0.70, 0.71, 0.69, 0.70, 0.70),
               ("variable-surge", 0.2): (0.92, 0.99, 0.94, 0.98, 0.95),
               ("variable-distance", 0.1): (1.10, 0.98, 1.08, 0.99, 1.10)}
    rows = []
    for (scenario, speed), f in factors.items():
        for k, (v, x) in enumerate(zip(base, f)):
            rows += [flight("stereo-paper", scenario, speed, k, surge=v),
                     flight("stereo-fast", scenario, speed, k, surge=v * x)]
    return rows, factors


def test_a_family_is_adjusted_by_holm_and_read_back_in_words():
    rows, factors = five_seed_family()
    family = verdicts.table_family(rows, "surge")
    assert [c["flight"] for c in family] == ["u = 0.1 m/s, variable course",
                                             "u = 0.2 m/s, variable course",
                                             "u = 0.1 m/s, variable distance"]
    raw = [scipy_stats.ttest_1samp(np.log(f), 0).pvalue for f in factors.values()]
    # by hand (Holm): sorted p times 3, 2, 1, never decreasing
    order = np.argsort(raw)
    expected = np.empty(3)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (3 - rank) * raw[i]))
        expected[i] = running
    assert [c["p_holm"] for c in family] == pytest.approx(expected)
    assert [c["verdict"] for c in family] == ["lower", "not shown", "not shown"]
    assert all(c["m"] == 3 for c in family)
    assert verdicts.sentence(family, "stereo-fast", "surge") == (
        "stereo-fast has a lower surge IAE than stereo-paper in 2 of 3 flights (Holm-adjusted "
        "p < 0.05 in 1), a higher one in 1 (p < 0.05 in 0); not shown to differ in the other 2.")
    # the second flight alone is below 0.05 before the family is accounted for, not after it
    assert raw[1] < 0.05 <= family[1]["p_holm"]


def test_nothing_shown_is_said_plainly_and_one_seed_is_no_test():
    rows, _ = five_seed_family()
    loose = [r for r in rows if r["scenario"] == "variable-distance"]
    family = verdicts.table_family(loose, "surge")
    assert verdicts.sentence(family, "stereo-fast", "surge") == (
        "stereo-fast has a lower surge IAE than stereo-paper in 0 of 1 flights (Holm-adjusted "
        "p < 0.05 in 0), a higher one in 1 (p < 0.05 in 0); not shown to differ in any.")
    one = [r for r in rows if r["seed"] == 0]
    family = verdicts.table_family(one, "surge")
    assert {c["verdict"] for c in family} == {"one seed"} and all(c["m"] == 0 for c in family)
    assert "no test (3 flights with one seed)" in verdicts.sentence(family, "stereo-fast", "surge")
    assert verdicts.sentences(one) == [
        "* One seed a flight: no paired test, so nothing is shown or not shown."]


def test_the_key_claim_is_one_family_over_every_iae_of_every_flight():
    rows = []
    for k in range(5):
        for spec in experiments.FLIGHTS[:2]:  # two flights
            rows += [flight("stereo-descriptor", spec.scenario, spec.speed, k,
                            heading=100 + k, surge=1 + k, distance=0.1 * (k + 1)),
                     flight("laser", spec.scenario, spec.speed, k, heading=100 + k + 0.1 * (-1) ** k,
                            surge=(1 + k) * 1.02 ** (-1) ** k, distance=0.2 * (k + 1))]
    family = verdicts.claim_family(rows)
    assert len(family) == 2 * 3 and all(c["m"] == 6 for c in family)
    # distance: half the laser's in every seed of both flights (no spread: p 0); heading and
    # surge: up and down by seed, not shown
    assert [c["verdict"] for c in family if c["quantity"] == "distance"] == ["lower", "lower"]
    assert {c["verdict"] for c in family if c["quantity"] != "distance"} == {"not shown"}
    text = verdicts.claim_sentence(family)
    assert text.startswith("stereo-descriptor against laser, the paper's stereo method below SLAM "
                           "lasers on an equal front end (one family of 6 paired tests")
    assert "distance IAE lower in 2 of 2 flights (Holm-adjusted p < 0.05 in 2)" in text
    assert text.endswith("shown lower in 2 of the 6, shown higher in 0 and not shown to differ "
                         "in 4.")
    assert verdicts.sentences(rows)[0] == f"* **The paper's key claim**: {text}"


def test_the_side_by_side_table_has_a_row_per_flight_and_the_familys_marks():
    rows, _ = five_seed_family()
    text = verdicts.side_by_side(rows)
    surge = text.split("**Surge IAE [m]**")[1].split("**Distance IAE")[0]
    lines = [line for line in surge.splitlines() if line.startswith("| u = ")]
    assert len(lines) == 3  # three flights, one row each
    reference, fast = lines[0].split(" | ")[2:4]
    assert reference.startswith("2 ± ") and fast.rstrip(" |").endswith("↓")
    assert lines[1].rstrip(" |").endswith("·") and lines[2].rstrip(" |").endswith("·")
    assert "over this table's 3 comparisons" in surge
    # the paper scored surge on neither flight's row but the variable course ones
    assert "(39.2)" in lines[0] and "(" not in lines[2].split(" | ")[2]


def test_one_seed_ranking_counts_flights_per_iae_by_hand():
    spec = experiments.FLIGHTS
    rows = [flight("stereo-paper", spec[0].scenario, spec[0].speed, 0, heading=1.00, surge=2.0),
            flight("orbslam3-stereo", spec[0].scenario, spec[0].speed, 0, heading=1.20, surge=1.9),
            flight("stereo-paper", spec[1].scenario, spec[1].speed, 0, heading=3.00),
            flight("orbslam3-stereo", spec[1].scenario, spec[1].speed, 0, heading=2.50),
            flight("stereo-paper", spec[2].scenario, spec[2].speed, 0),  # the peer did not fly it
            flight("stereo-paper", spec[0].scenario, spec[0].speed, 1, heading=9.0)]  # seed 1
    n = verdicts.one_seed_ranking(rows, "stereo-paper", "orbslam3-stereo", 0.08)
    # heading: lower by 17 %, higher by 17 %; surge: within 8 % (5 %) and equal; distance equal
    assert n["heading"] == {"lower": 1, "higher": 1, "within": 0, "flights": 2}
    assert n["surge"] == {"lower": 0, "higher": 0, "within": 2, "flights": 2}
    assert n["all"] == {"lower": 1, "higher": 1, "within": 4, "flights": 6}
    # 0.08 of the larger: 1.00 against 1.086 is a tie (0.086 <= 0.0869), against 1.09 not
    for theirs, verdict in ((1.086, "within"), (1.09, "lower")):
        pair = [flight("p", spec[0].scenario, spec[0].speed, 0, heading=1.0),
                flight("q", spec[0].scenario, spec[0].speed, 0, heading=theirs)]
        assert verdicts.one_seed_ranking(pair, "p", "q", 0.08)["heading"][verdict] == 1


def test_table6_counts_each_flight_once_and_its_cpu_time_first():
    # the constant flight written three times by older code (once per paper row) and one
    # variable flight: by hand, CPU mean (20 x 100 + 40 x 300) / 400 = 35, median of medians of
    # (18, 39) = 28.5; wall mean (50 x 100 + 60 x 300) / 400 = 57.5
    rows = [flight("stereo-fast", s, 0.1, 0, loops=101, loop_cpu_ms_mean=20.0,
                   loop_cpu_ms_median=18.0, loop_ms_mean=50.0, loop_ms_median=45.0,
                   loop_ms_p99=90.0) for s in ("constant-heading", "constant-surge",
                                               "constant-distance")]
    rows.append(flight("stereo-fast", "variable-surge", 0.1, 0, loops=301, loop_cpu_ms_mean=40.0,
                       loop_cpu_ms_median=39.0, loop_ms_mean=60.0, loop_ms_median=58.0,
                       loop_ms_p99=120.0))
    t = experiments.loop_times(rows)["stereo-fast"]
    assert t["flights"] == 2 and t["loops"] == 400
    assert t["cpu_ms"] == pytest.approx(35.0) and t["cpu_median_ms"] == pytest.approx(28.5)
    assert t["mean_ms"] == pytest.approx(57.5) and t["p99_ms"] == 120.0
    assert math.isnan(t["peer_cpu_ms"])
    table = experiments.table6_markdown({"stereo-fast": t})
    header, _, line = table.splitlines()
    assert header.index("CPU per loop") < header.index("wall time per loop")
    assert line.split(" | ")[1:4] == ["35.0", "28.5", "–"]
