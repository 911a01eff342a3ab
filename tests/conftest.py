"""Every test starts with an empty result cache of its own (``rovlib.cache``): a flight a test
flies is flown by it, not served from what another test or an earlier run left, and the tests
never write to the checkout's build/cache."""

import pytest


@pytest.fixture(autouse=True)
def own_result_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("ROVLIB_CACHE", str(tmp_path_factory.mktemp("result-cache")))
