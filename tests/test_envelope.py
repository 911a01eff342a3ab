"""The envelope study (rovlib.studies.envelope): its grid of cells against the scenarios' own axes and the
published results' names, its metrics against numbers worked out here, a fast-yaw cell against the
heading the vehicle actually flew, and the command line's options and one-line errors."""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import matplotlib
import numpy as np
import pytest

from rovlib.studies import envelope
from rovlib.core.errors import RovlibError
from rovlib.control import missions
from rovlib.sim import conditions
from rovlib.sim.camera import camera_twist

matplotlib.use("Agg")
TOP = Path(__file__).resolve().parents[1]


def test_the_study_is_the_issue_grid_and_keeps_the_published_names():
    specs = envelope.cells()
    names = [s.name for s in specs]
    assert len(names) == len(set(names)) == 2 * 4 * 3 + 2 * 2 + (len(conditions.NAMES) - 2)
    for condition in ("pool", "relief"):
        for d in missions.ENVELOPE_DISTANCES_M:
            for v in missions.ENVELOPE_SPEEDS:
                assert f"{condition} {d:g} m {v:g} m/s" in names
        assert {f"{condition} {d:g} m 0.2 m/s yaw" for d in (0.3, 0.45)} <= set(names)
    assert [n for n in names if n.endswith(" yaw")] == [
        "pool 0.3 m 0.2 m/s yaw", "pool 0.45 m 0.2 m/s yaw", "relief 0.3 m 0.2 m/s yaw",
        "relief 0.45 m 0.2 m/s yaw"]
    for condition in conditions.NAMES[2:]:
        assert [n for n in names if n.split()[0] == condition] == [f"{condition} 0.45 m 0.2 m/s"]
    published = envelope.published()
    assert set(published) <= set(names)  # the 0.2 m/s study of before is a part, names unchanged
    assert all(envelope.parse_name(s.name) == s for s in specs)


def test_selections_are_products_and_yaw_cells_fly_envelope_yaw():
    assert envelope.cells(["relief"], (0.2,), (0.1, 0.3)) == [
        envelope.Spec("relief", 0.2, 0.1), envelope.Spec("relief", 0.2, 0.3)]
    assert [s.name for s in envelope.cells(["pool"])] == [
        f"pool {d:g} m {v:g} m/s" for d in (0.2, 0.3, 0.45, 0.6) for v in (0.1, 0.2, 0.3)]
    yaw = envelope.cells(yaw=True)
    assert [s.name for s in yaw] == [n for n in map(lambda s: s.name, envelope.cells())
                                     if n.endswith(" yaw")]
    flown = yaw[0].scenario()
    assert flown.name == "envelope-yaw" and flown.speed == 0.2
    assert math.degrees(flown.setpoints(6.5).heading_rad) == pytest.approx(90)
    assert envelope.Spec("pool", 0.45, 0.2).scenario().name == "envelope"
    assert envelope.cells(["pool"], (0.6,), yaw=True) == [envelope.Spec("pool", 0.6, 0.2, True)]
    with pytest.raises(RovlibError, match="unknown condition 'fog'"):
        envelope.cells(["fog"])
    with pytest.raises(RovlibError, match="speed"):
        envelope.cells(["pool"], (0.45,), (0.0,))
    with pytest.raises(RovlibError, match="not an envelope cell's name"):
        envelope.parse_name("pool at 0.2 m")
    with pytest.raises(RovlibError, match="not an envelope cell"):
        envelope.parse_name("pool x m 0.1 m/s")


def _estimate(twist, valid=True, distance=0.45):
    return SimpleNamespace(twist=np.array(twist, float), valid=valid, distance_valid=valid,
                           distance_m=distance)


def test_metrics_against_errors_worked_out_by_hand():
    truth = [dict(u=0.0, v=-0.2, w=0.0, r=r) for r in (0.0, 0.5, 0.9, 0.1)]
    found = [_estimate([0, 0, 0, 0, 0, 0])]  # frame 0: no interval yet
    found += [_estimate([0.001, -0.202, 0, 0, 0, 0.001]),  # surge 2 mm/s, yaw 1 mrad/s
              _estimate([0, -0.197, 0, 0, 0, 0.504]),  # 3 mm/s, 4 mrad/s
              _estimate([0.03, -0.2, 0, 0, 0, 0.91]),  # 0 mm/s but 30 mm/s sideways, 10 mrad/s
              _estimate([9, 9, 9, 9, 9, 9], valid=False)]  # invalid: counted in valid % only
    m = envelope.metrics(found, truth, [0.45] * 5, [5.0, 10.0, 20.0, 30.0, 40.0])
    assert m["valid"] == 75 and m["wrong"] == 25 and m["intervals"] == 4
    assert m["surge_med"] == pytest.approx(2.0) and m["yaw_med"] == pytest.approx(4.0)
    assert m["cpu_ms"] == 25 and m["dist_med_pct"] == 0 and set(envelope.METRICS) <= set(m)
    assert set(envelope.METRICS) == set(envelope.LABELS) == set(envelope.SCALES)


def test_the_downward_cameras_r_is_the_vehicles_yaw_rate():
    # the rig's mount: a pure yaw of the body is a rotation about the camera's z axis, the
    # component metrics() compares (twist[5])
    twist = camera_twist([0.0, 0.0, 0.0, 0.0, 0.0, 0.7])
    assert twist.omega == pytest.approx([0.0, 0.0, 0.7])


@pytest.mark.slow
def test_a_yaw_cell_turns_in_its_frames_and_fast_follows_the_heading():
    cell = envelope.render(envelope.Spec("pool", 0.45, 0.2, True), 4)
    frames = cell.frames
    assert [f.t for f in frames] == pytest.approx([5.8, 6.0, 6.2, 6.4])
    assert [round(math.degrees(f.setpoints.heading_rad)) for f in frames] == [0, 90, 90, 90]
    # the truth independent of the renderer's twist: how fast the flown heading changed
    heading_rate = np.diff([f.eta[5] for f in frames]) / 0.2
    assert abs(heading_rate[0]) < 0.02 and heading_rate[-1] > 0.7  # steady, then turning
    replayed = envelope.replay(cell, use_peer=False, keep=True)
    fast = np.array([e.twist[5] for e in replayed["_estimates"]["fast"][1:]])
    assert all(e.valid for e in replayed["_estimates"]["fast"][1:])
    assert fast == pytest.approx(heading_rate, abs=0.01)
    assert replayed["fast"]["yaw_med"] < 3 and replayed["fast"]["surge_med"] < 3
    assert cell.name == "pool 0.45 m 0.2 m/s yaw"


def test_a_grid_and_its_heat_maps_from_a_result():
    result = {"pool 0.2 m 0.1 m/s": {"fast": {"surge_med": 1.0}},
              "pool 0.2 m 0.3 m/s": {"fast": {"surge_med": 3.0}, "paper": {"surge_med": 9.0}},
              "pool 0.6 m 0.1 m/s": {"fast": {"surge_med": 0.5}},
              "pool 0.6 m 0.1 m/s yaw": {"fast": {"surge_med": 99.0}},
              "relief 0.45 m 0.2 m/s": {"fast": {"surge_med": 2.0}}}
    distances, speeds, values = envelope.grid(result, "surge_med", "fast", "pool")
    assert distances == [0.2, 0.6] and speeds == [0.1, 0.3]
    np.testing.assert_array_equal(values, [[1.0, 3.0], [0.5, np.nan]])
    assert np.isnan(envelope.grid(result, "surge_med", "paper", "pool")[2]).sum() == 3
    fig = envelope.speed_grid(result)
    assert len(fig.axes) == 2 * 2  # pool, relief x fast, paper
    assert "surge med" in envelope.table({"pool 0.2 m 0.1 m/s": {"fast": {
        m: 1.0 for m in envelope.METRICS if m != "yaw_med"}}})  # an older result: "-" for yaw


@pytest.fixture
def chosen(monkeypatch):
    """The cells main() would run (run() replaced: nothing rendered)."""
    seen = []
    monkeypatch.setattr(envelope, "run", lambda specs, frames, use_peer, progress=None:
                        seen.extend(specs) or {})
    return seen


@pytest.mark.parametrize("argv, names", [
    (["--conditions", "pool", "--distances", "0.2,0.45", "--speeds", "0.1,0.3"],
     ["pool 0.2 m 0.1 m/s", "pool 0.2 m 0.3 m/s", "pool 0.45 m 0.1 m/s", "pool 0.45 m 0.3 m/s"]),
    (["--conditions", "relief", "--distances", "0.3", "--speed", "0.2"], ["relief 0.3 m 0.2 m/s"]),
    (["--yaw", "--conditions", "pool"], ["pool 0.3 m 0.2 m/s yaw", "pool 0.45 m 0.2 m/s yaw"]),
    (["--yaw", "--distances", "0.6", "--speeds", "0.1"],
     ["pool 0.6 m 0.1 m/s yaw", "relief 0.6 m 0.1 m/s yaw"]),
])
def test_the_command_lines_options_choose_the_cells(chosen, argv, names):
    assert envelope.main(argv + ["--no-peer"]) == 0
    assert [s.name for s in chosen] == names


def test_the_command_line_runs_the_whole_study_by_default(chosen):
    envelope.main(["--no-peer"])
    assert chosen == envelope.cells()


@pytest.mark.parametrize("argv, says", [
    (["--speeds", "0.1,fast"], "--speeds wants comma-separated numbers (e.g. 0.1,0.3), got "
                               "'0.1,fast'"),
    (["--speeds", ""], "--speeds wants comma-separated numbers"),
    (["--speeds", "0.1,-0.2"], "speed must be positive, got -0.2"),
    (["--speeds", "1.5"], "speed 1.5 m/s is beyond"),
    (["--speed", "0.1", "--speeds", "0.2"], "give --speed or --speeds, not both"),
    (["--speed", "0.1,0.2"], "--speed wants one number"),
    (["--distances", "0.2,x"], "--distances wants comma-separated numbers"),
])
def test_a_bad_option_is_one_line_naming_it(chosen, capsys, argv, says):
    with pytest.raises(SystemExit) as exit_:
        envelope.main(argv + ["--no-peer"])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and err.count("\n") == 1 and not chosen
    assert err.startswith("rovlib.studies.envelope: ") and says in err


def test_against_lists_where_the_reference_tracks_and_what_is_worse():
    def m(valid, med, p90, yaw, wrong=0.0):
        return {"valid": valid, "surge_med": med, "surge_p90": p90, "yaw_med": yaw, "wrong": wrong}
    result = {
        "a": {"fast": m(100, 1.0, 2.0, 0.5), "orbslam3 stereo": m(100, 2.0, 4.0, 1.0)},
        "b": {"fast": m(96, 3.0, 2.0, 0.5, 4.0), "orbslam3 stereo": m(100, 2.0, 4.0, 1.0)},
        "c": {"fast": m(100, 1.0, 2.0, 0.5), "orbslam3 stereo": m(40, 0.1, 0.2, 0.1)},  # lost
        "d": {"fast": m(0, np.nan, np.nan, np.nan), "orbslam3 stereo": m(100, 2.0, 4.0, 1.0)},
        "e": {"fast": m(100, 1.0, 2.0, 0.5)},  # no peer in this cell
    }
    rows = {r["cell"]: r["worse"] for r in envelope.against(result)}
    assert rows == {"a": [], "b": ["surge_med", "valid", "wrong"],
                    "d": ["surge_med", "surge_p90", "yaw_med", "valid"]}
    text = envelope.against_table(envelope.against(result))
    assert text.count("\n") == 2 + 3 - 1 and "| b | 96 | 3.00 / 2.00 | 0.50 | 100 |" in text


def test_the_page_holds_every_cell_the_comparison_and_before_after(monkeypatch, tmp_path):
    def m(valid, med):
        return {k: 0.5 for k in envelope.METRICS} | {"valid": valid, "surge_med": med}
    result = {"pool 0.2 m 0.1 m/s": {"fast": m(100, 1.0), "paper": m(100, 90.0),
                                     "orbslam3 stereo": m(100, 2.0)}}
    previous = {"pool 0.2 m 0.1 m/s": {"fast": m(80, 3.0)}}
    monkeypatch.setattr(envelope, "run", lambda specs, frames, use_peer, progress=None: result)
    (tmp_path / "old.json").write_text(json.dumps(previous))
    out = tmp_path / "page.md"
    assert envelope.main(["--no-peer", "--markdown", str(out), "--previous",
                          str(tmp_path / "old.json"), "--note", "Measured today."]) == 0
    text = out.read_text()
    assert "| pool 0.2 m 0.1 m/s | paper | 100 | 90 |" in text  # every method's row
    assert "`fast` is the worse in some error or share in 0 of 1 cells" in text
    assert "| pool 0.2 m 0.1 m/s | 80 → 100 | 3.00 → 1.00 |" in text and "Measured today." in text
    assert [p.name for p in tmp_path.iterdir()] != [] and not list(tmp_path.glob(".*partial"))


def test_a_previous_that_is_not_a_study_is_one_line(chosen, capsys, tmp_path):
    (tmp_path / "old.json").write_text("{not json")
    with pytest.raises(SystemExit):
        envelope.main(["--no-peer", "--previous", str(tmp_path / "old.json")])
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--previous" in err and "not a study's JSON" in err
