"""Every test starts with an empty result cache of its own (``rovlib.studies.cache``): a flight a test
flies is flown by it, not served from what another test or an earlier run left, and the tests
never write to the checkout's build/cache.

The markers of pyproject.toml that say what a test needs are set here, so that no test file has
to remember them: ``browser`` on tests/test_notebook_sliders_browser.py, ``peer`` on every test
that its module's ``needs_peer`` skips without .venv-peers. ``slow`` is written on the tests
themselves; notebooks/conftest.py sets ``notebook``."""

import pytest

BROWSER_FILE = "test_notebook_sliders_browser.py"


def needs_the_peer(item) -> bool:
    """Whether ``item`` carries its module's ``needs_peer``, the skip without the real ORB-SLAM3."""
    needs_peer = getattr(getattr(item, "module", None), "needs_peer", None)
    return needs_peer is not None and any(mark is needs_peer.mark
                                          for mark in item.iter_markers("skipif"))


@pytest.hookimpl(tryfirst=True)  # before -m deselects by them
def pytest_collection_modifyitems(items):
    for item in items:
        if item.path.name == BROWSER_FILE:
            item.add_marker(pytest.mark.browser)
        if needs_the_peer(item):
            item.add_marker(pytest.mark.peer)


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
