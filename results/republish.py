"""Write every file of results/ again at this code: each study's command, one after the other.

    python results/republish.py [--list] [--only STEP[,STEP...]] [--times build/republish/times.json]

``make republish`` runs it. ``STEPS`` is every command that writes ``results/``, as the docs give
it (results/README.md, results/*.md, docs/reproducing.md, docs/benchmarks.md), with the files it
writes, in an order where a step reads only what the steps before it wrote: the campaign first
(``results/campaign.py``: the flights, both campaign pages, ``tables.csv``), the ORB-SLAM3 table
rows from its flights, the benchmarks, the envelope and out-of-sample studies, the hull's
identification and the hull transfer, and last the README's headline block, which is written
from the files before it.

Each step runs as a process of its own. A step whose files ``make check-results`` already finds
fresh (``rovlib.studies.results_check.stamps_of``: stamped with this code version) is skipped, so
the same command after a stop goes on where it stopped; a step with no result file of its own
(the headline, written into the top README) always runs. The wall and CPU time of every
invocation (this process's children) are printed and added up per step in ``--times`` (as
``results/campaign.py`` does for its steps). The first step that fails stops the run with its
exit status; so does a step that ends well but leaves one of its files not fresh (exit 1): a
resumed run would otherwise run it for ever, and one that leaves in ``results/`` a file no step
writes (exit 1: ``make check-results`` would call it unstamped for ever). What a step's command
writes beside its result and is no result (the plot ``rovlib experiment`` draws beside
``--out``) is its ``byproducts``, moved out to the times file's folder. ``--list`` prints the
steps and whether each is fresh, running nothing.

What no step writes: ``identified/*.yaml`` (``rovlib identify`` on a log of
``benchmarks/identification.py``; YAML carries no stamp, so ``make check-results`` calls them
unstamped whatever made them). Hours: the campaign alone is many hours on two cores; the
peer's steps need ``make peers``.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
from campaign import timed_call  # noqa: E402  (the script beside this one)

# result files no step writes: YAML carries no stamp (module docstring)
KEPT = frozenset({"identified/bluerov2.yaml", "identified/videoray.yaml"})


@dataclass(frozen=True)
class Step:
    """One command as the docs give it, the files under results/ it writes, and what else it
    leaves there that is no result (moved to the times file's folder after it)."""

    name: str
    command: str
    files: tuple[str, ...]
    byproducts: tuple[str, ...] = ()


def _orbslam3_table(n: int) -> Step:
    # results/orbslam3.md's command: its rows from the campaign step's flights of the peer, all
    # three seeds. --flights is the campaign's own file (build/campaign/), not its copy in
    # results/: the copy has no keys file beside it, so every flight would be taken again from
    # the result cache and appended to it, with a keys file and the logs beside it in results/.
    # The seed-0 logs the campaign kept draw a plot beside --out: a byproduct, moved out of results/.
    return Step(f"orbslam3-table{n}",
                f"python -m rovlib.cli experiment --table {n} --method orbslam3-stereo "
                f"--seeds 3 --jobs 1 --out results/orbslam3_table{n}.csv "
                f"--flights build/campaign/flights_orbslam3.csv", (f"orbslam3_table{n}.csv",),
                (f"orbslam3_table{n}.png",))


def _peer_bench(scenario: str) -> Step:
    # results/README.md, "The speed and accuracy reference" (the file's NAME with underscores)
    name = f"bench_peer_{scenario.replace('-', '_')}.json"
    return Step(f"bench-peer-{scenario}", f"python benchmarks/peer.py --frames 100 --scenario "
                                          f"{scenario} --json results/{name}", (name,))


STEPS: tuple[Step, ...] = (
    Step("campaign", "python results/campaign.py",
         ("flights.csv", "flights_orbslam3.csv", "flights_orbslam3_mono.csv",
          "flights_orbslam3_mono_summaries.json", "tables.csv", "README.md", "orbslam3.md",
          "campaign.json")),
    *(_orbslam3_table(n) for n in (4, 3, 2, 5)),
    Step("bench", "rovlib bench --frames 200 --json results/bench.json", ("bench.json",)),
    *(_peer_bench(s) for s in ("survey", "variable-heading", "variable-distance")),
    Step("envelope", "python -m rovlib.studies.envelope --json results/envelope.json "
                     "--markdown results/envelope.md", ("envelope.json", "envelope.md")),
    Step("outofsample-development",
         "python -m rovlib.studies.outofsample --split development --ablation "
         "--json results/outofsample_development.json", ("outofsample_development.json",)),
    Step("outofsample-test",
         "python -m rovlib.studies.outofsample --split test --ablation "
         "--json results/outofsample_test.json --markdown results/outofsample.md "
         "--development results/outofsample_development.json",
         ("outofsample_test.json", "outofsample.md")),
    Step("identification", "python benchmarks/identification.py --test-seeds 4,5,6",
         ("identification.json", "identification.md")),
    Step("hull-transfer",
         "python benchmarks/hull_transfer.py --seeds 1,2,3 --models results/identified "
         "--jobs 2 --out results/hull_transfer.jsonl --md results/hull_transfer.md",
         ("hull_transfer.jsonl", "hull_transfer.md")),
    Step("benches", "python results/benches.py", ()),
    Step("headline", "python results/headline.py", ()),
)


def argv_of(command: str) -> list[str]:
    """The command line as this Python runs it: ``python`` is this interpreter, ``rovlib`` its
    ``-m rovlib`` (the checkout's code, whatever is on PATH)."""
    words = shlex.split(command)
    head = {"python": [sys.executable], "rovlib": [sys.executable, "-m", "rovlib"]}
    return head.get(words[0], [words[0]]) + words[1:]


def not_fresh(step: Step, folder: Path, code: str) -> list[str]:
    """The step's files under ``folder`` that are missing or not fresh against ``code``."""
    from rovlib.studies.results_check import stamps_of

    return [f for f in step.files
            if not (folder / f).is_file() or stamps_of(folder / f, f).status(code) != "fresh"]


def strays(folder: Path) -> set[str]:
    """The result files under ``folder`` (as results_check lists them) that no step writes: what
    a step left there that ``make check-results`` would call unstamped for ever."""
    from rovlib.studies.results_check import result_files

    written = {f for s in STEPS for f in s.files}
    return {p.relative_to(folder).as_posix() for p in result_files(folder)} - written - KEPT


def run_step(step: Step, times_path: Path) -> int:
    """The step's command from the checkout; its wall and CPU time added to ``times_path``."""
    return timed_call(step.name, argv_of(step.command), times_path)


def main(argv=None, folder: Path = HERE) -> int:
    parser = argparse.ArgumentParser(prog="results/republish.py",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--list", action="store_true",
                        help="print the steps and whether each is fresh; run nothing")
    parser.add_argument("--only", help="comma-separated steps to run (default: all), of: "
                                       + ", ".join(s.name for s in STEPS))
    parser.add_argument("--times", type=Path, default=ROOT / "build" / "republish" / "times.json",
                        help="where each step's wall and CPU time are added up")
    args = parser.parse_args(argv)
    names = [s.name for s in STEPS]
    wanted = names if not args.only else [n.strip() for n in args.only.split(",") if n.strip()]
    unknown = [n for n in wanted if n not in names]
    if unknown or not wanted:
        parser.error(f"--only: unknown step {', '.join(unknown) or '(none given)'}; "
                     f"known: {', '.join(names)}")
    sys.path.insert(0, str(ROOT))
    from rovlib.studies import cache

    code = cache.code_version()
    steps = [s for s in STEPS if s.name in wanted]
    if args.list:
        for step in steps:
            stale = not_fresh(step, folder, code)
            state = ("always runs" if not step.files else "fresh" if not stale
                     else f"to run ({len(stale)} of {len(step.files)} files not fresh)")
            print(f"{step.name:<30s} {state}\n    {step.command}\n    writes: "
                  f"{', '.join(step.files) or 'README.md (the top one)'}")
        print(f"code version {code}")
        return 0
    args.times.parent.mkdir(parents=True, exist_ok=True)
    before = strays(folder)
    for step in steps:
        if step.files and not not_fresh(step, folder, code):
            print(f"{step.name}: fresh, skipped")
            continue
        status = run_step(step, args.times)
        if status:
            print(f"republish stopped at {step.name} (exit {status}); the same command resumes",
                  file=sys.stderr)
            return status
        for name in step.byproducts:
            if (folder / name).is_file():
                os.replace(folder / name, args.times.parent / name)
                print(f"{step.name}: {name} is no result, moved to {args.times.parent}")
        new = sorted(strays(folder) - before)
        if new:
            print(f"republish stopped at {step.name}: it left {', '.join(new)} in {folder}, "
                  f"which no step publishes (make check-results would call it unstamped)",
                  file=sys.stderr)
            return 1
        left = not_fresh(step, folder, code)
        if left:
            print(f"republish stopped at {step.name}: it ended well but {', '.join(left)} "
                  f"{'is' if len(left) == 1 else 'are'} not fresh at code {code}", file=sys.stderr)
            return 1
    print(f"republished {len(steps)} steps at code {code}; times in {args.times}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
