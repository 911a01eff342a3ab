"""results/campaign.py: the campaign flown step by step, each step resumable, its time added up
over every invocation, and nothing published until every step is complete."""

import csv
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from test_results_publish import ROOT, results_script


@pytest.fixture
def campaign(monkeypatch):
    module = results_script("campaign")
    # one column of the rovlib step, so that a test flies 9 short flights, not 54
    monkeypatch.setitem(module.STEPS, "rovlib", ("stereo-fast", "flights.csv", "seeds", "jobs"))
    return module


@pytest.mark.slow
def test_a_step_flies_its_flights_once_and_adds_up_its_time(campaign, tmp_path, capsys):
    argv = ["--only", "rovlib", "--seeds", "1", "--duration", "0.4", "--folder", str(tmp_path),
            "--no-publish"]
    assert campaign.main(argv) == 0
    with open(tmp_path / "flights.csv", newline="") as f:
        first = list(csv.DictReader(f))
    # every flight of Tables 2-5 once (the constant rows of a speed are one flight), this column
    assert len(first) == 9 and {r["column"] for r in first} == {"stereo-fast"}
    times = json.loads((tmp_path / "times.json").read_text())["rovlib"]
    assert times["invocations"] == 1 and times["wall_s"] > 0 and times["cpu_s"] > 0
    assert times["jobs"] == [2]  # --jobs' default: the flights flown side by side
    assert "not published" in capsys.readouterr().out
    # the same command again: nothing is flown again, the flights file is as it was
    assert campaign.main(argv) == 0
    with open(tmp_path / "flights.csv", newline="") as f:
        assert list(csv.DictReader(f)) == first
    again = json.loads((tmp_path / "times.json").read_text())["rovlib"]
    assert again["invocations"] == 2 and again["wall_s"] > times["wall_s"]


def test_an_unknown_step_or_a_seedless_campaign_is_one_line(campaign, tmp_path, capsys):
    for argv in (["--only", "rovlib,bogus"], ["--seeds", "0"]):
        with pytest.raises(SystemExit) as stopped:
            campaign.main([*argv, "--folder", str(tmp_path)])
        assert stopped.value.code == 2
    err = capsys.readouterr().err
    assert "unknown step bogus" in err and "must be at least 1" in err
    assert not (tmp_path / "times.json").exists()  # nothing was flown or written


def test_an_invocation_killed_with_its_session_still_counts_to_its_last_beat(tmp_path):
    # a step that burns CPU in a grandchild, its campaign process killed (SIGKILL, as a session's
    # end does) after a few beats: the next campaign adds the last beat to the totals
    times = tmp_path / "times.json"
    burn = [sys.executable, "-c", "import time\nt = time.process_time()\n"
            "while time.process_time() - t < 30: pass"]
    driver = (f"import sys; sys.path.insert(0, {str(ROOT / 'results')!r}); import campaign; "
              f"campaign.timed_call('rovlib', {burn!r}, __import__('pathlib').Path({str(times)!r}), "
              f"beat_s=0.2)")
    process = subprocess.Popen([sys.executable, "-c", driver], start_new_session=True,
                               stdout=subprocess.DEVNULL)
    in_flight = tmp_path / "times.in-flight.json"
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            time.sleep(0.2)
            if in_flight.exists() and json.loads(in_flight.read_text())["wall_s"] > 1.5:
                break
    finally:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait(timeout=10)
    beat = json.loads(in_flight.read_text())
    assert not times.exists()  # the killed invocation never reached its own add_time
    # the grandchild burnt CPU all along: its time is read from the live process tree
    assert beat["step"] == "rovlib" and beat["wall_s"] > 1.5 and beat["cpu_s"] > 0.25 * 1.5
    campaign = results_script("campaign")
    campaign.fold_killed(times)
    spent = json.loads(times.read_text())["rovlib"]
    assert spent == {"wall_s": beat["wall_s"], "cpu_s": beat["cpu_s"], "invocations": 1,
                     "killed": 1}
    assert not in_flight.exists()
    campaign.fold_killed(times)  # nothing more to fold: the totals stay
    assert json.loads(times.read_text())["rovlib"] == spent


def test_the_page_says_how_many_flights_each_step_flew_at_a_time(tmp_path):
    campaign, peers = results_script("campaign"), results_script("peers")
    times = tmp_path / "times.json"
    campaign.add_time(times, "rovlib", 10.0, 19.0, jobs=2)
    campaign.add_time(times, "orbslam3-mono", 5.0, 6.0, jobs=1)
    campaign.add_time(times, "orbslam3-mono", 3.0, 5.0, jobs=2)  # resumed with another --peer-jobs
    campaign.add_time(times, "orbslam3-stereo", 1.0, 1.5)  # an older beat: no jobs recorded
    spent = json.loads(times.read_text())
    assert spent["orbslam3-mono"]["jobs"] == [1, 2] and "jobs" not in spent["orbslam3-stereo"]
    (tmp_path / "campaign.json").write_text(json.dumps({"times": spent}))
    said = peers.flown_at_a_time(tmp_path)
    assert said.startswith("Flights flown side by side: rovlib's columns 2 at a time, "
                           "the monocular set-ups 1 or 2 at a time.")
    assert "compares only columns flown alike" in said  # they were not
    spent["orbslam3-mono"]["jobs"] = [2]
    (tmp_path / "campaign.json").write_text(json.dumps({"times": spent}))
    assert "compares only" not in peers.flown_at_a_time(tmp_path)  # now they were
    (tmp_path / "campaign.json").write_text(json.dumps({"times": {"rovlib": {"wall_s": 1.0}}}))
    said = peers.flown_at_a_time(tmp_path)
    assert "not recorded in campaign.json" in said and "compares only" in said


def test_a_write_that_fails_keeps_the_old_file_and_leaves_nothing_beside_it(tmp_path):

    sys.path.insert(0, str(ROOT / "benchmarks"))
    import benchmark_cli  # what every benchmark script writes through
    campaign = results_script("campaign")
    for name, write, unwritable in (("times.json", campaign.write_json, {"t": object()}),
                                    ("hull_transfer.md", benchmark_cli.write_atomic, b"not text")):
        path = tmp_path / name
        path.write_text("old\n")
        with pytest.raises(TypeError):
            write(path, unwritable)
        assert path.read_text() == "old\n" and sorted(tmp_path.iterdir()) == [path]
        path.unlink()
