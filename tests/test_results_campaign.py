"""results/campaign.py: the campaign flown step by step, each step resumable, its time added up
over every invocation, and nothing published until every step is complete."""

import csv
import json

import pytest

from test_results_publish import results_script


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
