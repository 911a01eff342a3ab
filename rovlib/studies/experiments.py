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

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from rovlib.studies.comparison_columns import COLUMNS, PEER_FRONT_ENDS, column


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
