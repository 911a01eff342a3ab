"""The design document the code cites is in the repository and has the sections it is cited for.

Code, tests and notebooks justify errata, frames and assumptions by citations such as
``docs/design.md, § Errata``; every section so named must be a ``## `` heading of docs/design.md,
and nothing may cite the private planning note (upper-case DESIGN and .md) that users do not have.
"""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "design.md"
SKIP_DIRS = {".git", ".venv", ".venv-peers", "build", "__pycache__", ".ipynb_checkpoints",
             ".pytest_cache"}
SUFFIXES = {".py", ".md", ".ipynb", ".toml", ".yml", ".yaml", ".txt", ".cfg", ".lock", ".csv"}
# a section's name runs to the first punctuation; an apostrophe inside a word (§ The vehicle's
# model) is part of it, one that closes a quotation is not
CITATION = re.compile(r"docs/design\.md,?\s*§\s*((?:[^§.,;:()`'\"\\\n]|'(?=\w))+)")
PRIVATE_NOTE = "DESIGN" + ".md"  # spelt apart so that this file does not cite it


def project_files():
    for path in sorted(ROOT.rglob("*")):
        if any(part in SKIP_DIRS for part in path.relative_to(ROOT).parts):
            continue
        if path.is_file() and (path.suffix in SUFFIXES or path.name == "Makefile"):
            yield path


def sections() -> set[str]:
    return {line[3:].strip() for line in DOC.read_text().splitlines() if line.startswith("## ")}


def citations() -> list[tuple[str, str]]:
    found = []
    for path in project_files():
        text = path.read_text(errors="replace")
        for match in CITATION.finditer(text):
            found.append((str(path.relative_to(ROOT)), match.group(1).strip()))
    return found


def test_the_design_document_is_in_the_repository_and_the_readme_points_to_it():
    assert DOC.is_file()
    assert "docs/design.md" in (ROOT / "README.md").read_text()


def test_every_cited_section_exists():
    cited = citations()
    assert len({path for path, _ in cited}) >= 10  # the code does cite it, widely
    missing = sorted({(path, name) for path, name in cited if name not in sections()})
    assert not missing, f"sections cited but not in docs/design.md ({sorted(sections())}): {missing}"


def test_the_sections_the_code_relies_on_are_there():
    assert {"Frames", "Errata", "Camera", "Tables", "Simulator", "Methods"} <= sections()


def test_nothing_cites_the_private_planning_note():
    citing = [str(path.relative_to(ROOT)) for path in project_files()
              if PRIVATE_NOTE in path.read_text(errors="replace")]
    assert not citing, f"{PRIVATE_NOTE} is not in the repository, but is cited by {citing}"


@pytest.mark.parametrize("text, name", [
    ("see docs/design.md, § Errata) and more", "Errata"),
    ("docs/design.md § Frames: body", "Frames"),
    ("docs/design.md,\n§ Camera.", "Camera"),
    ("(docs/design.md § The vehicle's model). More", "The vehicle's model"),
    ("'see docs/design.md § Frames'", "Frames"),
])
def test_the_citation_pattern(text, name):
    assert CITATION.search(text).group(1).strip() == name
