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

The paper prints 15 rows, but they are 9 flights (``FLIGHTS``): the constant rows of Tables 2, 3
and 4 at a speed are one flight scored on heading, surge and distance (``missions.SAME_FLIGHT``),
and Table 5's three rows are one flight scored the same three ways. A flight is what a seed
replicates and what a comparison between columns is about, so the published table
(``flight_table``, ``rovlib.studies.verdicts.side_by_side``) has one row per flight with its three
IAEs as columns, the paper's value beside each IAE the paper scored: no flight is counted twice,
and a flight the paper scored on one quantity shows the other two as well. ``aggregate`` keeps
the paper's 15-row layout for reading one column beside the paper (notebook 05's ratios, the
figures); no comparison is made on it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from rovlib.control import missions
from rovlib.studies import stamps
from rovlib.studies.comparison_columns import COLUMNS, PEER_FRONT_ENDS, column


METHODS = ("stereo", "laser", "stereo-vo", "imu")  # the paper's four columns, in its order
UNITS = {"heading": "deg s", "surge": "m", "distance": "m s"}
QUANTITIES = tuple(UNITS)
# ``flight_table``'s CSV (``rovlib experiment --out``, results/tables.csv): one row per flight and
# column; per quantity q of QUANTITIES the mean IAE over the seeds (``iae_q``, in UNITS[q]), its
# standard deviation, the half-width of its 95 % interval and the paper's value (empty where the
# paper did not score q on this flight); ``code``, the code version of the flights it averages
# (``stamps.shared``: what ``make check-results`` reads)
TABLE_COLUMNS = ("flight", "scenario", "speed_m_s", "paper_rows", "column", "front_end", "seeds",
                 *(f"{prefix}{q}{suffix}" for q in QUANTITIES
                   for prefix, suffix in (("iae_", ""), ("iae_", "_std"), ("iae_", "_ci95"),
                                          ("paper_iae_", ""))),
                 "loop_cpu_ms_mean", "loop_ms_mean", "bottom_contacts", "code")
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


# the flights that rerun more than one row of the paper, by the scenario they are flown as
_SHARED_NAMES = {"constant-heading": "u = {speed:g} m/s, constant heading, course and distance",
                 "combined": "variable heading, speed and distance at once"}


@dataclass(frozen=True)
class FlightSpec:
    """One flight of Tables 2–5: a scenario as flown (``missions.flown_as``) at a speed, and the
    paper's rows it reruns, as (table, row index in ``TABLES[table]``)."""

    scenario: str
    speed: float
    rows: tuple[tuple[int, int], ...]

    @property
    def label(self) -> str:
        """The paper's condition for a flight of one row; the shared flights named by what they
        hold."""
        if len(self.rows) == 1:
            table, index = self.rows[0]
            return TABLES[table][index].condition
        return _SHARED_NAMES[self.scenario].format(speed=self.speed)

    @property
    def paper_rows(self) -> str:
        """``"T2.3, T3.3, T4.3"``: table and row number (from 1) of each row it reruns."""
        return ", ".join(f"T{table}.{index + 1}" for table, index in self.rows)

    def row(self, quantity: str) -> Row | None:
        """The paper's row that scores ``quantity`` on this flight, or None."""
        return next((TABLES[t][i] for t, i in self.rows if TABLES[t][i].quantity == quantity),
                    None)

    def paper(self, quantity: str, method: str) -> float:
        """The paper's IAE of its column ``method`` (``METHODS``) for ``quantity`` on this flight;
        NaN where the paper did not score that quantity of it."""
        row = self.row(quantity)
        return math.nan if row is None else row.paper[METHODS.index(method)]


def _flight_specs() -> tuple[FlightSpec, ...]:
    rows: dict[tuple[str, float], list[tuple[int, int]]] = {}
    for table, table_rows in TABLES.items():
        for index, r in enumerate(table_rows):
            rows.setdefault((missions.flown_as(r.scenario), r.speed), []).append((table, index))
    return tuple(FlightSpec(scenario, speed, tuple(where))
                 for (scenario, speed), where in rows.items())


FLIGHTS = _flight_specs()  # 9: the 15 rows of Tables 2-5 as flown, in the paper's order


def flights_of(tables=tuple(TABLES)) -> list[FlightSpec]:
    """The flights that rerun a row of any of ``tables``."""
    return [f for f in FLIGHTS if any(t in tables for t, _ in f.rows)]


def unique_flights(flights: list[dict]) -> list[dict]:
    """``flights`` (flight rows: a campaign's, a flights file's) with each flight once, its
    scenario the one it is flown as, the first row of it kept. Older code wrote one row per
    paper row: three for the constant flight at a speed, each the same flight (the same IAEs) for
    rovlib's deterministic columns, or, before the constant rows shared a flight, three runs of
    it (ORB-SLAM3 is not deterministic: their IAEs differ by its run-to-run spread). Either way
    one seed of a flight is one flight here, as it is in a campaign of this code."""
    out: dict[tuple, dict] = {}
    for f in flights:
        scenario = missions.flown_as(f["scenario"])
        key = (scenario, float(f["speed_m_s"]), f["column"], int(f["seed"]),
               str(f.get("duration_s", "")))
        out.setdefault(key, {**f, "scenario": scenario})
    return list(out.values())


def _value(flight: dict, key: str) -> float:
    value = flight.get(key, math.nan)
    return math.nan if value in ("", None) else float(value)


def flight_table(flights: list[dict], columns=None, tables=tuple(TABLES)) -> list[dict]:
    """One row per flight of ``tables`` and column (``TABLE_COLUMNS``): per quantity the mean IAE
    over the seeds flown, its standard deviation and the half-width of its 95 % interval
    (Student's t), and the paper's value where the paper scored it; the loop's mean CPU and wall
    time per loop, the bottom contacts over the seeds, and the code version the flights share
    (``stamps.shared``). The flight is the unit (module docstring)."""
    flights = unique_flights(flights)
    columns = columns or list(dict.fromkeys(f["column"] for f in flights))
    out = []
    for spec in flights_of(tables):
        for c in columns:
            runs = [f for f in flights if f["column"] == c and f["scenario"] == spec.scenario
                    and float(f["speed_m_s"]) == spec.speed]
            if not runs:
                continue
            row = {"flight": spec.label, "scenario": spec.scenario, "speed_m_s": spec.speed,
                   "paper_rows": spec.paper_rows, "column": c, "front_end": COLUMNS[c].config,
                   "seeds": len(runs)}
            for q in QUANTITIES:
                values = np.array([_value(f, f"iae_{q}") for f in runs])
                row.update({f"iae_{q}": float(values.mean()), f"iae_{q}_std": _std(values),
                            f"iae_{q}_ci95": _half_width(values),
                            f"paper_iae_{q}": spec.paper(q, COLUMNS[c].paper)})
            cpu = np.array([_value(f, "loop_cpu_ms_mean") for f in runs])
            row.update({"loop_cpu_ms_mean": float(np.nanmean(cpu)) if np.isfinite(cpu).any()
                        else math.nan,
                        "loop_ms_mean": float(np.mean([_value(f, "loop_ms_mean") for f in runs])),
                        "bottom_contacts": int(sum(_value(f, "bottom_contacts") for f in runs)),
                        "code": stamps.shared(f.get("code", "") for f in runs)})
            out.append(row)
    return out


def aggregate(flights: list[dict], tables=tuple(TABLES), columns=None) -> list[dict]:
    """One row per paper row and column, the paper's layout: the mean IAE over the seeds flown,
    its standard deviation and the half-width of its 95 % interval (Student's t), beside the
    paper's value. Its 15 rows are 9 flights (module docstring): for reading one column beside the
    paper, not for counting; the comparisons are over flights (``rovlib.studies.verdicts``)."""
    flights = unique_flights(flights)
    columns = columns or list(dict.fromkeys(f["column"] for f in flights))
    out = []
    for table in tables:
        for c in columns:
            for r in TABLES[table]:
                runs = [f for f in flights if f["column"] == c
                        and f["scenario"] == missions.flown_as(r.scenario)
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
                            "loop_ms_mean": float(np.mean([_value(f, "loop_ms_mean")
                                                           for f in runs])),
                            "bottom_contacts": int(sum(_value(f, "bottom_contacts")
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


def _label(name: str) -> str:
    """The column with its front end, and for a SLAM column whether it is the real system or
    rovlib's analogue of it."""
    c = column(name)
    if c.config in PEER_FRONT_ENDS:
        return f"{c.name} (the real ORB-SLAM3; paper: {PAPER_NAMES[c.paper]})"
    analogue = ", rovlib's analogue" if c.paper != "stereo" else ""
    return f"{c.name} ({c.config} front end{analogue}; paper: {PAPER_NAMES[c.paper]})"


def loop_times(flights: list[dict], methods=None) -> dict[str, dict]:
    """Table 6: the loop's own work (vision + filters + controllers, not rendering) per column,
    each flight once (``unique_flights``), the first loop of each (no previous frame) left out.

    CPU time first (``cpu_ms``: the mean per loop over every loop of every flight; ``cpu_median_ms``:
    the median of the flights' medians): rovlib's process time for the loop's work plus, for an
    ORB-SLAM3 column, the peer process's CPU time (all its threads) for the loop's frames
    (``peer_cpu_ms``, its mean share; ``rovlib.methods.orbslam3``). It is what the columns are
    compared by, because it barely moves when other work shares the cores (docs/design.md,
    § Tables). Then the wall time, labelled as such: the mean over every loop (``mean_ms``), the
    median of the flights' medians and the worst flight's p99, which the 200 ms deadline is about.
    NaN where the flights' code did not measure it."""
    flights = unique_flights(flights)
    out = {}
    for method in methods or list(dict.fromkeys(f["column"] for f in flights)):
        runs = [f for f in flights if f["column"] == method]
        if runs:
            loops = np.array([_value(f, "loops") - 1 for f in runs])
            medians = np.array([_value(f, "loop_cpu_ms_median") for f in runs])
            out[method] = {"cpu_ms": _weighted(runs, "loop_cpu_ms_mean", loops),
                           "cpu_median_ms": float(np.median(medians[np.isfinite(medians)]))
                           if np.isfinite(medians).any() else math.nan,
                           "peer_cpu_ms": _weighted(runs, "peer_cpu_ms_mean", loops),
                           "mean_ms": _weighted(runs, "loop_ms_mean", loops),
                           "median_ms": float(np.median([_value(f, "loop_ms_median")
                                                         for f in runs])),
                           "p99_ms": float(max(_value(f, "loop_ms_p99") for f in runs)),
                           "loops": int(loops.sum()), "flights": len(runs),
                           "paper_ms": PAPER_TABLE6_MS[column(method).paper]}
    return out


def _weighted(runs: list[dict], key: str, loops: np.ndarray) -> float:
    """The mean per loop of the flights' ``key`` (a per-flight mean) over the flights that have
    it, weighted by their loops; NaN if none has."""
    values = np.array([_value(f, key) for f in runs])
    kept = np.isfinite(values)
    return float(np.sum(values[kept] * loops[kept]) / np.sum(loops[kept])) if kept.any() \
        else math.nan


def table6_markdown(times: dict[str, dict]) -> str:
    """Table 6 beside the paper's (its i7-6700HQ laptop; ours: this machine), CPU time per loop
    first (``loop_times``: rovlib's process and, for an ORB-SLAM3 column, the peer's, of which the
    peer's share is its own column, "–" for rovlib's in-process columns), then the wall time per
    loop, labelled: a peer column's loop waits for the peer, so its wall time is the peer's plus
    the rest of the loop, and any column's grows when other processes share the cores."""
    def cell(value):
        return "–" if not np.isfinite(value) else f"{value:.1f}"
    lines = ["| method | CPU per loop, mean [ms] | CPU, median | of it the peer's, mean | "
             "wall time per loop, mean [ms] | wall, median | wall, worst p99 | "
             "paper's mean (i7-6700HQ) [ms] |", "|---|---|---|---|---|---|---|---|"]
    for method, t in times.items():
        lines.append(f"| {_label(method)} | {cell(t['cpu_ms'])} | {cell(t['cpu_median_ms'])} | "
                     f"{cell(t['peer_cpu_ms'])} | {cell(t['mean_ms'])} | "
                     f"{cell(t['median_ms'])} | {cell(t['p99_ms'])} | {t['paper_ms']:g} |")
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
