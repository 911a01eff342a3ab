"""Campaigns of the paper's tables: seeded closed-loop flights, flown once, kept, found again.

A flight (``Flight``) is a table's scenario at a speed, a column, a seed; ``campaign`` flies every
flight of some tables and columns over paired seeds through an engine (``rovlib.studies.engine``),
appends each to the resumable flights file as it ends, keeps seed 0's logs, serves what the
result cache (``rovlib.studies.cache``) holds, and aggregates the rows
(``rovlib.studies.experiments.aggregate``); docs/design.md, § Campaigns.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from rovlib.live import loop, loop_settings, piloting, scoring
from rovlib.studies import cache, engine
from rovlib.core import tables as tables_module
from rovlib.core.errors import RovlibError, require_positive
from rovlib.control import missions
from rovlib.studies.comparison_columns import COLUMNS, PEER_FRONT_ENDS, column, column_settings
from rovlib.studies.experiments import TABLES, UNITS, aggregate


@dataclass(frozen=True)
class Flight:
    """One closed-loop run of a campaign: a scenario as flown (``missions.flown_as``: the
    constant rows of Tables 2-4 at a speed are one flight) at a speed, a column, a seed."""

    scenario: str
    speed: float
    column: str
    seed: int
    duration: float | None

    def key(self, code: str) -> tuple:
        return (self.scenario, f"{self.speed:g}", self.column, str(self.seed),
                "" if self.duration is None else f"{self.duration:g}", code)


FLIGHT_COLUMNS = ("scenario", "speed_m_s", "column", "seed", "duration_s", "code",
                  "iae_heading", "iae_surge", "iae_distance", "loop_ms_mean", "loop_ms_median",
                  "loop_ms_p99", "loops",
                  "vision_valid_fraction", "bottom_contacts", "peer_cpu_ms_mean",
                  "loop_cpu_ms_mean", "loop_cpu_ms_median")
# columns a flights file written by older code may lack (read as NaN)
OPTIONAL_FLIGHT_COLUMNS = ("peer_cpu_ms_mean", "loop_cpu_ms_mean", "loop_cpu_ms_median")


def flight_settings(flight: Flight, settings: loop_settings.LoopSettings) -> loop_settings.LoopSettings:
    """The settings ``flight`` flies with in a campaign of ``settings``: its column's method and
    pipeline configuration, its seed."""
    return dataclasses.replace(column_settings(flight.column, settings), seed=flight.seed)


def flight_description(flight: Flight, settings: loop_settings.LoopSettings, code: str,
                       environment: dict | None = None) -> dict:
    """Everything that determines ``flight`` in a campaign of ``settings`` flown by code version
    ``code``: the flight, every field of the settings it flies with (``flight_settings``), the
    code version, the numeric libraries' versions (``rovlib.studies.cache.environment_version``) and,
    for a peer column, the peer's (``rovlib.studies.cache.peer_version``). The result cache's key
    (``rovlib.studies.cache``)."""
    description = {  # the scenario flown: the constant rows of Tables 2-4 share one entry
        "flight": {"scenario": missions.flown_as(flight.scenario),
                   "speed_m_s": float(flight.speed),
                   "column": flight.column, "seed": int(flight.seed),
                   "duration_s": None if flight.duration is None else float(flight.duration)},
        "settings": dataclasses.asdict(flight_settings(flight, settings)), "code": code,
        "environment": cache.environment_version() if environment is None else environment}
    if COLUMNS[flight.column].config in PEER_FRONT_ENDS:
        description["peer"] = cache.peer_version()
    return description


def _fly(flight: Flight, settings: loop_settings.LoopSettings) -> tuple[Flight, loop.Log]:
    s = missions.scenario(flight.scenario, flight.speed)
    return flight, loop.run(s, flight.duration, flight_settings(flight, settings))


def _task(flight: Flight, settings: loop_settings.LoopSettings) -> tuple[Flight, loop.Log, dict]:
    """One flight as an engine runs it (``rovlib.studies.engine``), with the code version and the
    libraries of the process that flew it: a worker of a cluster may run other code."""
    flight, log = _fly(flight, settings)
    return flight, log, {"code": cache.code_version(), "environment": cache.environment_version()}


def _identity(flight: Flight, code: str) -> dict:
    """The first six ``FLIGHT_COLUMNS``: which flight, by which code."""
    return {"scenario": flight.scenario, "speed_m_s": flight.speed, "column": flight.column,
            "seed": flight.seed, "duration_s": "" if flight.duration is None else flight.duration,
            "code": code}


def _flight_row(flight: Flight, log: loop.Log, code: str) -> dict:
    """A flight's record (``FLIGHT_COLUMNS``): its IAEs, and over its loops but the first (no
    previous frame) the wall and CPU time per loop (``loop_cpu_ms``: this process's and, for a
    peer column, the peer process's; ``peer_cpu_ms_mean`` the peer's share)."""
    peer_cpu = np.asarray(log["ms_peer_cpu"][1:], float)
    cpu = np.asarray(log["loop_cpu_ms"][1:], float)
    return {**_identity(flight, code), **{f"iae_{q}": scoring.iae(log, q) for q in UNITS},
            "loop_ms_mean": float(np.mean(log["loop_ms"][1:])),
            "loop_ms_median": float(np.median(log["loop_ms"][1:])),
            "loop_ms_p99": float(np.percentile(log["loop_ms"][1:], 99)), "loops": len(log),
            "vision_valid_fraction": log.summary["vision_valid_fraction"],
            "bottom_contacts": log.summary.get("bottom_contacts", 0),
            "peer_cpu_ms_mean": float(np.nanmean(peer_cpu)) if np.isfinite(peer_cpu).any()
            else math.nan, "loop_cpu_ms_mean": float(np.mean(cpu)),
            "loop_cpu_ms_median": float(np.median(cpu))}


def _keys_file(path: Path) -> Path:
    """Beside a flights file: for each of its rows, the result-cache key of the flight it holds
    (``flight_description``): JSON lines ``{"line": N, "key": SHA-256}``, N the row's line."""
    return path.with_name(path.stem + "_keys.jsonl")


def _read_keys(path: Path) -> dict[int, str]:
    keys = {}
    if _keys_file(path).exists():
        for text in _keys_file(path).read_text().splitlines():
            try:
                entry = json.loads(text)
                keys[int(entry["line"])] = str(entry["key"])
            except (ValueError, KeyError, TypeError):
                continue  # a torn last line, from a killed campaign
    return keys


def _read_flights(path: Path, code: str, keys: dict[tuple, str] | None = None
                  ) -> dict[tuple, dict]:
    """The finished flights in ``path`` flown by this code, by ``Flight.key`` (a torn last line,
    from a killed campaign, is skipped). With ``keys`` (``Flight.key`` -> the cache key of the
    flight as this campaign would fly it), only the rows whose line ``_keys_file`` says were
    flown exactly so: a row flown with other settings is not this campaign's."""
    if not path.exists():
        return {}
    _check_flights_header(path)
    flown_as = _read_keys(path) if keys is not None else {}
    done = {}
    with open(path, newline="") as file:
        reader = csv.DictReader(file)
        for row in reader:
            if row.get("code") != code or None in row.values():
                continue
            try:
                flight = Flight(row["scenario"], float(row["speed_m_s"]), row["column"],
                                int(row["seed"]), float(row["duration_s"])
                                if row["duration_s"] else None)
                values = {k: float(row[k] if k not in OPTIONAL_FLIGHT_COLUMNS
                                   else row.get(k) or "nan") for k in FLIGHT_COLUMNS[6:]}
            except (KeyError, ValueError):
                continue
            key = flight.key(code)
            if keys is not None and (key not in keys or flown_as.get(reader.line_num) != keys[key]):
                continue
            done[key] = {**row, **values}
    return done


def _check_flights_header(path: Path) -> None:
    """A RovlibError naming ``path`` unless it is empty or a flights file (its header has every
    column but the optional ones, as older code wrote them): flights are appended to it, and a
    foreign CSV given as --flights (a truth.csv, another study's table) must not be written into."""
    try:
        with open(path, newline="") as file:
            header = next(csv.reader(file), None)
    except (OSError, UnicodeDecodeError, csv.Error) as error:
        raise RovlibError(f"flights file {path} cannot be read: {error}") from None
    required = [c for c in FLIGHT_COLUMNS if c not in OPTIONAL_FLIGHT_COLUMNS]
    missing = [c for c in required if header is not None and c not in header]
    if missing:
        raise RovlibError(f"{path} is not a flights file: its header lacks "
                          f"{', '.join(missing[:4])}{' ...' if len(missing) > 4 else ''} "
                          f"(give a new --flights file, or one rovlib experiment wrote)")


class _FlightsFile:
    """Appending to a flights file: one CSV row per finished flight, flushed at once, its cache
    key beside it (``_keys_file``) and seed 0's log in ``FLIGHTS_logs/``. A torn last line left
    by a killed campaign is ended first, so that it stays a line of its own."""

    def __init__(self, path: Path | None, code: str):
        self.path, self.code = path, code
        self.log_dir = None if path is None else path.with_name(path.stem + "_logs")
        self.file = self.keys = None

    def __enter__(self):
        return self

    def _open(self):
        self.file = open(self.path, "a+", newline="")
        self.file.seek(0)
        text = self.file.read()
        self.header = FLIGHT_COLUMNS
        if not text:
            csv.writer(self.file).writerow(FLIGHT_COLUMNS)
            text = "\n"
        else:  # a file begun by older code keeps its own columns
            self.header = tuple(next(csv.reader([text.splitlines()[0]]), FLIGHT_COLUMNS))
            if not text.endswith("\n"):
                self.file.write("\n")
                text += "\n"
        self.lines = text.count("\n")
        self.keys = open(_keys_file(self.path), "a+")
        self.keys.seek(0)
        kept = self.keys.read()
        if kept and not kept.endswith("\n"):
            self.keys.write("\n")

    def append(self, flight: Flight, row: dict, key: str, log: loop.Log | None = None) -> None:
        if self.path is None:
            return
        if self.file is None:
            self._open()
        csv.DictWriter(self.file, self.header, extrasaction="ignore").writerow(
            {k: tables_module._cell(v) for k, v in row.items()})
        self.file.flush()
        self.lines += 1
        self.keys.write(json.dumps({"line": self.lines, "key": key}) + "\n")
        self.keys.flush()
        if log is not None:
            _save_log(self.log_dir, flight, self.code, log, key)

    def __exit__(self, *exc):
        for handle in (self.file, self.keys):
            if handle is not None:
                handle.close()


def _log_file(log_dir: Path, flight: Flight, code: str) -> Path:
    return log_dir / ("_".join(flight.key(code)).replace("/", "-") + ".npz")


def _save_log(log_dir: Path, flight: Flight, code: str, log: loop.Log, key: str) -> None:
    """Seed 0's log with its cache key, written through a temporary file (a killed campaign
    leaves no torn log)."""
    cache.write_npz(_log_file(log_dir, flight, code),
                    {**cache.log_arrays(log), "cache_key": np.array(key)})


def _load_log(log_dir: Path, flight: Flight, code: str, key: str) -> loop.Log | None:
    """The log kept for ``flight`` if it was flown as cache key ``key`` says."""
    target = _log_file(log_dir, flight, code)
    arrays = cache.read_npz(target) if target.exists() else None
    if arrays is None or str(arrays.get("cache_key", "")) != key:
        return None
    return cache.log_from(arrays)


def campaign(tables=tuple(TABLES), columns=("stereo-fast",), seeds: int = 1,
             duration: float | None = None, settings: loop_settings.LoopSettings = loop_settings.LoopSettings(),
             n_jobs: int = 1, flights_path=None, logs: dict | None = None,
             progress: bool = False, scheduler: str | None = None
             ) -> tuple[list[dict], list[dict]]:
    """Tables ``tables`` (2-5) for every column of ``columns`` over seeds 0..``seeds``-1.

    Every flight (scenario × speed × column × seed; Table 5's three rows share one flight, and
    so do the constant rows of Tables 2-4 at a speed, ``missions.SAME_FLIGHT``) is one task
    and one row of the flights returned and written,
    all of them in one pool so that both cores stay busy: ``n_jobs`` joblib processes, or with ``scheduler`` a Dask cluster (``"local"``: a loopback ``LocalCluster`` of ``n_jobs``
    workers; ``"tcp://HOST:PORT"``: a running one; ``rovlib.studies.engine``). A flight already in the
    result cache (``rovlib.studies.cache``: keyed by the flight, every field of the settings it flies
    with, and the code version) is not flown again. With ``flights_path`` each finished flight
    is appended to that CSV at once (``FLIGHT_COLUMNS``), and flights already there, flown by
    the same code with the same settings, are not flown again: a killed campaign resumes.
    Seed 0's logs are kept beside it (``FLIGHTS_logs/``, one ``.npz`` per flight) for the plots.
    ``logs``, if given, receives seed 0's log per (table, column, condition).
    Returns (the paper's rows: ``aggregate``, the flight rows: one per flight)."""
    for table in tables:
        if table not in TABLES:
            raise RovlibError(f"table must be one of {', '.join(map(str, TABLES))}, got {table!r}")
    names = [column(c).name for c in columns]
    if int(seeds) < 1:
        raise RovlibError(f"seeds must be at least 1, got {seeds!r}")
    if duration is not None:
        require_positive("duration", duration)
    engine.check_jobs(n_jobs)
    if scheduler is not None:
        scheduler = engine.check_scheduler(scheduler)
    settings.check()
    code = cache.code_version()
    path = None if flights_path is None else tables_module.check_csv_path(flights_path,
                                                                           "flights file")
    # one flight per scenario as flown: the constant rows of Tables 2-4 at a speed are one
    wanted = list(dict.fromkeys(
        Flight(missions.flown_as(r.scenario), r.speed, name, seed, duration)
        for seed in range(int(seeds)) for name in names for t in tables for r in TABLES[t]))
    environment = cache.environment_version()
    described = {f: flight_description(f, settings, code, environment) for f in wanted}
    keys = {f: cache.digest(described[f]) for f in wanted}
    done = {} if path is None else _read_flights(path, code, {f.key(code): keys[f]
                                                                for f in wanted})
    log_wanted = {f for f in wanted if f.seed == 0 and logs is not None}
    rows, kept_logs, served = _reused(wanted, done, described, keys, log_wanted, path, code)
    # a flight kept in the file is flown again only when its log is wanted and was not kept
    todo = [f for f in wanted if f not in rows or (f in log_wanted and f not in kept_logs)]
    if any(COLUMNS[f.column].config in PEER_FRONT_ENDS for f in todo):
        # once, here: a missing peer is one line naming make peers before any flight, and the
        # parallel flights do not race to build the vocabulary
        resolved = piloting.with_peer_vocabulary(dataclasses.replace(settings,
                                                                 method="orbslam3-stereo"))
        settings = dataclasses.replace(settings, vocabulary=resolved.vocabulary)
    if progress:
        from_file = sum(f.key(code) in done and f not in todo for f in wanted)
        print(f"{len(wanted)} flights: {from_file} from the flights file, {len(served)} from "
              f"the result cache, {len(todo)} to fly", file=sys.stderr)
    with _FlightsFile(path, code) as flights_file:
        for f, log in served:  # from the cache: the flights file is this campaign's record
            flights_file.append(f, rows[f], keys[f], log)
        results = engine.run(_task, [(f, settings) for f in todo], n_jobs, scheduler)
        try:
            ours = {"code": code, "environment": environment}
            for flight, log, theirs in tqdm(results, total=len(todo), desc="flights",
                                            disable=not progress or not todo):
                if theirs != ours:
                    raise RovlibError(
                        f"a worker flew {flight.column} {flight.scenario} with rovlib code "
                        f"{theirs['code']} on {theirs['environment']}, but this campaign runs "
                        f"{code} on {ours['environment']}: install the same rovlib and "
                        f"requirements.lock on every worker")
                row = _flight_row(flight, log, code)
                kept = log if flight.seed == 0 else None
                _keep(described[flight], row, kept)
                if flight.key(code) not in done:
                    flights_file.append(flight, row, keys[flight], kept)
                rows[flight] = row
                if kept is not None:
                    kept_logs[flight] = log
        finally:
            results.close()
    if logs is not None:
        for flight, log in kept_logs.items():
            for t in tables:
                for r in TABLES[t]:
                    if (missions.flown_as(r.scenario), r.speed) == (flight.scenario,
                                                                     flight.speed):
                        logs[(t, flight.column, r.condition)] = log
    flights = [rows[f] for f in wanted]
    return aggregate(flights, tables, names), flights


def _reused(wanted, done, described, keys, log_wanted, path, code):
    """What a campaign need not fly: rows from its flights file (``done``), with their logs
    where kept, then from the result cache. Returns (rows by flight, seed 0's logs by flight,
    the flights served by the cache with their logs: the flights file does not have them)."""
    log_dir = None if path is None else path.with_name(path.stem + "_logs")
    rows, kept_logs, served = {}, {}, []
    for f in wanted:
        if f.key(code) in done:
            rows[f] = done[f.key(code)]
            log = _load_log(log_dir, f, code, keys[f]) if f in log_wanted else None
            if log is not None:
                kept_logs[f] = log
    for f in wanted:
        if f in rows and (f not in log_wanted or f in kept_logs):
            continue
        entry = cache.load(described[f])
        if entry is not None and (f not in log_wanted or entry.log is not None):
            if f not in rows:
                rows[f] = {**_identity(f, code), **entry.values}
                served.append((f, entry.log))
            if entry.log is not None and f.seed == 0:
                kept_logs[f] = entry.log
    return rows, kept_logs, served


def _keep(description: dict, row: dict, log: loop.Log | None) -> None:
    """A flown flight into the result cache; a cache that cannot be written is said, not fatal."""
    try:
        cache.store(description, {k: row[k] for k in FLIGHT_COLUMNS[6:]}, log)
    except OSError as error:
        warnings.warn(f"rovlib: flight not kept in the result cache: {error}", stacklevel=3)


def run_table(table: int, seeds: int = 1, method: str = "stereo", duration: float | None = None,
              settings: loop_settings.LoopSettings = loop_settings.LoopSettings(), n_jobs: int = 1,
              logs: dict | None = None, scheduler: str | None = None) -> list[dict]:
    """The rows of paper table ``table`` (2-5) for column ``method``: mean and spread of our IAE
    over ``seeds`` seeded runs, beside the paper's (``campaign``: the result cache, ``n_jobs``,
    ``scheduler``). ``logs``, if given, receives seed 0's log per row (keyed by condition)."""
    flown = {} if logs is not None else None
    rows, _ = campaign((table,), (method,), seeds, duration, settings, n_jobs, logs=flown,
                       scheduler=scheduler)
    if logs is not None:
        logs.update({c: log for (t, m, c), log in flown.items()})
    return rows
