"""Fly the campaign behind results/README.md and results/orbslam3.md, then publish both pages.

    python results/campaign.py [--seeds 5] [--peer-seeds 3] [--jobs 2] [--peer-jobs 2]
                               [--folder build/campaign] [--only STEP[,STEP...]] [--no-publish]
                               [--duration S]

``make campaign`` runs it. Its steps, each one ``rovlib experiment --table all`` in a process of its
own, each with its own flights file in ``--folder``:

* ``rovlib``: the six rovlib columns, seeds 0 to ``--seeds`` − 1 (``flights.csv``);
* ``orbslam3-stereo``: the real ORB-SLAM3 stereo, seeds 0 to ``--peer-seeds`` − 1
  (``flights_orbslam3.csv``);
* ``orbslam3-mono``: the two real monocular set-ups, the same seeds (``flights_orbslam3_mono.csv``).

Every step resumes: a flights file keeps each finished flight keyed by the code version (and the
result cache keeps it too), so the same command on the same code flies only what is missing, and a
campaign killed at any moment loses at most the flights in the air. The wall and CPU time of every
invocation of every step (this process's children: the flights, their workers and the peer
processes) are added up in ``FOLDER/times.json``, so a campaign flown over several sessions reports
its whole cost; an invocation killed with its session counts to its last minute (``timed_call``). When every step is complete the flights files are copied into ``results/``,
``results/publish.py`` and ``results/peers.py`` rewrite the two pages from them, and
``results/campaign.json`` records the code version, the seeds and the times.

A peer step needs the peer's environment (``make peers``); without it, that step fails with
``rovlib experiment``'s one line and the campaign stops there (the flights flown stay).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
# step: (columns, flights file, seeds option, jobs option)
STEPS = {
    "rovlib": ("all", "flights.csv", "seeds", "jobs"),
    "orbslam3-stereo": ("orbslam3-stereo", "flights_orbslam3.csv", "peer_seeds", "peer_jobs"),
    "orbslam3-mono": ("orbslam3-mono-laser,orbslam3-mono-imu", "flights_orbslam3_mono.csv",
                      "peer_seeds", "peer_jobs"),
}


def children_cpu_s() -> float:
    """CPU seconds (user + system) of every child process that has ended and been waited for."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def write_json(path: Path, data: dict) -> None:
    """``data`` as JSON at ``path`` through a temporary file: a killed run leaves the old one."""
    with tempfile.NamedTemporaryFile("w", dir=path.parent, suffix=".tmp", delete=False) as f:
        try:
            json.dump(data, f, indent=1)
            f.write("\n")
        except BaseException:  # the old file stays, and no .tmp beside it
            f.close()
            os.unlink(f.name)
            raise
    os.replace(f.name, path)


def add_time(times_path: Path, name: str, wall: float, cpu: float, killed: bool = False,
             jobs: int | None = None) -> None:
    """One invocation of step ``name``, ``wall`` and ``cpu`` seconds, added to its totals in
    ``times_path`` (a JSON object of step: wall_s, cpu_s, invocations, killed: how many of
    them a session's end stopped, timed to their last beat, and jobs: every number of flights
    at a time its invocations flew with, which a flight's CPU per loop depends on)."""
    times = json.loads(times_path.read_text()) if times_path.exists() else {}
    spent = times.setdefault(name, {"wall_s": 0.0, "cpu_s": 0.0, "invocations": 0})
    spent["wall_s"] += wall
    spent["cpu_s"] += cpu
    spent["invocations"] += 1
    if jobs is not None:
        spent["jobs"] = sorted(set(spent.get("jobs", [])) | {int(jobs)})
    if killed:
        spent["killed"] = spent.get("killed", 0) + 1
    write_json(times_path, times)


def run_step(name: str, args, folder: Path, times_path: Path) -> int:
    """One step as ``rovlib experiment``; its wall and CPU time added to ``times_path``."""
    columns, flights, seeds, jobs = STEPS[name]
    command = [sys.executable, "-m", "rovlib", "experiment", "--table", "all",
               "--method", columns, "--seeds", str(getattr(args, seeds)),
               "--jobs", str(getattr(args, jobs)),
               "--out", str(folder / Path(flights).with_name(Path(flights).stem + "_tables.csv")),
               "--flights", str(folder / flights)]
    if args.duration is not None:  # a short campaign (its tests); the default flies each in full
        command += ["--duration", str(args.duration)]
    return timed_call(name, command, times_path, jobs=getattr(args, jobs))


def timed_call(name: str, command: list[str], times_path: Path, beat_s: float = 60.0,
               jobs: int | None = None) -> int:
    """``command`` run from the checkout as step ``name``: its exit status; its wall and CPU time
    (its processes' and their children's) added to ``times_path`` (``add_time``).

    A session that ends kills the campaign without a word, so the time so far is also written
    every ``beat_s`` seconds to an in-flight file beside ``times_path`` (``in_flight_path``); the
    next call folds a killed invocation's last beat into the totals (``fold_killed``), counted in
    ``killed``, so that a campaign flown over several sessions still reports its whole cost, less
    at most one beat per killed invocation."""
    fold_killed(times_path)
    print(f"{time.strftime('%H:%M:%S')} {name}: {' '.join(command[1:])}", flush=True)
    in_flight = in_flight_path(times_path)
    wall, cpu = time.monotonic(), children_cpu_s()
    child = subprocess.Popen(command, cwd=ROOT)
    while True:
        try:
            code = child.wait(timeout=beat_s)
            break
        except subprocess.TimeoutExpired:
            write_json(in_flight, {"step": name, "wall_s": time.monotonic() - wall,
                                   "cpu_s": tree_cpu_s(child.pid), "jobs": jobs})
    wall, cpu = time.monotonic() - wall, children_cpu_s() - cpu
    add_time(times_path, name, wall, cpu, jobs=jobs)
    in_flight.unlink(missing_ok=True)
    print(f"{time.strftime('%H:%M:%S')} {name}: exit {code}, {wall / 60:.1f} min wall, "
          f"{cpu / 60:.1f} CPU-min this run", flush=True)
    return code


def in_flight_path(times_path: Path) -> Path:
    """Where ``timed_call`` keeps the running invocation's time so far: ``times.in-flight.json``."""
    return times_path.with_name(times_path.stem + ".in-flight.json")


def tree_cpu_s(pid: int) -> float:
    """CPU seconds so far of process ``pid`` and of every descendant alive, each with its ended
    children's (a child's time reaches its parent only when it ends, and a flight's workers
    live as long as the step)."""
    try:
        root = psutil.Process(pid)
        tree = [root, *root.children(recursive=True)]
    except psutil.Error:  # it has just ended: its time is in children_cpu_s at the wait
        return 0.0
    total = 0.0
    for process in tree:
        try:
            t = process.cpu_times()
        except psutil.Error:  # ended between the listing and the reading
            continue
        total += t.user + t.system + t.children_user + t.children_system
    return total


def fold_killed(times_path: Path) -> None:
    """A killed invocation's last beat (``in_flight_path``) added to ``times_path``'s totals of
    its step, counted in its ``killed``; the in-flight file then removed."""
    in_flight = in_flight_path(times_path)
    if not in_flight.exists():
        return
    beat = json.loads(in_flight.read_text())
    add_time(times_path, beat["step"], beat["wall_s"], beat["cpu_s"], killed=True,
             jobs=beat.get("jobs"))
    in_flight.unlink()
    print(f"{beat['step']}: a killed invocation's {beat['wall_s'] / 60:.1f} min wall and "
          f"{beat['cpu_s'] / 60:.1f} CPU-min added to {times_path.name}", flush=True)


def publish(args, folder: Path, times_path: Path) -> None:
    """The flights into results/, both pages rewritten from them, results/campaign.json."""
    sys.path.insert(0, str(ROOT))
    from rovlib.studies import cache

    for _, flights, _, _ in STEPS.values():
        shutil.copyfile(folder / flights, HERE / flights)
    # campaign.json first: results/peers.py says from it how many flights flew at a time
    times = json.loads(times_path.read_text())
    write_json(HERE / "campaign.json", {
        "code": cache.code_version(), "seeds": args.seeds, "peer_seeds": args.peer_seeds,
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
                   f"{platform.python_implementation()} {platform.python_version()}",
        "times": times,
        "total_wall_s": sum(t["wall_s"] for t in times.values()),
        "total_cpu_s": sum(t["cpu_s"] for t in times.values())})
    logs = folder / "flights_orbslam3_mono_logs"
    subprocess.check_call([sys.executable, str(HERE / "publish.py"), str(HERE / "flights.csv")],
                          cwd=ROOT)
    peers = [sys.executable, str(HERE / "peers.py")]
    if logs.is_dir():
        peers += ["--summaries-from", str(logs)]
    subprocess.check_call(peers, cwd=ROOT)
    print(f"wrote results/: {', '.join(f for _, f, _, _ in STEPS.values())}, README.md's and "
          f"orbslam3.md's campaign sections, campaign.json")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5, help="rovlib's columns (default 5)")
    parser.add_argument("--peer-seeds", type=int, default=3,
                        help="each ORB-SLAM3 column (default 3: it is not deterministic)")
    parser.add_argument("--jobs", type=int, default=2, help="parallel flights of rovlib's columns")
    # 2, as rovlib's columns: a flight's CPU per loop depends on how many fly beside it, so
    # Table 6 compares columns flown alike; and on two cores the monocular step's wall time
    # falls 1.76x (docs/reproducing.md, "How long it takes")
    parser.add_argument("--peer-jobs", type=int, default=2,
                        help="parallel flights of a peer column (each is its own peer process)")
    parser.add_argument("--folder", default=str(ROOT / "build" / "campaign"))
    parser.add_argument("--duration", type=float, metavar="S",
                        help="seconds per flight (default: each scenario's own length)")
    parser.add_argument("--only", help=f"comma-separated steps of {', '.join(STEPS)}")
    parser.add_argument("--no-publish", action="store_true",
                        help="fly only; leave results/ as it is")
    args = parser.parse_args(argv)
    steps = list(STEPS) if not args.only else args.only.split(",")
    unknown = [s for s in steps if s not in STEPS]
    if unknown or min(args.seeds, args.peer_seeds, args.jobs, args.peer_jobs) < 1:
        parser.error(f"unknown step {', '.join(unknown)}; known: {', '.join(STEPS)}" if unknown
                     else "--seeds, --peer-seeds, --jobs and --peer-jobs must be at least 1")
    folder = Path(args.folder)
    folder.mkdir(parents=True, exist_ok=True)
    times_path = folder / "times.json"
    for name in steps:
        code = run_step(name, args, folder, times_path)
        if code:
            print(f"campaign stopped at {name} (exit {code}); the same command resumes it",
                  file=sys.stderr)
            return code
    if args.no_publish or steps != list(STEPS):
        print("not published: that needs every step (no --only, no --no-publish)")
        return 0
    publish(args, folder, times_path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
