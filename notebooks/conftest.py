"""nbval's items, a cell of a notebook each, get the ``notebook`` marker (pyproject.toml), so
that ``-m "not notebook"`` leaves the notebooks out (make test-fast)."""

from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent


@pytest.hookimpl(tryfirst=True)  # before -m deselects by it
def pytest_collection_modifyitems(items):
    for item in items:
        if item.path.suffix == ".ipynb" and item.path.resolve().parent == HERE:
            item.add_marker(pytest.mark.notebook)
