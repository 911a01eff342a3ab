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
    assert out.count("DIFFERS") == 6 and "not checked" in out
    assert [line.split()[0] for line in out.splitlines() if line.endswith("DIFFERS")] == ["gain", "count", "name"] * 2


def test_seeds_follow_the_environment_and_refuse_nonsense(monkeypatch):
    monkeypatch.delenv("ROVLIB_SEEDS", raising=False)
    assert notebook.seeds(5) == 5
    monkeypatch.setenv("ROVLIB_SEEDS", " 2 ")
    assert notebook.seeds(5) == 2
    for bad in ("0", "-1", "two", "1.5"):
        monkeypatch.setenv("ROVLIB_SEEDS", bad)
        with pytest.raises(RovlibError, match=f"ROVLIB_SEEDS must be a whole number.*{bad!r}"):
            notebook.seeds(5)
