"""rovlib.studies.notebook: the set-up switch and the check of numbers stated in a notebook's prose."""

import pytest

from rovlib.studies import notebook
from rovlib.core.errors import RovlibError


def test_quick_mode_follows_the_environment(monkeypatch):
    monkeypatch.setenv("ROVLIB_QUICK", "1")
    assert not notebook.setup().full
    monkeypatch.setenv("ROVLIB_QUICK", "0")
    assert notebook.setup().full


def test_stated_checks_tolerances_ranges_and_equality(capsys):
    claims = {"gain": (0.384, 0.38, 0.005), "count": (450, (400, 500)), "exception": ("harris", "harris"),
              "methods": (8, 8)}
    notebook.stated(claims)
    out = capsys.readouterr().out
    assert "0.38 ± 0.005" in out and "400 to 500" in out and out.count(" ok") == 4


def test_stated_names_every_wrong_claim_and_enforces_only_when_asked(capsys):
    claims = {"gain": (0.40, 0.38, 0.005), "count": (501, (400, 500)), "fine": (3, 3), "name": ("fast", "harris")}
    with pytest.raises(AssertionError, match="gain; count; name"):
        notebook.stated(claims)
    notebook.stated(claims, enforce=False)  # a reduced run: printed, not raised
    out = capsys.readouterr().out
    assert out.count("DIFFERS") == 6 and out.count("DIFFERS, not checked") == 3 and out.count("ok, not checked") == 1
    assert [line.split()[0] for line in out.splitlines() if "DIFFERS" in line] == ["gain", "count", "name"] * 2


def test_claims_that_hold_at_any_size_are_checked_in_a_reduced_run(capsys):
    claims = {"from results": (0.88, 0.88, 0.005), "calibration": (0.2, 0.1, 0.03), "full only": (7, (0, 1))}
    with pytest.raises(AssertionError, match="the text states numbers this run does not give: calibration$"):
        notebook.stated(claims, enforce=False, any_size={"from results", "calibration"})
    notebook.stated(claims, enforce=False, any_size=["from results"])  # only the full-size claims differ: no raise
    out = capsys.readouterr().out
    checked = [line.split()[0] for line in out.splitlines() if line.endswith((" ok", " DIFFERS"))]
    assert checked == ["from", "calibration", "from"]  # the any-size claims, each time
    assert out.count("not checked") == 5  # "full only" in both calls, "calibration" in the second, two footnotes
    with pytest.raises(AssertionError, match="full only"):
        notebook.stated(claims, enforce=True, any_size=["from results"])  # full size: every claim


def test_any_size_must_name_claims(capsys):
    with pytest.raises(RovlibError, match="any_size names no claim: calibartion"):
        notebook.stated({"calibration": (0.1, 0.1, 0.03)}, enforce=False, any_size=["calibartion"])
    assert capsys.readouterr().out == ""  # refused before any line is printed


def test_seeds_follow_the_environment_and_refuse_nonsense(monkeypatch):
    monkeypatch.delenv("ROVLIB_SEEDS", raising=False)
    assert notebook.seeds(5) == 5
    monkeypatch.setenv("ROVLIB_SEEDS", " 2 ")
    assert notebook.seeds(5) == 2
    for bad in ("0", "-1", "two", "1.5"):
        monkeypatch.setenv("ROVLIB_SEEDS", bad)
        with pytest.raises(RovlibError, match=f"ROVLIB_SEEDS must be a whole number.*{bad!r}"):
            notebook.seeds(5)
