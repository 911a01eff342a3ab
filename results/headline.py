"""Write the headline results of README.md from the files in results/.

    python results/headline.py [--readme README.md] [--check]

Replaces what lies between ``<!-- results:begin -->`` and ``<!-- results:end -->`` in the README
with: rovlib's ``fast`` (and ``fast-gyro``), the paper's configuration and the real ORB-SLAM3 stereo
side by side on the out-of-sample test split (``outofsample_test.json``: each surge error median with
its bootstrap interval beside the valid share, ORB-SLAM3's median run with the range of its runs);
their time per frame on the same rendered frames (``bench_peer_survey.json``); and the
closed-loop verdicts of Tables 2–5 (``flights.csv`` and ``flights_orbslam3.csv``, paired
seeds). Every number is computed here from those files; nothing is typed, so the block changes
only when they do, and ``tests/test_docs.py`` fails while the README's block differs from what this
script writes. ``--check`` only compares (exit status 1 when they differ).
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
README = HERE.parent / "README.md"
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"

sys.path.insert(0, str(HERE))
from publish import section, sections_main  # noqa: E402  (scripts beside this one)
import peers  # noqa: E402

# the out-of-sample study's names of the methods, and how the README names them
METHODS = (("fast", "rovlib `fast`"), ("fast-gyro", "rovlib `fast-gyro`"),
           ("paper", "the paper's configuration"), ("orbslam3 stereo", "ORB-SLAM3 stereo"))


def _number(value: float) -> str:
    """Three significant figures at most, two decimals at least below 10 (errors of a few mm/s)."""
    digits = 2 if abs(value) < 10 else 1 if abs(value) < 100 else 0
    return f"{value:.{digits}f}"


def _interval(values) -> str:
    value, low, high = values
    return f"{_number(value)} [{_number(low)}, {_number(high)}]"


def _range(values) -> str:
    low, high = f"{min(values):.1f}", f"{max(values):.1f}"
    return low if low == high else f"{low}–{high}"


def outofsample_markdown(test: dict) -> str:
    from rovlib.studies import envelope, outofsample

    peer = outofsample.PEER
    shown = [(key, label) for key, label in METHODS if all(key in c for c in test.values())]
    ours = [(key, label) for key, label in shown if key != peer]
    n = len(test)
    intervals = sorted({c["fast"]["intervals"] for c in test.values()})
    altitudes = [a for name in test for a in outofsample.cell(name).altitude_m]
    runs = sorted({c[peer]["runs"] for c in test.values() if peer in c})
    lines = [f"| cell ({n} × {'/'.join(map(str, intervals))} intervals) | "
             + " | ".join(label for _, label in shown) + " |", "|---|" + "---|" * len(shown)]
    for name, by_method in test.items():
        cells = [f"{_interval(by_method[key]['surge_med'])} · {by_method[key]['valid'][0]:.0f} %"
                 for key, _ in shown]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    whole = {key: sum(c[key]["valid"][0] >= 98 for c in test.values()) for key, _ in ours}
    wrong = {key: [c[key]["wrong"][0] for c in test.values()] for key, _ in shown}
    o = outofsample
    bullets = [
        "- Valid in at least 98 % of the intervals: " + ", ".join(
            f"{label} in {whole[key]}" for key, label in ours) + f" of {n} cells. Valid but wrong (a "
        f"translation off by more than max({1e3 * o.WRONG_SPEED_M_S:g} mm/s, "
        f"{100 * o.WRONG_SPEED_SHARE:g} % of the speed), a yaw rate by more than "
        f"{1e3 * o.WRONG_YAW_RAD_S:g} mrad/s, a distance by more than {100 * o.WRONG_DISTANCE:g} %), "
        "per cell: " + ", ".join(f"{label} {_range(wrong[key])} %" for key, label in shown) + "."]
    if peer in dict(shown):
        tracks = sum(c[peer]["valid"][0] > envelope.TRACKS for c in test.values())
        counts = []
        for key, label in ours:
            verdicts = [v.split(" ", 1)[0] for _, v in outofsample.against_peer(test, key)]
            counts.append(f"{label} in {verdicts.count('better')} (above it in "
                          f"{verdicts.count('worse')})")
        bullets.append(f"- Surge error below ORB-SLAM3's beyond the spread of its runs, of the {tracks} "
                       f"cells where it tracks (over {envelope.TRACKS:g} % valid): "
                       + ", ".join(counts) + ".")
    return "\n".join(
        ["**Velocity against the truth, on flights nobody tuned on**: the out-of-sample test split, a "
         f"second renderer over held-out real photographs, {min(altitudes):g}–{max(altitudes):g} m "
         "from the bottom ([results/outofsample.md](results/outofsample.md)). Surge error median in "
         "mm/s [its 95 % bootstrap interval] · valid share; ORB-SLAM3 stereo: the median of its "
         f"{'/'.join(map(str, runs))} runs [their range]. `fast-gyro` is `fast` with a low-cost MEMS "
         "gyro (`--imu`).", ""] + lines + [""] + bullets)


def loop_markdown(bench: dict) -> str:
    from rovlib.studies import experiments

    paper_ms = experiments.PAPER_TABLE6_MS
    labels = {"rovlib fast": "rovlib `fast`", "rovlib paper": "the paper's configuration",
              "orbslam3 stereo": "ORB-SLAM3 stereo"}
    frames = {b["frames"] for b in bench.values()}
    scenarios = {b["scenario"] for b in bench.values()}
    lines = ["| method | valid | surge error median / p90 [mm/s] | wall time median / p99 [ms] "
             "| CPU per frame, median [ms] |", "|---|---|---|---|---|"]
    for key, b in bench.items():
        lines.append(f"| {labels.get(key, key)} | {100 * b['valid_share']:.0f} % | "
                     f"{1e3 * b['error_median']['v']:.1f} / {1e3 * b['error_p90']['v']:.1f} | "
                     f"{b['wall_ms']['median']:.0f} / {b['wall_ms']['p99']:.0f} | "
                     f"{b['cpu_ms_median']:.0f} |")
    return "\n".join(
        [f"**Time per frame**, the three on the same {'/'.join(map(str, sorted(frames)))} rendered "
         f"frames of a `{'/'.join(sorted(scenarios))}` flight, interleaved (`python "
         "benchmarks/peer.py`; ORB-SLAM3's CPU is all of its threads). The paper's Table 6, on its "
         f"i7-6700HQ laptop: {paper_ms['stereo']:g} ms a loop for its stereo method, "
         f"{paper_ms['stereo-vo']:g} ms for SLAM stereo. Surge error: the camera's v.", ""]
        + lines)


def _flights(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return [{k: ("nan" if v == "" and k != "duration_s" else v) for k, v in row.items()}
                for row in csv.DictReader(f)]


def closed_loop_markdown(folder: Path) -> str:
    from rovlib.studies import experiments, verdicts

    flights = _flights(folder / "flights.csv")
    unique = experiments.unique_flights(flights)
    seeds = sorted({sum(1 for g in unique if (g["scenario"], g["speed_m_s"], g["column"]) ==
                        (f["scenario"], f["speed_m_s"], f["column"])) for f in unique})
    clauses = []
    for quantity in experiments.QUANTITIES:
        family = verdicts.table_family(flights, quantity)
        clauses.append(verdicts.sentence(family, "stereo-fast", quantity).removesuffix("."))
    key = verdicts.claim_family(flights)
    n = verdicts.counts(key)
    # the real ORB-SLAM3 stereo against fast, the family results/orbslam3.md states
    paired, _ = peers.paired(folder)
    real_seeds = peers.peer_seeds(paired)
    against = next(r for r in peers.claim_rows(paired) if r["first"] == "stereo-fast"
                   and r["second"] == "orbslam3-stereo" and r["quantity"] == "all")
    specs = len(experiments.FLIGHTS)
    m = verdicts.table_family(flights, "surge")[0]["m"]
    seeds_flown = str(seeds[0]) if len(seeds) == 1 else f"{seeds[0]}–{seeds[-1]}"
    return "\n".join(
        [f"**Closed loop**, the paper's Tables 2–5 as the {specs} flights they are, flown in the "
         f"simulator with vision in the loop and scored on heading, surge and distance (IAE, "
         f"{seeds_flown} paired seeds a flight; [results/README.md](results/README.md)); "
         f"against the paper's configuration by a paired t-test on log IAE, Holm-adjusted over "
         f"each IAE's {m} comparisons:", ""]
        + [f"- {clause}." for clause in clauses]
        + [f"- The paper's key claim, {verdicts.claim_name('laser')} (`stereo-descriptor` against "
           f"`laser`, every IAE of every flight, Holm over the {n['tested']}): shown in "
           f"{n['lower_shown']}, the opposite shown in {n['higher_shown']}, not shown either way "
           f"in {n['not_shown']}.",
           f"- The real ORB-SLAM3 stereo in the loop ({peers.seeds_text(real_seeds)}, "
           f"[results/orbslam3.md](results/orbslam3.md)) against `fast`, "
           + (f"every IAE of every flight (Holm over the {against['tested']} paired tests): "
              f"`fast` shown lower in {against['lower_shown']}, shown higher in "
              f"{against['higher_shown']}, not shown to differ in {against['not_shown']}."
              if against["tested"] else "one seed a flight: no paired test.")])


def markdown(folder: Path = HERE) -> str:
    """The README's block as the results files give it now."""
    from rovlib.studies import stamps

    # each file's cells without its code stamp (rovlib.studies.stamps)
    test = stamps.unstamp(json.loads((folder / "outofsample_test.json").read_text()))
    bench = stamps.unstamp(json.loads((folder / "bench_peer_survey.json").read_text()))
    return "\n\n".join([outofsample_markdown(test), loop_markdown(bench),
                        closed_loop_markdown(folder)])


def block(readme: Path = README) -> str:
    """What the README holds between its markers now."""
    return section(readme, BEGIN, END)


def main(argv: list[str] | None = None) -> int:
    return sections_main(argv, __doc__.splitlines()[0], README, [(BEGIN, END, markdown)],
                         "results/", "results/headline.py")

if __name__ == "__main__":
    sys.exit(main())
