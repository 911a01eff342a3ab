"""The order tests/conftest.py hands the files to pytest-xdist in (``LONGEST_FIRST``)."""

import importlib.util
from pathlib import Path
from types import SimpleNamespace

ROOT = Path(__file__).resolve().parents[1]
# by its path: "import conftest" may find notebooks/conftest.py, whichever pytest loaded last
_spec = importlib.util.spec_from_file_location("tests_conftest", ROOT / "tests" / "conftest.py")
conftest = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(conftest)


def test_every_file_named_longest_first_exists_once():
    assert len(set(conftest.LONGEST_FIRST)) == len(conftest.LONGEST_FIRST)
    missing = [name for name in conftest.LONGEST_FIRST if not (ROOT / name).is_file()]
    assert not missing, f"LONGEST_FIRST names files that are not there: {missing}"


def test_the_long_files_come_first_and_each_file_keeps_its_order():
    first, second = conftest.LONGEST_FIRST[:2]
    ids = ["tests/test_a.py::one", "tests/test_a.py::two", f"{second}::x", "tests/test_b.py::one",
           f"{first}::Cell 0", f"{first}::Cell 1", f"{second}::y"]
    items = [SimpleNamespace(nodeid=i) for i in ids]
    conftest.longest_first(items)
    assert [i.nodeid for i in items] == [
        f"{first}::Cell 0", f"{first}::Cell 1", f"{second}::x", f"{second}::y",
        "tests/test_a.py::one", "tests/test_a.py::two", "tests/test_b.py::one"]
