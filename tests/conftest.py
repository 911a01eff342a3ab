"""Every test starts with an empty result cache of its own (``rovlib.cache``): a flight a test
flies is flown by it, not served from what another test or an earlier run left, and the tests
never write to the checkout's build/cache."""

import pytest


@pytest.fixture(autouse=True)
def own_result_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("ROVLIB_CACHE", str(tmp_path_factory.mktemp("result-cache")))


@pytest.fixture
def refused(capsys):
    """``refused(args)``: run ``rovlib ARGS``, check it fails as a user's mistake must (exit 2, one
    line ``rovlib: error: ...`` on stderr, no traceback) and return that line."""
    from rovlib.cli import main

    def run(args):
        assert main(args) == 2
        captured = capsys.readouterr()
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("rovlib: error:"), captured.err
        return lines[0]

    return run
