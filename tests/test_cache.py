"""The result cache (rovlib.studies.cache) and the flights file: a flight is served again only to a flight
that would fly exactly as it did, by the same code; anything else is flown. Flights are counted by
wrapping ``campaigns._fly`` (one process: ``n_jobs=1`` runs in this one)."""

import csv
import shutil

import pytest

from rovlib.live import loop, loop_settings, scoring
from rovlib.studies import cache, campaigns
from rovlib.control import missions
from rovlib.cli import main

DURATION = 1.0  # s: five loops, enough to have a row and a log


@pytest.fixture
def flown(monkeypatch):
    """The flights actually flown, in order, by the campaigns of a test."""
    flights = []
    fly = campaigns._fly

    def counting(flight, settings):
        flights.append((flight, settings.controller, dict(settings.gains)))
        return fly(flight, settings)

    monkeypatch.setattr(campaigns, "_fly", counting)
    return flights


def run(tables=(5,), seeds=1, **options):
    """Table 5 is one flight a seed (its three rows share it)."""
    return campaigns.campaign(tables, ("stereo-fast",), seeds, DURATION, **options)


def test_a_second_identical_campaign_flies_nothing_and_serves_the_same(flown):
    logs = {}
    rows, flights = run(seeds=2, logs=logs)
    assert len(flown) == 2 and len(logs) == 3  # seed 0's log for each of the three rows
    again_logs = {}
    again, again_flights = run(seeds=2, logs=again_logs)
    assert len(flown) == 2  # nothing flown: every flight and seed 0's log from the cache
    assert again == rows and again_flights == flights
    assert {k: list(v["distance_m"]) for k, v in again_logs.items()} == \
        {k: list(v["distance_m"]) for k, v in logs.items()}
    assert cache.info(cache.code_version())["this_code"] == 2


@pytest.mark.slow
def test_a_changed_preset_gain_or_seed_count_flies_only_what_it_touches(flown):
    paper = loop_settings.LoopSettings()
    rovlib_preset = loop_settings.LoopSettings(controller="rovlib")
    other_gain = loop_settings.LoopSettings(controller="rovlib", gains={"surge_ki": 0.3})
    base, _ = run(settings=paper)
    assert len(flown) == 1
    preset, _ = run(settings=rovlib_preset)
    assert len(flown) == 2 and flown[1][1] == "rovlib"
    assert [r["iae"] for r in preset] != [r["iae"] for r in base]  # not served the paper's
    gain, _ = run(settings=other_gain)
    assert len(flown) == 3 and flown[2][2] == {"surge_ki": 0.3}
    assert [r["iae"] for r in gain] != [r["iae"] for r in preset]
    run(seeds=2, settings=paper)  # one more seed: only its flight
    assert len(flown) == 4 and flown[3][0].seed == 1
    run(tables=(5, 4), settings=paper)  # one more table: only its four
    assert len(flown) == 8 and {f.scenario for f, _, _ in flown[4:]} == \
        {"variable-distance", "constant-heading"}  # constant distance is that flight
    for settings in (paper, rovlib_preset, other_gain):  # all of it is kept
        run(settings=settings)
    run(tables=(5, 4), seeds=1, settings=paper)
    run(seeds=2, settings=paper)
    assert len(flown) == 8


@pytest.mark.slow
def test_a_result_of_other_code_is_never_served(flown, monkeypatch):
    run()
    code = cache.code_version()
    monkeypatch.setattr(cache, "code_version", lambda: "0" * 16)
    run()
    assert len(flown) == 2  # other code: flown again
    # an entry of one code copied under another code's name is not served either: the entry
    # holds the whole description it was flown for
    flight = campaigns.Flight("combined", 0.2, "stereo-fast", 0, DURATION)
    ours = campaigns.flight_description(flight, loop_settings.LoopSettings(), code)
    theirs = {**ours, "code": "1" * 16}
    shutil.copy(cache.path_of(ours), cache.path_of(theirs))
    assert cache.load(ours) is not None and cache.load(theirs) is None


@pytest.mark.slow
def test_a_torn_or_corrupt_entry_is_flown_again_not_crashed_on(flown):
    run(seeds=4)
    entries = cache.entries()
    assert len(entries) == 4
    entries[0].write_bytes(entries[0].read_bytes()[:len(entries[0].read_bytes()) // 2])  # torn
    entries[1].write_bytes(b"not an npz at all")
    entries[2].write_bytes(b"")
    with pytest.warns(cache.CorruptEntryWarning) as said:
        run(seeds=4)
    assert all(any(f"entry {e} cannot be read" in str(w.message) for w in said)
               for e in entries[:3])  # each bad one named
    assert len(flown) == 7  # the three bad ones flown again, and rewritten
    run(seeds=4)
    assert len(flown) == 7
    assert not list(cache.folder().rglob("*.partial.npz"))  # nothing half-written left


@pytest.mark.slow
def test_the_flights_file_serves_only_flights_flown_with_the_same_settings(flown, tmp_path,
                                                                        monkeypatch):
    """The bug the cache fixes: a flights file's rows are keyed by scenario, speed, column,
    seed, duration and code, not by the settings; a campaign of other settings on the same file
    must not be served them."""
    monkeypatch.setenv("ROVLIB_CACHE", "off")
    path = tmp_path / "flights.csv"
    paper, _ = run(seeds=2, flights_path=path)
    assert len(flown) == 2
    rovlib_preset, _ = run(seeds=2, flights_path=path,
                           settings=loop_settings.LoopSettings(controller="rovlib"))
    assert len(flown) == 4 and [r["iae"] for r in rovlib_preset] != [r["iae"] for r in paper]
    again, _ = run(seeds=2, flights_path=path)  # the paper's preset again: resumed from the file
    assert len(flown) == 4
    assert [r["iae"] for r in again] == pytest.approx([r["iae"] for r in paper], rel=1e-8)
    with open(path, newline="") as file:
        assert len(list(csv.DictReader(file))) == 4  # each flight once, in the file's format
    assert path.read_text().splitlines()[0].split(",") == list(campaigns.FLIGHT_COLUMNS)


@pytest.mark.slow
def test_a_killed_campaign_resumes_without_the_cache(flown, tmp_path, monkeypatch):
    monkeypatch.setenv("ROVLIB_CACHE", "off")
    path = tmp_path / "flights.csv"
    run(seeds=3, flights_path=path)
    assert len(flown) == 3
    kept = path.read_text().splitlines()[:-1]  # killed mid-write: a torn line, a flight lost
    path.write_text("\n".join(kept) + "\n" + kept[-1][:20])
    keys = campaigns._keys_file(path)
    keys.write_text(keys.read_text() + '{"line": 4')  # and a torn line beside it
    run(seeds=3, flights_path=path)
    assert len(flown) == 4 and flown[-1][0].seed == 2  # only the lost one
    rows, flights = run(seeds=3, flights_path=path)
    assert len(flown) == 4 and len(flights) == 3


@pytest.mark.slow
def test_where_the_cache_lives_and_how_it_is_turned_off(flown, monkeypatch, tmp_path):
    monkeypatch.delenv("ROVLIB_CACHE")
    assert cache.folder() == cache.TOP / "build" / "cache"  # a source checkout's build/
    monkeypatch.setenv("ROVLIB_CACHE", "off")
    assert cache.folder() is None
    run()
    run()
    assert len(flown) == 2  # no cache: flown each time
    monkeypatch.setenv("ROVLIB_CACHE", str(tmp_path / "elsewhere"))
    run()
    assert len(list((tmp_path / "elsewhere" / "flights").glob("*.npz"))) == 1


@pytest.mark.slow
def test_the_cache_command(flown, capsys, monkeypatch):
    run()
    assert main(["cache", "info"]) == 0
    out = capsys.readouterr().out
    assert "1 flights" in out and f"1 of this code ({cache.code_version()})" in out
    monkeypatch.setattr(cache, "code_version", lambda: "0" * 16)
    assert main(["cache", "clear", "--other-code"]) == 0
    assert "removed 1 entries of other code" in capsys.readouterr().out
    assert cache.entries() == []
    run()
    assert main(["cache", "clear"]) == 0 and cache.entries() == []
    assert main(["cache", "info", "--other-code"]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_a_description_that_json_cannot_say_exactly_is_refused():
    with pytest.raises(TypeError, match="cannot key"):
        cache.digest({"settings": object()})
    with pytest.raises(ValueError):
        cache.digest({"speed": float("nan")})
    # floats are kept exactly, and a tuple is its list
    assert cache.digest({"a": (0.1, 2)}) == cache.digest({"a": [0.1, 2]})
    assert cache.digest({"a": 0.1}) != cache.digest({"a": 0.1 + 1e-17 * 10})


def test_a_flight_flown_by_other_code_or_libraries_is_refused_not_kept(monkeypatch, tmp_path):
    """A worker of a cluster may run another rovlib, or another OpenCV: what it flew is not this
    code's result, so the campaign stops in one line and keeps nothing of it."""
    task = campaigns._task
    path = tmp_path / "flights.csv"
    for change in ({"code": "0" * 16},
                   {"environment": {**cache.environment_version(), "numpy": "1.0"}}):
        def elsewhere(flight, settings, change=change):
            flight, log, versions = task(flight, settings)
            return flight, log, {**versions, **change}

        monkeypatch.setattr(campaigns, "_task", elsewhere)
        with pytest.raises(campaigns.RovlibError, match="install the same rovlib"):
            run(flights_path=path)
        assert cache.entries() == [] and len(campaigns._read_flights(
            path, cache.code_version())) == 0


def test_the_scenarios_said_to_share_a_flight_ask_for_the_same_setpoints_all_along():
    for name, same in missions.SAME_FLIGHT.items():
        for speed in (0.1, 0.2):
            a, b = missions.scenario(name, speed), missions.scenario(same, speed)
            assert a.duration_s == b.duration_s
            for t in [k * 0.1 for k in range(int(a.duration_s * 10) + 20)]:
                assert a.setpoints(t) == b.setpoints(t), (name, speed, t)


@pytest.mark.slow
def test_the_constant_rows_are_flown_once_and_score_as_each_flown_on_its_own(flown):
    rows, flights = campaigns.campaign((2, 3, 4), ("stereo-fast",), 1, DURATION)
    assert len(rows) == 12
    # two variable flights a table and one constant flight a speed, not two a table
    assert sorted((f.scenario, f.speed) for f, _, _ in flown if "constant" in f.scenario) == \
        [("constant-heading", 0.1), ("constant-heading", 0.2)]
    assert len(flown) == 8
    for name, quantity in (("constant-heading", "heading"), ("constant-surge", "surge"),
                           ("constant-distance", "distance")):
        # the truth: the scenario flown on its own, by the loop, outside any campaign
        alone = campaigns.Flight(name, 0.2, "stereo-fast", 0, DURATION)
        log = loop.run(missions.scenario(name, 0.2), DURATION,
                       campaigns.flight_settings(alone, loop_settings.LoopSettings()))
        row = next(f for f in flights if f["scenario"] == missions.flown_as(name)
                   and f["speed_m_s"] == 0.2)
        assert row[f"iae_{quantity}"] == scoring.iae(log, quantity)
