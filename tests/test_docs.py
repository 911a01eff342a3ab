"""The README and docs/ stay true: the README is short, its headline block and docs/cli.md are what
their scripts write now (so neither can drift from results/ or from the argument parser), every
relative link resolves, and the documentation names every command and every module."""

import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = [README] + sorted((ROOT / "docs").glob("*.md")) + sorted((ROOT / "results").glob("*.md"))
README_LIMIT = 12_000  # characters: one or two screens


def script(path: Path):
    """A script (results/headline.py, docs/cli_reference.py), loaded by its path."""
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def headline():
    return script(ROOT / "results" / "headline.py")


@pytest.fixture(scope="module")
def cli_reference():
    return script(ROOT / "docs" / "cli_reference.py")


def test_the_readme_is_one_or_two_screens():
    size = len(README.read_text())
    assert size <= README_LIMIT, (
        f"README.md is {size} characters, over {README_LIMIT}: move detail to docs/ and link it")


def test_the_readme_headline_block_is_what_the_results_give(headline):
    assert headline.block(README) == headline.markdown(), (
        "README.md's results block differs from results/: run python results/headline.py")


def test_the_cli_reference_is_what_the_parser_gives(cli_reference):
    assert (ROOT / "docs" / "cli.md").read_text() == cli_reference.page(), (
        "docs/cli.md differs from rovlib.cli's parser: run python docs/cli_reference.py")


def test_the_cli_reference_has_every_command_and_option(cli_reference):
    from rovlib.cli import _build_parser

    page = cli_reference.page()
    for name, _, sub in cli_reference._commands(_build_parser()):
        assert f"## rovlib {name}" in page
        for action in sub._actions:
            for option in action.option_strings:
                if option not in ("-h", "--help"):
                    assert f"`{option}" in page, f"rovlib {name} {option}"


def test_the_readme_names_every_command(cli_reference):
    from rovlib.cli import _build_parser

    text = README.read_text()
    missing = [name for name, _, _ in cli_reference._commands(_build_parser())
               if f"`rovlib {name}`" not in text]
    assert not missing, f"README.md's command list lacks {missing} (one line each, docs/cli.md has the rest)"


def test_the_headline_script_refuses_a_readme_without_its_markers(headline, tmp_path):
    page = tmp_path / "README.md"
    page.write_text("no markers\n")
    with pytest.raises(SystemExit, match="results:begin"):
        headline.main(["--readme", str(page)])
    assert page.read_text() == "no markers\n"
    page.write_text(f"head\n{headline.BEGIN}\nstale\n{headline.END}\ntail\n")
    assert headline.main(["--readme", str(page), "--check"]) == 1
    assert headline.main(["--readme", str(page)]) == 0
    text = page.read_text()
    assert text.startswith("head\n") and text.endswith("tail\n") and "stale" not in text
    assert headline.main(["--readme", str(page), "--check"]) == 0


def test_the_headline_numbers_are_the_results_files(headline):
    import json

    text = headline.markdown()
    test = json.loads((ROOT / "results" / "outofsample_test.json").read_text())
    cell = test["pool 0.45 m 0.2 m/s"]["fast"]["surge_med"]
    assert f"| pool 0.45 m 0.2 m/s | {headline._interval(cell)} · " in text
    bench = json.loads((ROOT / "results" / "bench_peer_survey.json").read_text())
    assert f"{bench['rovlib fast']['wall_ms']['median']:.0f} / " in text


@pytest.fixture(scope="module")
def benches():
    return script(ROOT / "results" / "benches.py")


def test_the_results_benchmark_blocks_are_what_the_benchmark_files_give(benches):
    page = ROOT / "results" / "README.md"
    section = script(ROOT / "results" / "publish.py").section  # the marker reader benches.py uses
    for begin, end, body in benches.sections():
        assert section(page, begin, end) == body(), (
            f"results/README.md's {begin} block differs from its files: run python results/benches.py")


def test_the_benchmark_blocks_quote_the_files_numbers(benches):
    import json

    peer = json.loads((ROOT / "results" / "bench_peer_variable_distance.json").read_text())
    paper = peer["rovlib paper"]
    text = benches.peer_markdown()
    row = (f"| {paper['valid_share']:.0%} / {paper['distance_valid_share']:.0%} | "
           f"{paper['error_median']['v'] * 1e3:.1f}/{paper['error_p90']['v'] * 1e3:.1f} |")
    assert row in text and f"code `{peer['code']}`" in text
    loop = json.loads((ROOT / "results" / "bench.json").read_text())
    assert f"{loop['fast']['loop_ms']['median']:.2f} ms for `fast`" in benches.loop_markdown()


def test_the_benches_script_leaves_a_page_without_its_markers_as_it_was(benches, tmp_path):
    page = tmp_path / "README.md"
    page.write_text("no markers\n")
    with pytest.raises(SystemExit, match="peer-bench:begin"):
        benches.main(["--readme", str(page)])
    assert page.read_text() == "no markers\n" and list(tmp_path.iterdir()) == [page]
    blocks = "".join(f"{b}\nstale\n{e}\n" for b, e, _ in benches.sections())
    page.write_text(f"head\n{blocks}tail\n")
    assert benches.main(["--readme", str(page), "--check"]) == 1
    assert benches.main(["--readme", str(page)]) == 0
    text = page.read_text()
    assert text.startswith("head\n") and text.endswith("tail\n") and "stale" not in text
    assert benches.main(["--readme", str(page), "--check"]) == 0


# --- links -------------------------------------------------------------------------------------

FENCE = re.compile(r"^(```|~~~).*?^\1", re.S | re.M)
CODE = re.compile(r"`[^`\n]*`")
LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
IMG = re.compile(r"<img\s[^>]*src=[\"']([^\"']+)[\"']", re.I)


def prose(text: str) -> str:
    """The text with code blocks and code spans removed: a link is only a link outside them."""
    return CODE.sub("", FENCE.sub("", text))


def links(text: str) -> list[str]:
    body = prose(text)
    return LINK.findall(body) + IMG.findall(body)


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: its text lower-cased, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link's text only
    text = text.replace("`", "").strip().lower()
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(page: Path) -> set[str]:
    found, seen = set(), {}
    for line in FENCE.sub("", page.read_text()).splitlines():
        match = re.match(r"#{1,6}\s+(.*?)\s*#*\s*$", line)
        if match:
            base = slug(match.group(1))
            count = seen.get(base, 0)
            seen[base] = count + 1
            found.add(base if count == 0 else f"{base}-{count}")
    return found


def shown(path: Path) -> str:
    return str(path.relative_to(ROOT)) if ROOT in path.parents else str(path)


def broken_links(page: Path) -> list[str]:
    broken = []
    for target in links(page.read_text()):
        if re.match(r"[a-z][a-z0-9+.-]*:", target, re.I):  # https:, mailto: ...
            continue
        path, _, anchor = target.partition("#")
        resolved = (page.parent / path).resolve() if path else page
        if not resolved.exists():
            broken.append(f"{target} (no {shown(resolved)})")
        elif anchor and resolved.suffix == ".md" and anchor not in anchors(resolved):
            broken.append(f"{target} (no heading #{anchor} in {shown(resolved)})")
    return broken


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(page):
    broken = broken_links(page)
    assert not broken, f"{page.relative_to(ROOT)}: {broken}"


def test_the_readme_and_docs_do_link(tmp_path):
    assert len(links(README.read_text())) >= 10
    assert "docs/cli.md" in links(README.read_text())
    # the checker itself: a missing file, a missing heading, code and external links left alone
    (tmp_path / "a.md").write_text("# A title\n\n## The `x` command: y\n")
    page = tmp_path / "b.md"
    page.write_text("[ok](a.md) [ok](a.md#the-x-command-y) [ok](#local) ![img](a.md)\n"
                    "[no](missing.md) [no](a.md#nothing) <img src=\"gone.png\">\n"
                    "`[code](not-a-link.md)` [web](https://example.org/x)\n\n"
                    "```\n[fenced](not-a-link-either.md)\n```\n\n## Local\n")
    assert [b.split(" ")[0] for b in broken_links(page)] == ["missing.md", "a.md#nothing", "gone.png"]


# --- what the docs must name ---------------------------------------------------------------------

def test_the_architecture_page_names_every_module():
    page = (ROOT / "docs" / "architecture.md").read_text()
    modules = sorted(".".join(("rovlib",) + path.relative_to(ROOT / "rovlib").with_suffix("").parts)
                     for path in (ROOT / "rovlib").rglob("*.py")
                     if path.stem not in ("__init__", "__main__"))
    missing = [m for m in modules if f"`{m}`" not in page]
    assert not missing, f"docs/architecture.md has no row for {missing}: add one to its stage's table"


def test_the_moved_sections_have_their_pages():
    """What the README used to hold in full is in docs/, and the README links each page."""
    text = README.read_text()
    for page, heading in (("usage.md", "## rovlib live"), ("reproducing.md", "## The result cache"),
                          ("reproducing.md", "## Environment"), ("benchmarks.md", "# Benchmarks"),
                          ("testing.md", "## Test strength"), ("architecture.md", "```mermaid"),
                          ("notebooks.md", "## What each one answers")):
        assert heading in (ROOT / "docs" / page).read_text(), (page, heading)
        assert f"docs/{page}" in text, f"README.md does not link docs/{page}"
