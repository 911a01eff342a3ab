"""Write the two benchmark sections of results/README.md from the benchmark files.

    python results/benches.py [--readme results/README.md] [--check]

Replaces what lies between ``<!-- peer-bench:begin -->`` and ``<!-- peer-bench:end -->`` with
rovlib ``fast``, the paper's configuration and the real ORB-SLAM3 stereo on the same frames, one
table per scenario (``bench_peer_SCENARIO.json``, written by ``benchmarks/peer.py``) and the
sentence those numbers give; and what lies between ``<!-- bench:begin -->`` and ``<!-- bench:end
-->`` with the whole loop of ``paper`` and ``fast`` stage by stage (``bench.json``, written by
``rovlib bench``; the table is ``rovlib.studies.bench.table``'s). Every number is computed here from
those files, each named with the code version that measured it, so the page changes only when they
do; ``tests/test_docs.py`` fails while the page differs from what this script writes. ``--check``
only compares (exit status 1 when they differ).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
PAGE = HERE / "README.md"
PEER = ("<!-- peer-bench:begin -->", "<!-- peer-bench:end -->")
LOOP = ("<!-- bench:begin -->", "<!-- bench:end -->")
# benchmarks/peer.py's scenarios in the page's order, and what each flight is at its start
SCENARIOS = (("survey", "survey 0.15 m/s, 0.40–0.45 m"),
             ("variable-heading", "variable-heading 0.2 m/s (the first 90° heading step at 30 s)"),
             ("variable-distance", "variable-distance 0.2 m/s (the descent from 0.4 to 0.2 m at "
                                   "30 s and 18 s at 0.2 m)"))
METHODS = (("rovlib fast", "rovlib fast"), ("rovlib paper", "rovlib paper (the paper's configuration)"),
           ("orbslam3 stereo", "ORB-SLAM3 stereo"))
TWIST = ("u", "v", "w", "p", "q", "r")

sys.path.insert(0, str(HERE))
from publish import sections_main  # noqa: E402  (scripts beside this one)


def _load(folder: Path, name: str) -> tuple[dict, str]:
    """A benchmark file's cells and the code version stamped on it."""
    from rovlib.studies import stamps

    path = folder / name
    if not path.is_file():
        raise SystemExit(f"{path} does not exist (make republish writes it)")
    data = json.loads(path.read_text())
    return stamps.unstamp(data), data.get("code", "unknown")


def _pair(cell: dict, component: str, scale: float = 1e3, digits: int = 1) -> str:
    median, p90 = cell["error_median"][component], cell["error_p90"][component]
    return "–" if median is None else f"{median * scale:.{digits}f}/{p90 * scale:.{digits}f}"


def _span(values: list[float], digits: int = 1) -> str:
    low, high = f"{min(values):.{digits}f}", f"{max(values):.{digits}f}"
    return low if low == high else f"{low}–{high}"


def peer_markdown(folder: Path = HERE) -> str:
    """The three scenarios' tables and what they say."""
    parts, surge_ratios, cpu_ratios, best, paper_p90 = [], [], [], 0, {}
    for scenario, title in SCENARIOS:
        runs, code = _load(folder, f"bench_peer_{scenario.replace('-', '_')}.json")
        paper_p90[scenario] = runs["rovlib paper"]["error_p90"]["v"] * 1e3
        first = next(iter(runs.values()))
        parts += [f"**{title}, from {first['start_s']:g} s**, {first['frames']} frames, code "
                  f"`{code}`:", "",
                  "| method | valid v / d | surge v [mm/s] median/p90 | u | w | r [mrad/s] | "
                  "distance [mm] | wall ms median/p99 | CPU ms median |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for key, label in METHODS:
            c = runs[key]
            parts.append(f"| {label} | {c['valid_share']:.0%} / {c['distance_valid_share']:.0%} | "
                         f"{_pair(c, 'v')} | {_pair(c, 'u')} | {_pair(c, 'w')} | {_pair(c, 'r')} | "
                         f"{_pair(c, 'distance', digits=2)} | {c['wall_ms']['median']:.1f}/"
                         f"{c['wall_ms']['p99']:.1f} | {c['cpu_ms_median']:.1f} |")
        parts.append("")
        fast, peer = runs["rovlib fast"], runs["orbslam3 stereo"]
        surge_ratios.append(peer["error_median"]["v"] / fast["error_median"]["v"])
        cpu_ratios.append(fast["cpu_ms_median"] / peer["cpu_ms_median"])
        best += all(fast["error_median"][c] <= min(runs[k]["error_median"][c] for k, _ in METHODS)
                    for c in TWIST)
    worst = max(paper_p90, key=paper_p90.get)
    parts.append(
        f"What it says: `fast` has the lowest median error of the three on every velocity component "
        f"in {best} of the {len(SCENARIOS)} flights; its median surge error is "
        f"{_span(surge_ratios)} times smaller than ORB-SLAM3 stereo's, at {_span(cpu_ratios, 2)} "
        f"of ORB-SLAM3's CPU per frame. The paper's configuration's surge p90 is highest in "
        f"{worst} ({paper_p90[worst]:.1f} mm/s; {_span(list(paper_p90.values()))} mm/s over the "
        f"three). One run of {first['frames']} frames per flight: medians of those frames, no "
        f"interval over runs.")
    return "\n".join(parts)


def loop_markdown(folder: Path = HERE) -> str:
    """``rovlib bench``'s stage table and the sentence before it."""
    from rovlib.studies import bench

    result, code = _load(folder, "bench.json")
    paper, fast = result["paper"], result["fast"]
    return "\n".join([
        f"{result['frames']} rendered {'×'.join(map(str, result['image_size']))} pairs of the "
        f"{result['scenario']} flight, rendering excluded, at code `{code}` ({result['machine']}): "
        f"the whole loop's median {paper['loop_ms']['median']:.2f} ms for `paper` and "
        f"{fast['loop_ms']['median']:.2f} ms for `fast`, paper / fast {result['ratio_median']:.1f}x "
        f"at the median and {result['ratio_p99']:.1f}x at p99; the vision stage alone (OpenCV, no "
        f"Python controller) {paper['stages']['vision']['median']:.2f} against "
        f"{fast['stages']['vision']['median']:.2f} ms. The paper's Table 6: "
        f"{result['paper_table6_ms']:g} ms a loop on its 2016 laptop.", "", bench.table(result)])


def sections(folder: Path = HERE) -> list:
    """(begin, end, body) of each block the page has."""
    return [(*PEER, lambda: peer_markdown(folder)), (*LOOP, lambda: loop_markdown(folder))]


def main(argv: list[str] | None = None) -> int:
    return sections_main(argv, __doc__.splitlines()[0], PAGE, sections(), "the benchmark files",
                         "results/benches.py")

if __name__ == "__main__":
    sys.exit(main())
