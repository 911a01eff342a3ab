"""The paper's pool experiments rerun in the simulator: Tables 2–6 (paper §3.1–3.4).

Each row of a table is a scenario (``rovlib.sim.scenarios``) flown in closed loop
(``rovlib.loop``) with one of the paper's four measurement methods in the loop — its stereo
vision, or the analogues of its "SLAM lasers", "SLAM stereo" and "SLAM IMU" set-ups
(``rovlib.baselines``) — and the IAE of the controlled quantity against the truth; Table 6 is the
mean time of the loop's own work (vision + filters + controllers, not rendering) per method. Runs are seeded and independent, so rows × seeds go through joblib:
``n_jobs`` processes here, or a cluster through any joblib backend (``joblib.parallel_config
(backend="dask")``) without changing this code.

The paper's numbers are beside ours, but they are not the same measurement: the paper gives
neither the durations nor the setpoint profiles of its runs, nor the units of its IAE, so only the
ranking between conditions and methods is comparable, not the magnitudes. Two readings of the
printed tables: Table 2's and Table 5's heading values are printed "58,823" — read here as 58.823
(a decimal comma, as in the authors' Polish typesetting; as thousands they would be two orders
above every other entry) — and Table 5's stereo distance entry 1283.5 is out of line with Table 4
(120–130) and is likely 128.35 (DESIGN.md); it is kept as printed and flagged.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from joblib import Parallel, delayed

from rovlib import loop
from rovlib.errors import RovlibError, require_positive
from rovlib.sim import scenarios

METHODS = ("stereo", "laser", "stereo-vo", "imu")  # the paper's four columns, in its order
UNITS = {"heading": "deg s", "surge": "m", "distance": "m s"}
CSV_COLUMNS = ("table", "condition", "method", "iae", "iae_std", "seeds", "unit", "paper_iae",
               "loop_ms_mean", "bottom_contacts")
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


def _fly(scenario_name: str, speed: float, seed: int, duration: float | None,
         settings: loop.LoopSettings) -> loop.Log:
    s = scenarios.scenario(scenario_name, speed)
    return loop.run(s, duration, dataclasses.replace(settings, seed=seed))


def run_table(table: int, seeds: int = 1, method: str = "stereo", duration: float | None = None,
              settings: loop.LoopSettings = loop.LoopSettings(), n_jobs: int = 1,
              logs: dict | None = None) -> list[dict]:
    """The rows of paper table ``table`` (2-5) for ``method``: mean and spread of our IAE over
    ``seeds`` seeded runs, beside the paper's. ``logs``, if given, receives seed 0's log per row."""
    if table not in TABLES:
        raise RovlibError(f"table must be one of {', '.join(map(str, TABLES))}, got {table!r}")
    parse_methods(method)
    settings = dataclasses.replace(settings, method=method)
    if int(seeds) < 1:
        raise RovlibError(f"seeds must be at least 1, got {seeds!r}")
    if duration is not None:
        require_positive("duration", duration)
    rows = TABLES[table]
    flights = sorted({(r.scenario, r.speed) for r in rows})  # Table 5 flies one scenario 3 times
    jobs = [(f, seed) for f in flights for seed in range(int(seeds))]
    results = Parallel(n_jobs=n_jobs)(delayed(_fly)(name, speed, seed, duration, settings)
                                      for (name, speed), seed in jobs)
    by_flight = {}
    for (flight, seed), log in zip(jobs, results):
        by_flight.setdefault(flight, []).append(log)
    out = []
    column = METHODS.index(method)
    for r in rows:
        flight_logs = by_flight[(r.scenario, r.speed)]
        values = np.array([loop.iae(log, r.quantity) for log in flight_logs])
        if logs is not None:
            logs[r.condition] = flight_logs[0]
        out.append({"table": table, "condition": r.condition, "method": method,
                    "scenario": r.scenario, "speed_m_s": r.speed, "quantity": r.quantity,
                    "iae": float(values.mean()), "iae_std": float(values.std()),
                    "seeds": len(values), "unit": UNITS[r.quantity],
                    "paper_iae": r.paper[column], "note": r.note,
                    "loop_ms_mean": float(np.mean(np.concatenate(
                        [log["loop_ms"][1:] for log in flight_logs]))),
                    "bottom_contacts": int(sum(log.summary.get("bottom_contacts", 0)
                                               for log in flight_logs))})
    return out


def parse_methods(text: str) -> list[str]:
    """``"all"`` or one name of ``METHODS`` (also ``"a,b"``) -> the list of method names."""
    if text == "all":
        return list(METHODS)
    names = [n.strip() for n in str(text).split(",") if n.strip()]
    for name in names or [text]:
        if name not in METHODS:
            raise RovlibError(f"unknown method {name!r}; known: {', '.join(METHODS)}, all")
        if name not in loop.VISION_METHODS:
            raise RovlibError(f"method {name!r} is not available in this build; available: "
                              f"{', '.join(loop.VISION_METHODS)}")
    return names


def side_by_side(rows: list[dict]) -> str:
    """Markdown: one line per paper row, our IAE and the paper's for every method run."""
    methods = list(dict.fromkeys(r["method"] for r in rows))
    by_key = {(r["table"], r["condition"], r["method"]): r for r in rows}
    head = "| table | condition | unit | " + " | ".join(
        f"{m} (paper {PAPER_NAMES[m]})" for m in methods) + " |"
    lines = [head, "|---|---|---|" + "---|" * len(methods)]
    for table, condition in dict.fromkeys((r["table"], r["condition"]) for r in rows):
        cells = []
        for m in methods:
            r = by_key.get((table, condition, m))
            cells.append("–" if r is None else f"{r['iae']:.3f} ({r['paper_iae']:g})")
        unit = next(r["unit"] for r in rows if r["condition"] == condition)
        lines.append(f"| {table} | {condition} | {unit} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def loop_times(logs: dict, methods) -> dict[str, dict]:
    """Table 6: the loop's own time (vision + filters + controllers, not rendering) per method,
    mean and median over every loop of ``logs`` ({(table, method, condition): Log})."""
    out = {}
    for method in methods:
        times = [log["loop_ms"][1:] for (t, m, c), log in logs.items() if m == method]
        if times:
            t = np.concatenate(times)
            out[method] = {"mean_ms": float(t.mean()), "median_ms": float(np.median(t)),
                           "p99_ms": float(np.percentile(t, 99)), "loops": int(t.size),
                           "paper_ms": PAPER_TABLE6_MS[method]}
    return out


def table6_markdown(times: dict[str, dict]) -> str:
    """Table 6 beside the paper's (its i7-6700HQ laptop; ours: this machine)."""
    lines = ["| method | mean loop [ms] | median | p99 | paper (i7-6700HQ) [ms] |",
             "|---|---|---|---|---|"]
    for method, t in times.items():
        lines.append(f"| {method} ({PAPER_NAMES[method]}) | {t['mean_ms']:.1f} | "
                     f"{t['median_ms']:.1f} | {t['p99_ms']:.1f} | {t['paper_ms']:g} |")
    return "\n".join(lines)


def plot_runs(logs: dict, rows: list[dict]):
    """Figs 15–20 style: one panel per paper row (rows of panels) and method (columns), drawn by
    ``rovlib.runlog.plot_log`` (setpoint, true, raw and filtered). ``logs``: {(table, method,
    condition): Log}; ``rows``: what ``run_table`` returned."""
    import matplotlib.pyplot as plt

    from rovlib.runlog import plot_log

    conditions = list(dict.fromkeys((r["table"], r["condition"]) for r in rows))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    fig, axes = plt.subplots(len(conditions), len(methods), squeeze=False,
                             figsize=(4.5 * len(methods) + 1, 2.6 * len(conditions)))
    for row in rows:
        ax = axes[conditions.index((row["table"], row["condition"])), methods.index(row["method"])]
        plot_log(logs[(row["table"], row["method"], row["condition"])], row["quantity"], ax)
        ax.set_title(f"{PAPER_NAMES[row['method']]} ({row['method']}): {row['condition']}",
                     fontsize=8)
    fig.tight_layout()
    return fig
