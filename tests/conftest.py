"""Every test starts with an empty result cache of its own (``rovlib.studies.cache``): a flight a test
flies is flown by it, not served from what another test or an earlier run left, and the tests
never write to the checkout's build/cache.

The markers of pyproject.toml that say what a test needs are set here, so that no test file has
to remember them: ``browser`` on tests/test_notebook_sliders_browser.py, ``peer`` on every test
that its module's ``needs_peer`` skips without .venv-peers. ``slow`` is written on the tests
themselves; notebooks/conftest.py sets ``notebook``.

The files whose tests take longest are put first (``LONGEST_FIRST``), so that the Makefile's
``-n 2 --dist loadfile --no-loadscope-reorder`` hands them out first and the short files fill in
behind them: neither worker then idles at the end while the other finishes a long file it drew
last (xdist's own order, most tests first, puts a file of one or two long tests last)."""

import pytest

BROWSER_FILE = "test_notebook_sliders_browser.py"

#: The files over about 20 s of work under ``make test``, longest first, the rest of the suite after
#: them in its own order. Written by hand from a run's per-test durations (docs/testing.md,
#: "Markers, make test-fast, durations and ruff"), as ``slow`` is; tests/test_suite_order.py checks
#: that each one exists.
LONGEST_FIRST = (
    "tests/test_orbslam3.py",  # its first test builds the peer's vocabulary in a fresh clone
    "notebooks/05_controller_tuning.ipynb",
    "tests/test_identification.py",
    "tests/test_comparison_methods.py",
    "notebooks/01_enhancement_and_detectors.ipynb",
    "notebooks/07_comparison_methods.ipynb",
    "tests/test_cache.py",
    "tests/test_outofsample.py",
    "tests/test_engine.py",
    "tests/test_cli_pipe.py",
    "tests/test_cli.py",
    "tests/test_pipeline.py",
    "tests/test_calibration.py",
    "notebooks/00_simulator.ipynb",
    "notebooks/04_velocity_estimation.ipynb",
    "tests/test_notebook_sliders_browser.py",
    "tests/test_live.py",
    "notebooks/02_stereo_calibration.ipynb",
)


def needs_the_peer(item) -> bool:
    """Whether ``item`` carries its module's ``needs_peer``, the skip without the real ORB-SLAM3."""
    needs_peer = getattr(getattr(item, "module", None), "needs_peer", None)
    return needs_peer is not None and any(mark is needs_peer.mark
                                          for mark in item.iter_markers("skipif"))


def longest_first(items) -> None:
    """``items`` sorted in place: those of ``LONGEST_FIRST``'s files first, in its order; within a
    file, and for every other file, the order of collection (a notebook's cells run in order)."""
    rank = {name: k for k, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.nodeid.split("::")[0], len(rank)))


@pytest.hookimpl(tryfirst=True)  # before -m deselects by them
def pytest_collection_modifyitems(items):
    for item in items:
        if item.path.name == BROWSER_FILE:
            item.add_marker(pytest.mark.browser)
        if needs_the_peer(item):
            item.add_marker(pytest.mark.peer)
    longest_first(items)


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
