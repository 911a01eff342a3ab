"""The numbers a notebook's text states stay tied to its code: each has a literal in the notebook's
code (a ``stated`` claim, an assert, or the setting the code is given), so that a number changed in
the text without its claim, or a new one written without any, fails here; ``stated`` then checks
the literal against the run (rovlib.studies.notebook; docs/notebooks.md, "Running them is a test").

A stated number, in a markdown cell: a number with a decimal point, or followed by a unit or a
percent sign. Not one: inline code, LaTeX, and references (§2.3.5, eq. (7), Table 4, Figs 15–20,
notebook 03) and licences (CC BY 4.0). A literal mentions it when it is the number within half its last digit, in its
units or scaled as units are (``SCALES``: a percentage as a share, millimetres as metres). What no code
can mention (the paper's own numbers, a brochure's) is listed below with its reason."""

from __future__ import annotations

import ast
import json
import re
from pathlib import Path

import pytest

TOP = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((TOP / "notebooks").glob("*.ipynb"))

UNIT = r"(?:%|mm/s|mm|m/s²|m/s|m s|m|px|ms|s|°/s|°|deg/s|deg|mrad/s|cm|kn|Hz|N|µm|µg)"
NUMBER = re.compile(r"(?<![\w.,/×-])(\d+(?:\.\d+)?)(?:\s?(" + UNIT + r"))?(?![\w.]|/\d)")
REFERENCE = re.compile(r"(?:§|\b(?:eqs?\.|Eqs?\.|Tables?|Figs?\.?|notebooks?|T\d\.)\s?\(?)"
                       r"[\d.]+(?:\)?(?:\s?(?:[–,-]|and)\s?\(?[\d.]+\)?)*)")
LICENCE = re.compile(r"\bCC BY(?:-SA)? [\d.]+")
IGNORED = [re.compile(r"`[^`]*`"), re.compile(r"\$[^$]*\$"), REFERENCE, LICENCE]

# (notebook, the number as the text writes it): why no code of the notebook can mention it
NOT_THE_CODES = {
    ("00_simulator", "63 %"): "the definition of a rise time",
    ("00_simulator", "4.2 kn"): "VideoRay's brochure figure (its 2.2 m/s is stated)",
    ("04_velocity_estimation", "25 %"): "tests/test_stereo.py's setting, which the text names",
    ("05_controller_tuning", "1.25"): "the distance controller's output factor (rovlib.control.fuzzy)",
    ("05_controller_tuning", "1.75"): "the rovlib preset's distance factor (rovlib.control.preset)",
    ("05_controller_tuning", "1283.5"): "the paper's printed Table 5 entry",
    ("05_controller_tuning", "128.35"): "the paper's printed Table 5 entry, re-read",
    ("05_controller_tuning", "310 s"): "the identification mission's length (missions.scenario)",
    ("05_controller_tuning", "8.5 cm"): "the BlueROV2's thruster offset (rovlib.sim parameters)",
    ("05_controller_tuning", "0.43 s"): "the T200's lag (rovlib.control.allocation)",
    ("06_live_loop", "176 ms"): "the paper's Table 6",
    ("08_operating_envelope", "0.25 m"): "an out-of-sample cell's altitude, in its name",
}


# how a literal may be scaled to the text's number: as written, a share as a percentage (x 100),
# metres or seconds as milli- (x 1000) or micro- (x 1e6) units, millimetres as metres (x 1e-3)
SCALES = (0, 2, 3, 6, -3)


def stated_numbers(text: str) -> list[tuple[str, float, int]]:
    """The stated numbers of a markdown cell: (as written, value, decimals)."""
    for pattern in IGNORED:
        text = pattern.sub(" ", text)
    found = []
    for match in NUMBER.finditer(text):
        digits, unit = match.groups()
        if "." in digits or unit:
            written = digits + (f" {unit}" if unit and unit != "%" else " %" if unit else "")
            found.append((written.strip(), float(digits), len(digits.partition(".")[2])))
    return found


def code_literals(cells) -> set[float]:
    values = set()
    for cell in cells:
        if cell["cell_type"] == "code":
            for node in ast.walk(ast.parse("".join(cell["source"]))):
                if isinstance(node, ast.Constant) and type(node.value) in (int, float):
                    values.add(abs(float(node.value)))
    return values


def mentioned(value: float, decimals: int, literals: set[float]) -> bool:
    half = 0.5 * 10.0 ** -decimals
    return any(abs(literal * 10.0 ** k - value) <= half * (1 + 1e-9) for literal in literals
               for k in SCALES)


def test_the_form_is_what_the_docstring_says():
    text = ("ORB +38 %, 0.88 ± 0.07 and 260 px (§2.3.5, eq. (7), Tables 2–5, Figs 15–20, notebook 03); "
            "`fast` 9 methods, $Z = 0.5$, 1:1, 2/3-inch and CC BY 4.0")
    assert stated_numbers(text) == [("38 %", 38.0, 0), ("0.88", 0.88, 2), ("0.07", 0.07, 2), ("260 px", 260.0, 0)]
    assert mentioned(38, 0, {0.38}) and mentioned(0.88, 2, {0.884}) and mentioned(260, 0, {2.6e-4})
    assert not mentioned(0.88, 2, {0.89}) and not mentioned(38, 0, {0.39, 3.9})
    assert not mentioned(0.07, 2, {7})  # a figure's size is no claim: no scaling by 1/100


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_every_stated_number_has_a_literal_in_the_code(path):
    cells = json.loads(path.read_text())["cells"]
    literals = code_literals(cells)
    missing = [f"cell {index}: {written}" for index, cell in enumerate(cells) if cell["cell_type"] == "markdown"
               for written, value, decimals in stated_numbers("".join(cell["source"]))
               if (path.stem, written) not in NOT_THE_CODES and not mentioned(value, decimals, literals)]
    assert not missing, f"{path.name}: numbers of the text that no stated claim or assert mentions: {missing}"


def test_every_listed_exception_is_still_in_its_notebook():
    texts = {p.stem: [w for c in json.loads(p.read_text())["cells"] if c["cell_type"] == "markdown"
                      for w, *_ in stated_numbers("".join(c["source"]))] for p in NOTEBOOKS}
    assert [key for key in NOT_THE_CODES if key[1] not in texts.get(key[0], [])] == []


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_no_claim_is_written_twice(path):
    # a dict literal with a repeated key keeps the last: the first claim would never be checked
    # (ruff, which would say so, does not lint the notebooks)
    for index, cell in enumerate(json.loads(path.read_text())["cells"]):
        if cell["cell_type"] == "code":
            for node in ast.walk(ast.parse("".join(cell["source"]))):
                if isinstance(node, ast.Dict):
                    keys = [k.value for k in node.keys if isinstance(k, ast.Constant)]
                    assert len(keys) == len(set(keys)), f"{path.name} cell {index}: a key repeated in {keys}"
