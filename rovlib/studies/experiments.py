"""The paper's pool experiments rerun in the simulator: Tables 2–6 (paper §3.1–3.4).

Each row of a table is a scenario (``rovlib.control.missions``) flown in closed loop
(``rovlib.live.loop``) with one of the paper's four measurement methods in the loop — its stereo
vision, or the analogues of its "SLAM lasers", "SLAM stereo" and "SLAM IMU" set-ups
(``rovlib.methods``), or the real ORB-SLAM3 stereo as an external peer process (column
``orbslam3-stereo``, "SLAM stereo" itself, beside its analogue ``stereo-vo``) — and the IAE
of the controlled quantity against the truth; Table 6 is the mean time of the loop's own work
(vision + filters + controllers, not rendering) per method. Runs are seeded and independent, so
rows × seeds are independent tasks (``rovlib.studies.engine``: ``n_jobs`` joblib processes here, or a Dask
cluster), and a finished flight is kept in the result cache (``rovlib.studies.cache``) under everything
that determines it (docs/design.md, § Campaigns).

The paper's numbers are beside ours, but they are not the same measurement: the paper gives
neither the durations nor the setpoint profiles of its runs, nor the units of its IAE, so only the
ranking between conditions and methods is comparable, not the magnitudes. Two readings of the
printed tables: Table 2's and Table 5's heading values are printed "58,823" — read here as 58.823
(a decimal comma, as in the authors' Polish typesetting; as thousands they would be two orders
above every other entry) — and Table 5's stereo distance entry 1283.5 is out of line with Table 4
(120–130) and is likely 128.35 (docs/design.md, § Tables); it is kept as printed and flagged.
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
from scipy import stats
from tqdm.auto import tqdm

from rovlib.live import loop
from rovlib.studies import cache, engine
from rovlib.vision import pipeline
from rovlib.core import tables as tables_module
from rovlib.core.errors import RovlibError, require_positive
from rovlib.control import missions

METHODS = ("stereo", "laser", "stereo-vo", "imu")  # the paper's four columns, in its order
UNITS = {"heading": "deg s", "surge": "m", "distance": "m s"}
CSV_COLUMNS = ("table", "condition", "method", "front_end", "iae", "iae_std", "ci95", "seeds",
               "unit", "paper_iae", "loop_ms_mean", "bottom_contacts")
PAPER_TABLE6_MS = {"stereo": 176.0, "laser": 153.0, "stereo-vo": 191.0, "imu": 143.0}
PAPER_NAMES = {"stereo": "stereo vision", "laser": "SLAM lasers", "stereo-vo": "SLAM stereo",
               "imu": "SLAM IMU"}


@dataclass(frozen=True)
class Row:
    """One row of a paper table: its condition, the scenario that reruns it, and the paper's IAE."""

    condition: str
    scenario: str
    speed: float
    quantity: str
    paper: tuple[float, float, float, float]  # stereo, SLAM lasers, SLAM stereo, SLAM IMU
    note: str = ""


TABLES: dict[int, tuple[Row, ...]] = {
    2: (Row("u = 0.1 m/s, variable heading", "variable-heading", 0.1, "heading",
            (58.823, 93.058, 73.005, 67.244), "printed 58,823 etc.: read as decimal commas"),
        Row("u = 0.2 m/s, variable heading", "variable-heading", 0.2, "heading",
            (56.344, 89.976, 68.679, 66.995), "decimal commas"),
        Row("u = 0.1 m/s, constant heading", "constant-heading", 0.1, "heading",
            (28.432, 51.234, 35.244, 31.556), "decimal commas"),
        Row("u = 0.2 m/s, constant heading", "constant-heading", 0.2, "heading",
            (27.564, 47.564, 49.567, 34.773), "decimal commas")),
    3: (Row("u = 0.1 m/s, variable course", "variable-surge", 0.1, "surge", (39.2, 43.5, 62.4, 73.4)),
        Row("u = 0.2 m/s, variable course", "variable-surge", 0.2, "surge", (31.1, 35.2, 44.6, 54.2)),
        Row("u = 0.1 m/s, constant course", "constant-surge", 0.1, "surge", (21.2, 24.6, 31.7, 32.8)),
        Row("u = 0.2 m/s, constant course", "constant-surge", 0.2, "surge", (18.9, 21.3, 25.3, 25.3))),
    4: (Row("u = 0.1 m/s, variable distance", "variable-distance", 0.1, "distance",
            (120.5, 187.9, 191.6, 168.7)),
        Row("u = 0.2 m/s, variable distance", "variable-distance", 0.2, "distance",
            (130.3, 189.8, 199.7, 169.8)),
        Row("u = 0.1 m/s, constant distance", "constant-distance", 0.1, "distance",
            (63.5, 77.1, 90.2, 137.5)),
        Row("u = 0.2 m/s, constant distance", "constant-distance", 0.2, "distance",
            (65.2, 88.5, 90.3, 141.8))),
    5: (Row("heading control, variable distance, variable speed", "combined", 0.2, "heading",
            (57.268, 90.098, 68.728, 66.870), "decimal commas"),
        Row("surge control, variable heading, variable distance", "combined", 0.2, "surge",
            (34.1, 41.2, 46.2, 71.8)),
        Row("distance control, variable heading, variable speed", "combined", 0.2, "distance",
            (1283.5, 182.2, 196.3, 178.2), "stereo entry 1283.5 likely 128.35 (misprint)")),
}


@dataclass(frozen=True)
class Column:
    """One column of the comparison: a measurement method on a named front end.

    ``method`` is a ``rovlib.live.loop.VISION_METHODS`` name, ``config`` one of ``CONFIGS`` (the
    pipeline configuration its front end runs), ``paper`` the paper's column it reruns."""

    name: str
    method: str
    config: str
    paper: str
    description: str


CONFIGS = {"paper": pipeline.PAPER, "descriptor": pipeline.DESCRIPTOR, "fast": pipeline.FAST}
# front ends that are not rovlib's pipeline: the real ORB-SLAM3, an external GPL-3.0 peer process
# (``rovlib.methods.orbslam3``, ``make peers``) with its own ORB extractor, the project's own vocabulary
# and loop closing off
PEER_FRONT_ENDS = ("orbslam3",)
# Every column says its front end. The three comparison methods need every frame's ORB
# descriptors (keyframe and monocular matching), so they run on the descriptor front end;
# ``stereo-descriptor`` is the paper's method on that same front end, the fair comparison with
# them, and ``stereo-paper`` the paper's method exactly as it describes it (§2.3).
COLUMNS = {c.name: c for c in (
    Column("stereo-paper", "stereo", "paper", "stereo",
           "the paper's pipeline: ORB in every frame, whole-row block matching, Jacobian at the "
           "current frame"),
    Column("stereo-descriptor", "stereo", "descriptor", "stereo",
           "ORB in every frame, block matching near the last distance, mean Jacobian: the "
           "comparison methods' front end"),
    Column("stereo-fast", "stereo", "fast", "stereo",
           "rovlib's default: KLT tracking at half resolution, FAST top-up"),
    Column("laser", "laser", "descriptor", "laser", "mono ORB scaled by two laser dots (eq. 1)"),
    Column("stereo-vo", "stereo-vo", "descriptor", "stereo-vo",
           "keyframe stereo VO: PnP + RANSAC, pose differencing"),
    Column("imu", "imu", "descriptor", "imu", "mono ORB scaled by a visual-inertial filter"),
    Column("orbslam3-stereo", "orbslam3-stereo", "orbslam3", "stereo-vo",
           "the real ORB-SLAM3 1.0 stereo (external GPL-3.0 peer process, the project's own "
           "vocabulary, loop closing off): velocity from consecutive poses, distance the median "
           "depth of the tracked map points"),
    Column("orbslam3-mono-laser", "orbslam3-mono-laser", "orbslam3", "laser",
           "the real ORB-SLAM3 1.0 monocular at 20 frames/s (the loop at 5 Hz), its scale from "
           "the two laser dots (eq. 1), after an initialisation phase"),
    Column("orbslam3-mono-imu", "orbslam3-mono-imu", "orbslam3", "imu",
           "the real ORB-SLAM3 1.0 monocular-inertial at 20 frames/s (the loop at 5 Hz), fed the "
           "100 Hz accelerometer and gyro, valid 15 s after its inertial initialisation"),
)}
# the columns that need no peer process: what ``all`` means, flown anywhere rovlib installs
ROVLIB_COLUMNS = tuple(name for name, c in COLUMNS.items() if c.config not in PEER_FRONT_ENDS)
ALIASES = {"stereo": "stereo-fast"}  # the loop's own name for its default


def column(name: str) -> Column:
    """The column called ``name`` (or an alias of one); an unknown name lists the known."""
    name = ALIASES.get(name, name)
    if name not in COLUMNS:
        raise RovlibError(f"unknown method {name!r}; known: {', '.join(COLUMNS)}, "
                          f"{', '.join(ALIASES)}, all")
    return COLUMNS[name]


def column_settings(name: str, settings: loop.LoopSettings = loop.LoopSettings()
                    ) -> loop.LoopSettings:
    """``settings`` with the method and the pipeline configuration of column ``name``."""
    c = column(name)
    return dataclasses.replace(settings, method=c.method,
                               pipeline=CONFIGS.get(c.config, settings.pipeline))


@dataclass(frozen=True)
class Flight:
    """One closed-loop run of a campaign: a scenario at a speed, a column, a seed."""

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
                  "loop_cpu_ms_mean")
# columns a flights file written by older code may lack (read as NaN)
OPTIONAL_FLIGHT_COLUMNS = ("peer_cpu_ms_mean", "loop_cpu_ms_mean")


def flight_settings(flight: Flight, settings: loop.LoopSettings) -> loop.LoopSettings:
    """The settings ``flight`` flies with in a campaign of ``settings``: its column's method and
    pipeline configuration, its seed."""
    return dataclasses.replace(column_settings(flight.column, settings), seed=flight.seed)


def flight_description(flight: Flight, settings: loop.LoopSettings, code: str,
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


def _fly(flight: Flight, settings: loop.LoopSettings) -> tuple[Flight, loop.Log]:
    s = missions.scenario(flight.scenario, flight.speed)
    return flight, loop.run(s, flight.duration, flight_settings(flight, settings))


def _task(flight: Flight, settings: loop.LoopSettings) -> tuple[Flight, loop.Log, dict]:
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
    peer_cpu = np.asarray(log["ms_peer_cpu"][1:], float)
    return {**_identity(flight, code), **{f"iae_{q}": loop.iae(log, q) for q in UNITS},
            "loop_ms_mean": float(np.mean(log["loop_ms"][1:])),
            "loop_ms_median": float(np.median(log["loop_ms"][1:])),
            "loop_ms_p99": float(np.percentile(log["loop_ms"][1:], 99)), "loops": len(log),
            "vision_valid_fraction": log.summary["vision_valid_fraction"],
            "bottom_contacts": log.summary.get("bottom_contacts", 0),
            "peer_cpu_ms_mean": float(np.nanmean(peer_cpu)) if np.isfinite(peer_cpu).any()
            else math.nan, "loop_cpu_ms_mean": float(np.mean(log["loop_cpu_ms"][1:]))}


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
             duration: float | None = None, settings: loop.LoopSettings = loop.LoopSettings(),
             n_jobs: int = 1, flights_path=None, logs: dict | None = None,
             progress: bool = False, scheduler: str | None = None
             ) -> tuple[list[dict], list[dict]]:
    """Tables ``tables`` (2-5) for every column of ``columns`` over seeds 0..``seeds``-1.

    Every flight (scenario × speed × column × seed; Table 5's three rows share one flight, and
    so do the constant rows of Tables 2-4 at a speed, ``missions.SAME_FLIGHT``) is one task,
    all of them in one pool so that both cores stay busy: ``n_jobs`` joblib processes, or with ``scheduler`` a Dask cluster (``"local"``: a loopback ``LocalCluster`` of ``n_jobs``
    workers; ``"tcp://HOST:PORT"``: a running one; ``rovlib.studies.engine``). A flight already in the
    result cache (``rovlib.studies.cache``: keyed by the flight, every field of the settings it flies
    with, and the code version) is not flown again. With ``flights_path`` each finished flight
    is appended to that CSV at once (``FLIGHT_COLUMNS``), and flights already there, flown by
    the same code with the same settings, are not flown again: a killed campaign resumes.
    Seed 0's logs are kept beside it (``FLIGHTS_logs/``, one ``.npz`` per flight) for the plots.
    ``logs``, if given, receives seed 0's log per (table, column, condition).
    Returns (table rows: ``aggregate``, flight rows)."""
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
    wanted = list(dict.fromkeys(
        Flight(r.scenario, r.speed, name, seed, duration)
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
        resolved = loop.with_peer_vocabulary(dataclasses.replace(settings,
                                                                 method="orbslam3-stereo"))
        settings = dataclasses.replace(settings, vocabulary=resolved.vocabulary)
    shared = {}  # one flight for the rows that share it (``missions.SAME_FLIGHT``)
    for f in todo:
        shared.setdefault(dataclasses.replace(f, scenario=missions.flown_as(f.scenario)),
                          []).append(f)
    if progress:
        from_file = sum(f.key(code) in done and f not in todo for f in wanted)
        print(f"{len(wanted)} flights: {from_file} from the flights file, {len(served)} from "
              f"the result cache, {len(todo)} to score from {len(shared)} to fly",
              file=sys.stderr)
    with _FlightsFile(path, code) as flights_file:
        for f, log in served:  # from the cache: the flights file is this campaign's record
            flights_file.append(f, rows[f], keys[f], log)
        results = engine.run(_task, [(f, settings) for f in shared], n_jobs, scheduler)
        try:
            ours = {"code": code, "environment": environment}
            for flown, log, theirs in tqdm(results, total=len(shared), desc="flights",
                                           disable=not progress or not shared):
                if theirs != ours:
                    raise RovlibError(
                        f"a worker flew {flown.column} {flown.scenario} with rovlib code "
                        f"{theirs['code']} on {theirs['environment']}, but this campaign runs "
                        f"{code} on {ours['environment']}: install the same rovlib and "
                        f"requirements.lock on every worker")
                for flight in shared[flown]:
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
                    if (r.scenario, r.speed) == (flight.scenario, flight.speed):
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


def aggregate(flights: list[dict], tables=tuple(TABLES), columns=None) -> list[dict]:
    """One row per paper row and column: the mean IAE over the seeds flown, its standard
    deviation and the half-width of its 95 % interval (Student's t), beside the paper's value."""
    columns = columns or list(dict.fromkeys(f["column"] for f in flights))
    out = []
    for table in tables:
        for c in columns:
            for r in TABLES[table]:
                runs = [f for f in flights if f["column"] == c and f["scenario"] == r.scenario
                        and float(f["speed_m_s"]) == r.speed]
                if not runs:
                    continue
                values = np.array([float(f[f"iae_{r.quantity}"]) for f in runs])
                paper_column = METHODS.index(COLUMNS[c].paper)
                out.append({"table": table, "condition": r.condition, "method": c,
                            "scenario": r.scenario, "speed_m_s": r.speed, "quantity": r.quantity,
                            "iae": float(values.mean()), "iae_std": _std(values),
                            "ci95": _half_width(values), "seeds": len(values),
                            "unit": UNITS[r.quantity], "paper_iae": r.paper[paper_column],
                            "note": r.note, "front_end": COLUMNS[c].config,
                            "loop_ms_mean": float(np.mean([float(f["loop_ms_mean"])
                                                           for f in runs])),
                            "bottom_contacts": int(sum(float(f["bottom_contacts"])
                                                       for f in runs))})
    return out


def _std(values: np.ndarray) -> float:
    return float(values.std(ddof=1)) if len(values) > 1 else 0.0


def _half_width(values: np.ndarray) -> float:
    """Half-width of the 95 % interval of the mean (Student's t); NaN for one value."""
    if len(values) < 2:
        return math.nan
    return float(stats.t.ppf(0.975, len(values) - 1) * values.std(ddof=1) / math.sqrt(len(values)))


def ratios(rows: list[dict], key: str = "iae") -> dict[str, float]:
    """The ratios between rows of Tables 2-5 that a ranking rests on, by name, from one column's
    table rows (``run_table``, ``aggregate``; ``key="paper_iae"`` for the paper's numbers):
    ``"T2 variable/constant at 0.1 m/s"`` (and 0.2; likewise T3, T4), ``"T2 variable, 0.2/0.1
    m/s"`` (and constant; likewise T3, T4), and ``"T5 heading/variable at 0.2 m/s"`` (surge,
    distance: each combined row over the variable row of its own table at 0.2 m/s). Ratios whose
    rows are missing are left out."""
    value = {(r["table"], r["condition"]): float(r[key]) for r in rows}
    kind = {}  # (table, "variable" | "constant", speed) -> value
    for table in (2, 3, 4):
        for spec in TABLES[table]:
            if (table, spec.condition) in value:
                kind[(table, spec.scenario.split("-")[0], spec.speed)] = value[(table, spec.condition)]
    out = {}
    for table in (2, 3, 4):
        for speed in (0.1, 0.2):
            if (table, "variable", speed) in kind and (table, "constant", speed) in kind:
                out[f"T{table} variable/constant at {speed:g} m/s"] = (
                    kind[(table, "variable", speed)] / kind[(table, "constant", speed)])
        for k in ("variable", "constant"):
            if (table, k, 0.1) in kind and (table, k, 0.2) in kind:
                out[f"T{table} {k}, 0.2/0.1 m/s"] = kind[(table, k, 0.2)] / kind[(table, k, 0.1)]
    own_table = {"heading": 2, "surge": 3, "distance": 4}
    for spec in TABLES[5]:
        variable = (own_table[spec.quantity], "variable", 0.2)
        if (5, spec.condition) in value and variable in kind:
            out[f"T5 {spec.quantity}/variable at 0.2 m/s"] = value[(5, spec.condition)] / kind[variable]
    return out


def paired_difference(flights: list[dict], first: str, second: str, table: int,
                      condition: str) -> dict:
    """IAE of column ``first`` minus ``second`` on one paper row, seed by seed (the same seed is
    the same world, sensors and noise for both): mean, 95 % interval, and whether the interval
    excludes zero (the difference is larger than the spread between seeds)."""
    row = next(r for r in TABLES[table] if r.condition == condition)

    def by_seed(name):
        return {int(f["seed"]): float(f[f"iae_{row.quantity}"]) for f in flights
                if f["column"] == name and f["scenario"] == row.scenario
                and float(f["speed_m_s"]) == row.speed}

    a, b = by_seed(first), by_seed(second)
    seeds = sorted(set(a) & set(b))
    d = np.array([a[s] - b[s] for s in seeds])
    half = _half_width(d) if len(d) else math.nan
    mean = float(d.mean()) if len(d) else math.nan
    return {"table": table, "condition": condition, "first": first, "second": second,
            "seeds": len(d), "difference": mean, "ci95": half,
            "significant": bool(len(d) > 1 and abs(mean) > half)}


def compare_columns(flights: list[dict], first: str, second: str,
                    tables=tuple(TABLES)) -> list[dict]:
    """``paired_difference`` of ``first`` − ``second`` on every row of ``tables`` both flew."""
    flown = {(f["column"], f["scenario"], float(f["speed_m_s"])) for f in flights}
    return [paired_difference(flights, first, second, t, r.condition)
            for t in tables for r in TABLES[t]
            if {(first, r.scenario, r.speed), (second, r.scenario, r.speed)} <= flown]


def one_seed_ranking(rows: list[dict], first: str, second: str, tie: float) -> dict[str, int]:
    """Over the rows (``aggregate``) both columns have: how often ``first``'s IAE is lower than
    ``second``'s, higher, or within ``tie`` of the larger (for one seed, where no interval can
    decide, and a column whose own run-to-run spread is known, such as ORB-SLAM3's)."""
    iae = {(r["table"], r["condition"], r["method"]): r["iae"] for r in rows}
    counts = {"lower": 0, "higher": 0, "within": 0, "rows": 0}
    for (table, condition, method), ours in iae.items():
        if method != first or (table, condition, second) not in iae:
            continue
        theirs = iae[(table, condition, second)]
        counts["rows"] += 1
        if abs(ours - theirs) <= tie * max(abs(ours), abs(theirs)):
            counts["within"] += 1
        else:
            counts["lower" if ours < theirs else "higher"] += 1
    return counts


def comparison_markdown(differences: list[dict]) -> str:
    """Markdown: per row, the paired IAE difference with its 95 % interval and the verdict."""
    lines = ["| table | condition | first − second | 95 % interval | seeds | verdict |",
             "|---|---|---|---|---|---|"]
    for d in differences:
        if d["seeds"] < 2:
            verdict = "one seed: no interval"
        elif not d["significant"]:
            verdict = "within the spread"
        else:
            verdict = f"{d['first'] if d['difference'] < 0 else d['second']} better"
        half = "–" if not np.isfinite(d["ci95"]) else f"± {d['ci95']:.2g}"
        lines.append(f"| {d['table']} | {d['condition']} | {d['difference']:+.4g} | {half} | "
                     f"{d['seeds']} | {verdict} |")
    return "\n".join(lines)


def run_table(table: int, seeds: int = 1, method: str = "stereo", duration: float | None = None,
              settings: loop.LoopSettings = loop.LoopSettings(), n_jobs: int = 1,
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


def parse_methods(text: str) -> list[str]:
    """Column names of ``COLUMNS``, comma-separated, -> the list of column names. ``all`` is
    rovlib's own columns (``ROVLIB_COLUMNS``: no peer process needed, so ``all`` means the same
    with or without ``make peers``); ``all,orbslam3-stereo`` adds the real ORB-SLAM3."""
    names = [n.strip() for n in str(text).split(",") if n.strip()] or [str(text)]
    out = []
    for name in names:
        out += list(ROVLIB_COLUMNS) if name == "all" else [column(name).name]
    return list(dict.fromkeys(out))


def _label(name: str) -> str:
    """The column with its front end, and for a SLAM column whether it is the real system or
    rovlib's analogue of it."""
    c = column(name)
    if c.config in PEER_FRONT_ENDS:
        return f"{c.name} (the real ORB-SLAM3; paper: {PAPER_NAMES[c.paper]})"
    analogue = ", rovlib's analogue" if c.paper != "stereo" else ""
    return f"{c.name} ({c.config} front end{analogue}; paper: {PAPER_NAMES[c.paper]})"


def side_by_side(rows: list[dict], flights: list[dict] | None = None) -> str:
    """Markdown: one line per paper row, for every column our mean IAE ± the half-width of its 95 %
    interval (with more than one seed) and the paper's value in brackets. With ``flights``
    (``campaign``'s flight rows) and more than one seed, every column after the first also says
    whether its difference from the first is larger than the spread between seeds: ``↓`` lower
    IAE, ``↑`` higher (the 95 % interval of the paired difference, ``paired_difference``,
    excludes zero), ``≈`` within the spread."""
    methods = list(dict.fromkeys(r["method"] for r in rows))
    by_key = {(r["table"], r["condition"], r["method"]): r for r in rows}
    head = "| table | condition | unit | " + " | ".join(_label(m) for m in methods) + " |"
    lines = [head, "|---|---|---|" + "---|" * len(methods)]
    judged = False
    for table, condition in dict.fromkeys((r["table"], r["condition"]) for r in rows):
        cells = []
        for m in methods:
            r = by_key.get((table, condition, m))
            if r is None:
                cells.append("–")
                continue
            spread = f" ± {r['ci95']:.2g}" if r.get("seeds", 1) > 1 else ""
            verdict = ""
            if flights is not None and m != methods[0] and r.get("seeds", 1) > 1 \
                    and (table, condition, methods[0]) in by_key:
                d = paired_difference(flights, m, methods[0], table, condition)
                if d["seeds"] > 1:
                    judged = True
                    verdict = " " + ("≈" if not d["significant"]
                                     else "↓" if d["difference"] < 0 else "↑")
            cells.append(f"{r['iae']:.4g}{spread} ({r['paper_iae']:g}){verdict}")
        unit = next(r["unit"] for r in rows if r["condition"] == condition)
        lines.append(f"| {table} | {condition} | {unit} | " + " | ".join(cells) + " |")
    seeds = sorted({r.get("seeds", 1) for r in rows})
    lines.append(f"\nMean IAE over {', '.join(map(str, seeds))} seed(s)"
                 + (" ± half-width of the 95 % interval of the mean" if max(seeds) > 1 else "")
                 + "; the paper's value in brackets.")
    if judged:
        lines.append(f"Against {methods[0]}, seed by seed: ↓ lower IAE and ↑ higher beyond the "
                     f"spread between seeds (the 95 % interval of the paired difference excludes "
                     f"zero), ≈ within the spread.")
    return "\n".join(lines)


def loop_times(flights: list[dict], methods=None) -> dict[str, dict]:
    """Table 6: the loop's own time (vision + filters + controllers, not rendering) per column
    over every flight of ``flights`` (``campaign``'s flight rows): the mean over every loop, the
    median of the flights' medians and the largest of their p99s; and the loop's CPU time, the
    mean over every loop (``cpu_ms``; NaN for flights of older code, which did not measure it)."""
    out = {}
    for method in methods or list(dict.fromkeys(f["column"] for f in flights)):
        runs = [f for f in flights if f["column"] == method]
        if runs:
            loops = np.array([float(f["loops"]) - 1 for f in runs])
            means = np.array([float(f["loop_ms_mean"]) for f in runs])
            out[method] = {"mean_ms": float(np.sum(means * loops) / np.sum(loops)),
                           "cpu_ms": _weighted(runs, "loop_cpu_ms_mean", loops),
                           "peer_cpu_ms": _weighted(runs, "peer_cpu_ms_mean", loops),
                           "median_ms": float(np.median([float(f["loop_ms_median"])
                                                         for f in runs])),
                           "p99_ms": float(max(float(f["loop_ms_p99"]) for f in runs)),
                           "loops": int(loops.sum()), "flights": len(runs),
                           "paper_ms": PAPER_TABLE6_MS[column(method).paper]}
    return out


def _weighted(runs: list[dict], key: str, loops: np.ndarray) -> float:
    """The mean per loop of the flights' ``key`` (a per-flight mean) over the flights that have
    it, weighted by their loops; NaN if none has."""
    values = np.array([float(f.get(key, math.nan) or math.nan) for f in runs])
    kept = np.isfinite(values)
    return float(np.sum(values[kept] * loops[kept]) / np.sum(loops[kept])) if kept.any() \
        else math.nan


def table6_markdown(times: dict[str, dict]) -> str:
    """Table 6 beside the paper's (its i7-6700HQ laptop; ours: this machine). The loop time is
    wall time, which grows when other processes share the cores (a campaign's own workers, or
    notebooks run side by side); ``CPU per loop`` is this process's CPU time for the same work,
    which does not, and is what compares columns flown at different times. A peer column's
    loop waits for the peer, so its loop time is the peer's wall time plus the rest of the loop;
    ``peer CPU`` is the peer process's CPU per loop over all its threads (ORB-SLAM3's local
    mapping runs beside tracking; a monocular peer tracks four frames a loop), "–" for rovlib's
    in-process columns."""
    def cell(value):
        return "–" if not np.isfinite(value) else f"{value:.1f}"
    lines = ["| method | mean loop [ms] | median | worst p99 | CPU per loop [ms] | "
             "peer CPU per loop [ms] | paper (i7-6700HQ) [ms] |",
             "|---|---|---|---|---|---|---|"]
    for method, t in times.items():
        lines.append(f"| {_label(method)} | {t['mean_ms']:.1f} | "
                     f"{t['median_ms']:.1f} | {t['p99_ms']:.1f} | "
                     f"{cell(t.get('cpu_ms', math.nan))} | "
                     f"{cell(t.get('peer_cpu_ms', math.nan))} | {t['paper_ms']:g} |")
    return "\n".join(lines)


def plot_runs(logs: dict, rows: list[dict], per_row: int = 3):
    """Figs 15–20 style: one panel per paper row and method, drawn by ``rovlib.recordings.runlog.plot_log``
    (setpoint, true, raw and filtered); a single paper row is wrapped ``per_row`` panels a line.
    The vertical axis spans the setpoint and the true value: a measurement that leaves it (the
    IMU method's diverging distance) is said on the panel instead of squashing the others.
    ``logs``: {(table, method, condition): Log}; ``rows``: what ``run_table`` returned."""
    import matplotlib.pyplot as plt

    from rovlib.recordings.runlog import PLOTTED, plot_log

    conditions = list(dict.fromkeys((r["table"], r["condition"]) for r in rows))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    if len(conditions) == 1:
        cells = {(conditions[0], m): divmod(i, per_row) for i, m in enumerate(methods)}
        shape = (-(-len(methods) // per_row), min(per_row, len(methods)))
    else:
        cells = {(c, m): (i, j) for i, c in enumerate(conditions) for j, m in enumerate(methods)}
        shape = (len(conditions), len(methods))
    fig, axes = plt.subplots(*shape, squeeze=False, figsize=(5.2 * shape[1], 2.9 * shape[0]))
    for ax in axes.ravel()[len(cells):]:
        ax.set_visible(False)
    for row in rows:
        condition = (row["table"], row["condition"])
        ax = axes[cells[(condition, row["method"])]]
        log = logs[(row["table"], row["method"], row["condition"])]
        plot_log(log, row["quantity"], ax)
        setpoint_name, measured, _ = PLOTTED[row["quantity"]]
        if row["quantity"] != "heading":
            kept = np.concatenate([np.asarray(log[setpoint_name], float)] +
                                  [np.asarray(log[n], float) for n, kind in measured
                                   if kind == "true" and n in log])
            kept = kept[np.isfinite(kept)]
            lo, hi = kept.min(), kept.max()
            pad = 0.15 * (hi - lo) + 1e-3
            ax.set_ylim(lo - pad, hi + pad)
            shown = np.concatenate([np.asarray(log[n], float) for n, _ in measured if n in log])
            shown = shown[np.isfinite(shown)]
            if shown.size and (shown.min() < lo - pad or shown.max() > hi + pad):
                ax.text(0.02, 0.04, f"measured leaves the axes: {shown.min():.3g} to "
                        f"{shown.max():.3g}", transform=ax.transAxes, fontsize=7, color="C3")
        title = _label(row["method"]) if len(conditions) == 1 else \
            f"{_label(row['method'])}: {row['condition']}"
        ax.set_title(title, fontsize=8)
    fig.tight_layout()
    return fig
