"""Mutation testing of rovlib on a fixed, seeded sample of Cosmic Ray's mutants
(docs/testing.md, § Test strength).

    python mutation/run.py run [--modules motion,fuzzy] [--label before] [--out FILE]
    python mutation/run.py sample      # draw mutation/sample.txt anew (changes what is measured)
    python mutation/run.py show ID     # the diff of one mutant, without touching the source
    python mutation/run.py confirm build/mutation/before.json   # survivors vs the left-out tests

``run`` enumerates every mutant of each module with Cosmic Ray (a session per module in
build/mutation/<module>.sqlite), marks all but the sampled ones as skipped, checks that the module's
tests pass unmutated (and times them, which sets the per-mutant timeout), then applies each sampled
mutant in turn with Cosmic Ray's ``mutate_and_test`` and runs the module's tests with ``pytest -x``,
one process at a time. It prints, per module, sampled / killed / survived / timed out and the
survival rate with its 95 % Wilson interval, and writes a JSON summary (build/mutation/<label>.json
or --out). The modules and their tests are in mutation/config.toml.

The sample is valid for the source it was drawn from: sample.txt records each module's SHA-256, and
``run`` refuses a changed module unless --allow-changed-source, in which case mutants whose line no
longer reads the same are left out and named.
"""

from __future__ import annotations

import argparse
import difflib
import hashlib
import json
import math
import os
import random
import shlex
import signal
import subprocess
import sys
import time
import tomllib
from importlib.metadata import version
from pathlib import Path

try:  # the `mutation` extra, which make mutation installs; make test's environment has not
    from attrs import asdict
    from cosmic_ray.commands import init as cr_init
    from cosmic_ray.mutating import mutate_and_test, mutate_code
    from cosmic_ray.plugins import get_operator
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import (MutationSpec, TestOutcome, WorkerOutcome, WorkItem,
                                      WorkResult)
except ModuleNotFoundError as missing:
    sys.exit(f"mutation/run.py: {missing.name} is not installed; make mutation installs the "
             "mutation extra (Cosmic Ray) and runs this")

TOP = Path(__file__).resolve().parents[1]
HERE = TOP / "mutation"
CONFIG = HERE / "config.toml"
SAMPLE = HERE / "sample.txt"
BUILD = TOP / "build" / "mutation"
Z95 = 1.959964


def load_config():
    return tomllib.loads(CONFIG.read_text())


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def mutant_id(spec) -> str:
    return f"{spec.module_path.as_posix()}:{spec.operator_name}:{spec.occurrence}"


def describe(source: str, spec) -> tuple[int, str, str]:
    """(line, original line, mutated line) of a mutant, from Cosmic Ray's own mutation of the code."""
    mutated = mutate_code(source, get_operator(spec.operator_name)(), spec.occurrence)
    line = spec.start_pos[0]
    if mutated is None:
        return line, "", "(no mutation)"
    old, new = source.splitlines(), mutated.splitlines()
    for tag, i1, i2, j1, j2 in difflib.SequenceMatcher(None, old, new, autojunk=False).get_opcodes():
        if tag != "equal":
            before = " / ".join(s.strip() for s in old[i1:i2]) or "(nothing)"
            after = " / ".join(s.strip() for s in new[j1:j2]) or "(deleted)"
            return i1 + 1, before, after
    return line, "", "(no textual change)"


def changed_part(before: str, after: str, context: int = 20) -> tuple[str, str]:
    """The two lines cut to where they differ, with ``context`` characters either side."""
    start = next((i for i, (a, b) in enumerate(zip(before, after)) if a != b),
                 min(len(before), len(after)))
    end = 0
    while end < min(len(before), len(after)) - start and before[-1 - end] == after[-1 - end]:
        end += 1
    lo = max(0, start - context)

    def cut(s):
        hi = min(len(s), len(s) - end + context)
        return ("..." if lo else "") + s[lo:hi] + ("..." if hi < len(s) else "")
    return cut(before), cut(after)


def session(name: str, path: str):
    """A fresh Cosmic Ray session holding every mutant of one module; returns its work items.
    Cosmic Ray's enumeration of a module is kept in build/mutation/<name>.items.json, keyed by the
    module's SHA-256 and Cosmic Ray's version, so an unchanged module is not parsed again."""
    BUILD.mkdir(parents=True, exist_ok=True)
    db_path = BUILD / f"{name}.sqlite"
    cache = BUILD / f"{name}.items.json"
    key = f"{sha256(TOP / path)} cosmic-ray {version('cosmic-ray')}"
    db_path.unlink(missing_ok=True)
    with use_db(str(db_path), WorkDB.Mode.create) as db:
        stored = json.loads(cache.read_text()) if cache.exists() else {}
        if stored.get("key") == key:
            db.add_work_items(WorkItem(job_id=w["job_id"],
                                       mutations=[MutationSpec(**m) for m in w["mutations"]])
                              for w in stored["items"])
        else:
            cr_init([Path(path)], db, {})
        items = list(db.work_items)
    if stored.get("key") != key:
        cache.write_text(json.dumps({"key": key, "items": [
            {"job_id": w.job_id, "mutations": [
                {**asdict(m), "module_path": m.module_path.as_posix()} for m in w.mutations]}
            for w in items]}))
    return db_path, items


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    if n == 0:
        return 0.0, 1.0
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def test_command(module_cfg) -> list[str]:
    command = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
               *module_cfg["tests"]]
    for node in module_cfg.get("deselect", []):
        command += ["--deselect", node]
    return command


# --- sample -------------------------------------------------------------------------------------

def cmd_sample(args):
    cfg = load_config()
    lines = [
        "# Mutants sampled for mutation testing; written by `python mutation/run.py sample`.",
        f"# seed {cfg['seed']}, {cfg['per_module']} per module, Cosmic Ray's core operators.",
        "# Per module: '# module NAME PATH sha256=... total=N'; then one mutant a line:",
        "# id (path:operator:occurrence) <TAB> line <TAB> original line <TAB> mutated line",
    ]
    for name, module in cfg["modules"].items():
        path = module["path"]
        _, items = session(name, path)
        source = (TOP / path).read_text()
        ordered = sorted(items, key=lambda w: (w.mutations[0].operator_name, w.mutations[0].occurrence))
        rng = random.Random(f"rovlib-mutation-{cfg['seed']}-{name}")
        chosen = rng.sample(ordered, min(cfg["per_module"], len(ordered)))
        chosen.sort(key=lambda w: (w.mutations[0].start_pos, w.mutations[0].operator_name))
        lines.append(f"# module {name} {path} sha256={sha256(TOP / path)} total={len(items)}")
        for item in chosen:
            spec = item.mutations[0]
            line, before, after = describe(source, spec)
            lines.append("\t".join([mutant_id(spec), str(line), before, after]))
        print(f"{name}: {len(items)} mutants, sampled {len(chosen)}")
    SAMPLE.write_text("\n".join(lines) + "\n")
    print(f"wrote {SAMPLE.relative_to(TOP)}")


def read_sample():
    modules = {}
    current = None
    for raw in SAMPLE.read_text().splitlines():
        if raw.startswith("# module "):
            _, _, name, path, digest, total = raw.split(" ")
            current = modules[name] = {"path": path, "sha256": digest.split("=", 1)[1],
                                       "total": int(total.split("=", 1)[1]), "mutants": []}
        elif raw and not raw.startswith("#"):
            mid, line, before, after = raw.split("\t")
            current["mutants"].append({"id": mid, "line": int(line), "original": before,
                                       "mutated": after})
    return modules


# --- run ----------------------------------------------------------------------------------------

def previous_results(name: str) -> dict:
    """--resume: the results an interrupted run left in the module's session, by mutant id."""
    db_path = BUILD / f"{name}.sqlite"
    if not db_path.exists():
        return {}
    with use_db(str(db_path), WorkDB.Mode.open) as db:
        return {mutant_id(item.mutations[0]): result for item, result in db.completed_work_items
                if result.worker_outcome != WorkerOutcome.SKIPPED}


def baseline(command, env):
    start = time.monotonic()
    proc = subprocess.run(command, cwd=TOP, env=env, capture_output=True, text=True)
    seconds = time.monotonic() - start
    if proc.returncode != 0:
        sys.exit(f"the unmutated tests fail ({shlex.join(command)}):\n{proc.stdout[-3000:]}")
    return seconds


def syntax_error(source: str, spec, path: str) -> str:
    """Why the mutated module is not valid Python, or ''."""
    mutated = mutate_code(source, get_operator(spec.operator_name)(), spec.occurrence)
    try:
        compile(mutated if mutated is not None else source, path, "exec")
    except SyntaxError as error:
        return f"mutant does not compile: {error}"
    return ""


def classify(result: WorkResult) -> str:
    if result.worker_outcome != WorkerOutcome.NORMAL:
        return "incompetent"
    if result.test_outcome == TestOutcome.SURVIVED:
        return "survived"
    if result.test_outcome == TestOutcome.KILLED:
        return "timeout" if result.output == "timeout" else "killed"
    return "incompetent"


def run_module(name, module_cfg, sampled, cfg, args, env):
    path = module_cfg["path"]
    if sampled["path"] != path:
        sys.exit(f"{name}: sample.txt has {sampled['path']}, config.toml {path}")
    source = (TOP / path).read_text()
    changed = sha256(TOP / path) != sampled["sha256"]
    if changed and not args.allow_changed_source:
        sys.exit(f"{path} differs from the source the sample was drawn from (sha256 in "
                 "mutation/sample.txt): run on that source, or pass --allow-changed-source")
    earlier = previous_results(name) if args.resume else {}
    db_path, items = session(name, path)
    by_id = {mutant_id(w.mutations[0]): w for w in items}
    wanted, moved = [], []
    for mutant in sampled["mutants"]:
        item = by_id.get(mutant["id"])
        if item is None or (changed and describe(source, item.mutations[0])[1:] !=
                            (mutant["original"], mutant["mutated"])):
            moved.append(mutant["id"])
        else:
            wanted.append((mutant, item))
    keep = {item.job_id for _, item in wanted}
    command = test_command(module_cfg)
    with use_db(str(db_path), WorkDB.Mode.open) as db:
        db.set_multiple_results([w.job_id for w in items if w.job_id not in keep],
                                WorkResult(output="not in mutation/sample.txt",
                                           worker_outcome=WorkerOutcome.SKIPPED))
        base = baseline(command, env)
        timeout = max(cfg["timeout_floor_s"], cfg["timeout_factor"] * base)
        print(f"\n== {name}: {len(items)} mutants, {len(wanted)} sampled; unmutated tests "
              f"{base:.1f} s, timeout {timeout:.0f} s\n   {shlex.join(command[1:])}", flush=True)
        records = []
        for index, (mutant, item) in enumerate(wanted, 1):
            start = time.monotonic()
            problem = syntax_error(source, item.mutations[0], path)
            if mutant["id"] in earlier and not changed:
                result = earlier[mutant["id"]]
            elif problem:  # e.g. a keyword-only `*` taken for a product: no test can say anything
                result = WorkResult(worker_outcome=WorkerOutcome.NORMAL, output=problem,
                                    test_outcome=TestOutcome.INCOMPETENT)
            else:
                result = mutate_and_test(item.mutations, shlex.join(command), timeout)
            seconds = time.monotonic() - start
            db.set_result(item.job_id, result)
            outcome = classify(result)
            reused = mutant["id"] in earlier and not changed
            records.append({**mutant, "outcome": outcome,
                            "seconds": None if reused else round(seconds, 1)})
            before, after = changed_part(mutant["original"], mutant["mutated"])
            print(f"   [{index:2d}/{len(wanted)}] {outcome:11s} "
                  f"{'earlier' if reused else f'{seconds:6.1f} s'}  "
                  f"{mutant['id'].split(':', 1)[1]}  line {mutant['line']}: {before}  ->  {after}",
                  flush=True)
    if (TOP / path).read_text() != source:
        sys.exit(f"{path} was not restored after mutation")
    counts = {k: sum(r["outcome"] == k for r in records)
              for k in ("killed", "survived", "timeout", "incompetent")}
    return {"path": path, "total_mutants": len(items), "sampled": len(wanted), "left_out": moved,
            **counts, "unmutated_test_seconds": round(base, 1), "timeout_s": round(timeout, 1),
            "tests": command[7:], "mutants": records}


def rate(summary):
    tested = summary["killed"] + summary["survived"] + summary["timeout"]
    low, high = wilson(summary["survived"], tested)
    return tested, (summary["survived"] / tested if tested else float("nan")), low, high


def print_table(results):
    print(f"\n{'module':10s} {'mutants':>7s} {'sampled':>7s} {'killed':>6s} {'survived':>8s} "
          f"{'timeout':>7s} {'incomp.':>7s}  survival rate (95 % Wilson)")
    total = {k: 0 for k in ("total_mutants", "sampled", "killed", "survived", "timeout",
                            "incompetent")}
    for name, s in results.items():
        for k in total:
            total[k] += s[k]
        _, p, low, high = rate(s)
        print(f"{name:10s} {s['total_mutants']:7d} {s['sampled']:7d} {s['killed']:6d} "
              f"{s['survived']:8d} {s['timeout']:7d} {s['incompetent']:7d}  "
              f"{p:6.1%} [{low:.1%}, {high:.1%}]")
    _, p, low, high = rate(total)
    print(f"{'all':10s} {total['total_mutants']:7d} {total['sampled']:7d} {total['killed']:6d} "
          f"{total['survived']:8d} {total['timeout']:7d} {total['incompetent']:7d}  "
          f"{p:6.1%} [{low:.1%}, {high:.1%}]  (pooled: each module's sample counts alike)")
    return total


def cmd_run(args):
    cfg = load_config()
    sample = read_sample()
    names = args.modules.split(",") if args.modules else list(cfg["modules"])
    unknown = [n for n in names if n not in cfg["modules"] or n not in sample]
    if unknown:
        sys.exit(f"not in config.toml and sample.txt: {', '.join(unknown)}")
    env = dict(os.environ, TQDM_DISABLE="1", ROVLIB_QUICK="1", PYTHONDONTWRITEBYTECODE="1",
               ROVLIB_FIGURES=str(BUILD / "figures"))
    originals = {n: (TOP / cfg["modules"][n]["path"]).read_bytes() for n in names}
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    start = time.monotonic()
    results = {}
    try:
        for name in names:
            results[name] = run_module(name, cfg["modules"][name], sample[name], cfg, args, env)
    finally:  # Cosmic Ray restores each file itself; this covers an interrupted run too
        for name, content in originals.items():
            path = TOP / cfg["modules"][name]["path"]
            if path.read_bytes() != content:
                path.write_bytes(content)
                print(f"restored {path.relative_to(TOP)}", file=sys.stderr)
    wall = time.monotonic() - start
    total = print_table(results)
    print(f"wall time {wall / 60:.1f} min")
    summary = {"label": args.label, "seed": cfg["seed"], "tool": "cosmic-ray",
               "commit": subprocess.run(["git", "rev-parse", "HEAD"], cwd=TOP, capture_output=True,
                                        text=True).stdout.strip(),
               "wall_time_s": round(wall, 1), "modules": {}, "overall": {}}
    for name, s in list(results.items()) + [("overall", total)]:
        tested, p, low, high = rate(s)
        entry = {**s, "tested": tested, "survival_rate": p, "wilson95": [low, high]}
        if name == "overall":
            summary["overall"] = entry
        else:
            summary["modules"][name] = entry
    out = Path(args.out) if args.out else BUILD / f"{args.label}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(summary, indent=1) + "\n")
    print(f"summary: {out}")


def cmd_confirm(args):
    """The survivors of a run against the tests config.toml left out for time (``confirm``): a
    survivor those kill is covered by the suite, just not by the module's per-mutant tests."""
    cfg = load_config()
    summary_path = Path(args.summary)
    summary = json.loads(summary_path.read_text())
    env = dict(os.environ, TQDM_DISABLE="1", ROVLIB_QUICK="1", PYTHONDONTWRITEBYTECODE="1",
               ROVLIB_FIGURES=str(BUILD / "figures"))
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    for name, module in summary["modules"].items():
        module_cfg = cfg["modules"][name]
        survivors = [m for m in module["mutants"] if m["outcome"] == "survived"]
        if not survivors or not module_cfg.get("confirm"):
            continue
        path = TOP / module_cfg["path"]
        original = path.read_bytes()
        if sha256(path) != read_sample()[name]["sha256"]:
            sys.exit(f"{path} differs from the source the sample was drawn from")
        command = test_command({"tests": module_cfg["confirm"]})
        base = baseline(command, env)
        timeout = max(cfg["timeout_floor_s"], cfg["timeout_factor"] * base)
        print(f"\n== {name}: {len(survivors)} survivors against {' '.join(module_cfg['confirm'])} "
              f"(unmutated {base:.0f} s)", flush=True)
        try:
            for mutant in survivors:
                spec_path, operator, occurrence = mutant["id"].rsplit(":", 2)
                spec = MutationSpec(spec_path, operator, int(occurrence), (0, 0), (0, 1))
                start = time.monotonic()
                outcome = classify(mutate_and_test([spec], shlex.join(command), timeout))
                mutant["left_out_tests"] = outcome
                print(f"   {outcome:11s} {time.monotonic() - start:6.1f} s  {mutant['id']}  "
                      f"line {mutant['line']}", flush=True)
        finally:
            if path.read_bytes() != original:
                path.write_bytes(original)
        module["confirm_tests"] = module_cfg["confirm"]
    summary_path.write_text(json.dumps(summary, indent=1) + "\n")
    print(f"updated {summary_path}")


def cmd_show(args):
    path, operator, occurrence = args.id.rsplit(":", 2)
    source = (TOP / path).read_text()
    mutated = mutate_code(source, get_operator(operator)(), int(occurrence))
    if mutated is None:
        sys.exit("no such mutation")
    sys.stdout.writelines(difflib.unified_diff(source.splitlines(True), mutated.splitlines(True),
                                               f"a/{path}", f"b/{path}", n=2))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run the sampled mutants")
    run.add_argument("--modules", help="comma-separated subset of config.toml's modules")
    run.add_argument("--label", default="latest", help="name of the JSON summary in build/mutation")
    run.add_argument("--out", help="write the JSON summary here instead")
    run.add_argument("--resume", action="store_true",
                     help="keep the results an interrupted run left in build/mutation")
    run.add_argument("--allow-changed-source", action="store_true",
                     help="run on changed modules, leaving out mutants whose line changed")
    run.set_defaults(func=cmd_run)
    sub.add_parser("sample", help="draw mutation/sample.txt anew").set_defaults(func=cmd_sample)
    confirm = sub.add_parser("confirm", help="a run's survivors against the left-out tests")
    confirm.add_argument("summary", help="the run's JSON summary (updated in place)")
    confirm.set_defaults(func=cmd_confirm)
    show = sub.add_parser("show", help="print one mutant's diff")
    show.add_argument("id", help="path:operator:occurrence, as in sample.txt")
    show.set_defaults(func=cmd_show)
    args = parser.parse_args(argv)
    os.chdir(TOP)
    args.func(args)


if __name__ == "__main__":
    main()
