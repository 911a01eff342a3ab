"""rovlib.studies.cache.code_version: a hash of the package's parsed code. Checked on a package
written here: what does not change what runs (a comment, a docstring, layout) keeps the version,
and every change of code (a constant, an operator, an import, a name, a module's path) changes it."""

import re
import textwrap

import pytest

from rovlib.studies import cache

BASE = '''\
"""The module's docstring."""
import math
from . import helpers

SCALE = 2.0


class Gauge:
    """A class's docstring."""

    def read(self, x):
        """A method's docstring."""
        # a comment
        if x < 0:
            raise ValueError("negative reading")
        return helpers.offset(x * SCALE + math.pi)


async def fetch(x):
    "An async function's docstring."
    return x
'''

HELPERS = '''\
def offset(x):
    return x + 1
'''

# Edits that change nothing that runs: the version must stay.
SAME = {
    "a comment added": BASE.replace("SCALE = 2.0", "SCALE = 2.0  # m per count"),
    "a comment line added": BASE.replace("class Gauge:", "# gauges\n\nclass Gauge:"),
    "the module's docstring changed": BASE.replace("The module's docstring.", "Another text."),
    "the class's docstring removed": BASE.replace('    """A class\'s docstring."""\n', ""),
    "a method's docstring rewritten": BASE.replace('"""A method\'s docstring."""',
                                                   "'''Several\n        lines.'''"),
    "an async function's docstring changed": BASE.replace("An async function's", "Some"),
    "blank lines and spacing": BASE.replace("x * SCALE + math.pi", "x*SCALE   +   math.pi")
                                   .replace("\n\n\nclass", "\n\n\n\n\nclass"),
    "an expression reflowed": BASE.replace("return helpers.offset(x * SCALE + math.pi)",
                                           "return helpers.offset(\n            x * SCALE\n"
                                           "            + math.pi)"),
    "a number spelled otherwise": BASE.replace("SCALE = 2.0", "SCALE = 2.00"),
    "quotes of a string": BASE.replace('"negative reading"', "'negative reading'"),
}

# Edits of code: the version must change.
CHANGED = {
    "a constant": BASE.replace("SCALE = 2.0", "SCALE = 2.5"),
    "an operator": BASE.replace("x * SCALE", "x / SCALE"),
    "a comparison": BASE.replace("x < 0", "x <= 0"),
    "an import": BASE.replace("import math", "import cmath as math"),
    "a relative import": BASE.replace("from . import helpers", "from .sub import helpers"),
    "a name": BASE.replace("def read(self, x)", "def value(self, x)"),
    "a string that is not a docstring": BASE.replace("negative reading", "below zero"),
    "a statement added": BASE.replace("        return helpers", "        x = abs(x)\n"
                                                              "        return helpers"),
    "a docstring turned into code": BASE.replace('"""A method\'s docstring."""',
                                                 'print("A method\'s docstring.")'),
}


def write_package(root, gauge=BASE, helpers=HELPERS, gauge_name="gauge.py"):
    root.mkdir(parents=True, exist_ok=True)
    (root / "__init__.py").write_text("")
    (root / gauge_name).write_text(gauge)
    (root / "helpers.py").write_text(helpers)
    return root


@pytest.fixture
def base_version(tmp_path):
    return cache.code_version(write_package(tmp_path / "base" / "pkg"))


def test_the_version_is_sixteen_hex_digits_as_in_the_flights_files(base_version):
    assert re.fullmatch(r"[0-9a-f]{16}", base_version)
    assert re.fullmatch(r"[0-9a-f]{16}", cache.code_version())  # rovlib's own


@pytest.mark.parametrize("edit", sorted(SAME))
def test_an_edit_that_changes_nothing_that_runs_keeps_the_version(tmp_path, base_version, edit):
    assert SAME[edit] != BASE
    compile(SAME[edit], "gauge.py", "exec")  # still Python
    assert cache.code_version(write_package(tmp_path / "edited" / "pkg", SAME[edit])) \
        == base_version


@pytest.mark.parametrize("edit", sorted(CHANGED))
def test_a_change_of_code_changes_the_version(tmp_path, base_version, edit):
    assert CHANGED[edit] != BASE
    compile(CHANGED[edit], "gauge.py", "exec")
    assert cache.code_version(write_package(tmp_path / "edited" / "pkg", CHANGED[edit])) \
        != base_version


def test_the_same_package_elsewhere_has_the_same_version(tmp_path, base_version):
    """The folder's own place is no part of the version: two checkouts of one commit agree."""
    assert cache.code_version(write_package(tmp_path / "x" / "y" / "pkg")) == base_version


def test_a_moved_or_swapped_module_changes_the_version(tmp_path, base_version):
    moved = write_package(tmp_path / "moved" / "pkg", gauge_name="meter.py")
    assert cache.code_version(moved) != base_version
    swapped = write_package(tmp_path / "swapped" / "pkg", gauge=HELPERS, helpers=BASE)
    assert cache.code_version(swapped) != base_version


def test_a_new_module_changes_the_version(tmp_path, base_version):
    package = write_package(tmp_path / "more" / "pkg")
    (package / "extra.py").write_text("LIMIT = 3\n")
    assert cache.code_version(package) != base_version


def test_a_module_that_does_not_parse_still_counts_edit_by_edit(tmp_path):
    package = write_package(tmp_path / "pkg")
    (package / "broken.py").write_text("def f(:\n    pass\n")
    first = cache.code_version(package)
    (package / "broken.py").write_text("def f(:\n    pass  # now with a comment\n")
    assert re.fullmatch(r"[0-9a-f]{16}", first) and cache.code_version(package) != first


def test_the_digest_of_a_source_ignores_layout_but_not_code():
    """``code_digest`` on sources written out here, against each other."""
    plain = cache.code_digest(b"x = 1\ny = x + 2\n")
    assert cache.code_digest(b"# header\nx = 1\n\n\ny = (x\n     + 2)  # sum\n") == plain
    assert cache.code_digest(b"x = 1\ny = x - 2\n") != plain
    assert cache.code_digest(textwrap.dedent('''\
        def f():
            """Doc."""
            return 1
        ''').encode()) == cache.code_digest(b"def f():\n    return 1\n")
