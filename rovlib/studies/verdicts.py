"""What a campaign shows: the columns compared flight by flight over paired seeds, Holm's families,
and the sentences that say it (paper §3, Tables 2–5; docs/design.md, § Campaigns).

**The unit is a flight.** The paper's 15 rows are 9 flights (``experiments.FLIGHTS``): a seed
replicates a flight, and a method that loses track on one flight does so for all three of its IAEs,
so counting the constant flight's three rows as three results, or Table 5's three rows as three,
would count one piece of evidence three times. Every comparison here is of one IAE of one flight,
each flight counted once per IAE, and every count in a sentence is of flights. That, rather than
the paper's layout with a caption asking the reader to discount rows, is what a referee can check
by reading the table: each of its rows (``side_by_side``) is one flight.

**The test.** For one IAE of one flight, the seeds both columns flew are pairs (seed k is the same
world, seabed, sensor noise and tether for every column); the paired differences of log IAE go
into Student's paired t-test (``rovlib.core.stats.paired_t``), two-sided. The log, because an IAE
is positive and a method changes it by a factor (the same test then fits heading in deg·s and
distance in m·s, and the reported effect is the ratio of geometric means, ``ratio``). Not an exact
permutation or signed-rank test: with the campaign's five seeds there are 2⁵ = 32 sign patterns,
so their smallest two-sided p is 2/32 = 1/16 = 0.0625, above 0.05 before any correction; under
Holm (below) they could never show anything, whatever the data (tests/test_stats.py checks this
against SciPy). The t-test can, at the price of assuming the log differences roughly normal, which
five values cannot confirm; a difference it shows must also be large against the seeds' spread
(with 45 comparisons in a family and four degrees of freedom the smallest p must be below 0.0011,
|t| above 8.4). Ten seeds would make the permutation test usable (smallest p 2/1024).

**The families** (Holm's step-down, ``rovlib.core.stats.holm``, which holds the family-wise error
rate at 5 % under any dependence, as between one flight's three IAEs):

- one per IAE (the paper's Tables 2, 3 and 4, with Table 5's row of that quantity as the combined
  flight's row): every column against the reference, the stereo method on the paper's
  configuration (``REFERENCE``), on every flight: 5 columns × 9 flights = 45 tests
  (``table_family``);
- one per claim of the paper that its stereo method beats a SLAM set-up, on an equal front end:
  ``stereo-descriptor`` against that set-up's analogue on every IAE of every flight, 27 tests
  (``claim_family``). The key claim, against "SLAM lasers" (``KEY_CLAIM``), has its own sentence
  (``claim_sentence``).

A comparison is *shown* when its Holm-adjusted p is below ``ALPHA``; otherwise the columns are
*not shown to differ* there, which is said in those words: it is not evidence that they are equal.
One seed gives no test (NaN p, not one of its family's m).
"""

from __future__ import annotations

import math

import numpy as np

from rovlib.core import stats
from rovlib.studies import experiments
from rovlib.studies.comparison_columns import COLUMNS
from rovlib.studies.experiments import QUANTITIES, UNITS

ALPHA = 0.05
REFERENCE = "stereo-paper"  # the stereo method on the paper's configuration
# the paper's comparison methods as rovlib's analogues, on the front end stereo-descriptor shares
SLAM_ANALOGUES = ("laser", "stereo-vo", "imu")
KEY_CLAIM = ("stereo-descriptor", "laser")  # the paper's method against SLAM lasers, same front end
MARKS = {"lower": "↓", "higher": "↑", "not shown": "·", "one seed": ""}


def _seeds(flights: list[dict], name: str, spec, quantity: str) -> dict[int, float]:
    """Column ``name``'s IAE of ``quantity`` on flight ``spec``, by seed."""
    return {int(f["seed"]): experiments._value(f, f"iae_{quantity}") for f in flights
            if f["column"] == name and f["scenario"] == spec.scenario
            and float(f["speed_m_s"]) == spec.speed}


def compare(flights: list[dict], first: str, second: str, quantities=QUANTITIES,
            tables=tuple(experiments.TABLES)) -> list[dict]:
    """``first`` against ``second``: one comparison per quantity and flight of ``tables`` that both
    flew, over the seeds both flew (module docstring): ``seeds``, ``ratio`` (the geometric mean
    of first's IAE over second's), ``p`` (paired t-test on log IAE, two-sided; NaN for one seed).
    Not yet adjusted: a family's comparisons go through ``adjust`` together. An IAE that is not
    positive and finite has no log: its seed is left out of the pairs."""
    flights = experiments.unique_flights(flights)
    out = []
    for quantity in quantities:
        for spec in experiments.flights_of(tables):
            a, b = _seeds(flights, first, spec, quantity), _seeds(flights, second, spec, quantity)
            if not a or not b:
                continue
            seeds = [k for k in sorted(set(a) & set(b))
                     if all(math.isfinite(v) and v > 0 for v in (a[k], b[k]))]
            test = stats.paired_t(np.log([a[k] for k in seeds]), np.log([b[k] for k in seeds]))
            out.append({"first": first, "second": second, "quantity": quantity,
                        "flight": spec.label, "scenario": spec.scenario, "speed_m_s": spec.speed,
                        "seeds": len(seeds), "ratio": math.exp(test["mean"]) if seeds
                        else math.nan, "p": test["p"]})
    return out


def adjust(comparisons: list[dict]) -> list[dict]:
    """One family: each comparison with its Holm-adjusted p (``p_holm``), the family's size (``m``:
    the comparisons with a test) and its ``verdict``: ``"lower"`` or ``"higher"`` (first against
    second, shown: p_holm below ``ALPHA``), ``"not shown"``, or ``"one seed"`` (no test)."""
    adjusted = stats.holm([c["p"] for c in comparisons])
    m = int(np.isfinite([c["p"] for c in comparisons]).sum())
    out = []
    for c, p in zip(comparisons, adjusted):
        verdict = "one seed" if not np.isfinite(p) else "not shown" if p >= ALPHA else \
            "lower" if c["ratio"] < 1 else "higher"
        out.append({**c, "p_holm": float(p), "m": m, "verdict": verdict})
    return out


def _columns(flights: list[dict]) -> list[str]:
    return list(dict.fromkeys(f["column"] for f in flights))


def reference_of(columns: list[str]) -> str:
    """``REFERENCE`` when it was flown, else the first column."""
    return REFERENCE if REFERENCE in columns else columns[0]


def table_family(flights: list[dict], quantity: str, reference: str | None = None,
                 columns=None, tables=tuple(experiments.TABLES)) -> list[dict]:
    """One IAE's family (module docstring): every column of ``columns`` (default: all flown) but
    ``reference`` (default ``reference_of``) against it on every flight, Holm-adjusted together."""
    columns = list(columns or _columns(flights))
    reference = reference or reference_of(columns)
    return adjust([c for name in columns if name != reference
                   for c in compare(flights, name, reference, (quantity,), tables)])


def claim_family(flights: list[dict], first: str = KEY_CLAIM[0], second: str = KEY_CLAIM[1],
                 tables=tuple(experiments.TABLES)) -> list[dict]:
    """One claim's family (module docstring): ``first`` against ``second`` on every IAE of every
    flight, Holm-adjusted together."""
    return adjust(compare(flights, first, second, QUANTITIES, tables))


def counts(family: list[dict]) -> dict[str, int]:
    """Over the comparisons of ``family``: ``tested`` (two seeds or more), of them ``lower``
    and ``higher`` (first's IAE below or above second's, by the ratio, shown or not),
    ``lower_shown`` and ``higher_shown`` (Holm), ``not_shown``; and ``one_seed`` (no test)."""
    tested = [c for c in family if c["verdict"] != "one seed"]
    lower_shown = sum(c["verdict"] == "lower" for c in tested)
    higher_shown = sum(c["verdict"] == "higher" for c in tested)
    return {"tested": len(tested), "lower": sum(c["ratio"] < 1 for c in tested),
            "higher": sum(c["ratio"] > 1 for c in tested), "lower_shown": lower_shown,
            "higher_shown": higher_shown, "not_shown": len(tested) - lower_shown - higher_shown,
            "one_seed": len(family) - len(tested)}


def _clause(n: dict, higher: str = "a higher one in") -> str:
    """'in 7 of 9 flights (Holm-adjusted p < 0.05 in 3), a higher one in 2 (p < 0.05 in 0); not
    shown to differ in the other 6', from ``counts``."""
    text = (f"in {n['lower']} of {n['tested']} flights (Holm-adjusted p < {ALPHA:g} in "
            f"{n['lower_shown']})")
    if n["higher"]:
        text += f", {higher} {n['higher']} (p < {ALPHA:g} in {n['higher_shown']})"
    if n["not_shown"] == n["tested"]:
        text += "; not shown to differ in any"
    elif n["not_shown"]:
        text += f"; not shown to differ in the other {n['not_shown']}"
    if n["one_seed"]:
        text += f" ({n['one_seed']} flights with one seed: no test)"
    return text


def sentence(family: list[dict], first: str, quantity: str) -> str:
    """What ``family`` (``table_family``) says of column ``first`` on ``quantity``, as one
    sentence: "stereo-fast has a lower surge IAE than stereo-paper in 7 of 9 flights
    (Holm-adjusted p < 0.05 in 3); not shown to differ in the other 6."."""
    mine = [c for c in family if c["first"] == first and c["quantity"] == quantity]
    if not mine:
        return f"{first}: no {quantity} IAE to compare."
    n, second = counts(mine), mine[0]["second"]
    if not n["tested"]:
        return (f"{first} against {second} on {quantity} IAE: no test ({n['one_seed']} flights "
                f"with one seed).")
    return f"{first} has a lower {quantity} IAE than {second} {_clause(n)}."


def claim_sentence(family: list[dict]) -> str:
    """The claim of ``family`` (``claim_family``) as one sentence: per IAE, the flights where the
    first column's IAE is lower and where that is shown, then the family's total."""
    if not family:
        return "No flights to test the claim on."
    first, second = family[0]["first"], family[0]["second"]
    n = counts(family)
    parts = []
    for q in QUANTITIES:
        mine = counts([c for c in family if c["quantity"] == q])
        if mine["tested"]:
            parts.append(f"{q} IAE lower {_clause(mine, 'higher in')}")
    if not n["tested"]:
        return (f"{first} against {second}, {claim_name(second)}: no test ({n['one_seed']} "
                f"flight IAEs with one seed).")
    return (f"{first} against {second}, {claim_name(second)} (one family of {n['tested']} paired "
            f"tests, every IAE of every flight, Holm): " + "; ".join(parts) + f". Over the "
            f"family, {first} is shown lower in {n['lower_shown']} of the {n['tested']}, shown "
            f"higher in {n['higher_shown']} and not shown to differ in {n['not_shown']}.")


def claim_name(second: str) -> str:
    """The paper's claim that its stereo method beats ``second``'s SLAM set-up."""
    return f"the paper's stereo method below {experiments.PAPER_NAMES[COLUMNS[second].paper]} " \
        "on an equal front end"


def comparison_markdown(family: list[dict]) -> str:
    """Markdown: one line per comparison of ``family``, with the ratio of geometric means, the
    seeds paired, the p-value, the Holm-adjusted p-value (over the whole family) and the verdict."""
    lines = ["| first | second | IAE | flight | ratio first/second | seeds | p | Holm-adjusted p "
             "| verdict |", "|---|---|---|---|---|---|---|---|---|"]

    def cell(p):
        return "–" if not np.isfinite(p) else f"{p:.2g}"
    for c in family:
        verdict = {"lower": f"{c['first']} lower", "higher": f"{c['first']} higher",
                   "not shown": "not shown to differ", "one seed": "one seed: no test"}
        ratio = "–" if not np.isfinite(c["ratio"]) else f"{c['ratio']:.3g}"
        lines.append(f"| {c['first']} | {c['second']} | {c['quantity']} | {c['flight']} | {ratio} | "
                     f"{c['seeds']} | {cell(c['p'])} | {cell(c['p_holm'])} | "
                     f"{verdict[c['verdict']]} |")
    return "\n".join(lines)


def side_by_side(flights: list[dict], columns=None, tables=tuple(experiments.TABLES),
                 reference: str | None = None) -> str:
    """Markdown: one table per IAE, one row per flight (``experiments.flight_table``), for every
    column the mean IAE over the seeds ± the half-width of its 95 % interval (more than one seed)
    and the paper's value in brackets where the paper scored it; against ``reference`` (default
    ``reference_of``) each other column's mark from that IAE's family (``table_family``): ↓ lower,
    ↑ higher (shown), · not shown to differ. The caption says what a row is and what was tested."""
    rows = experiments.flight_table(flights, columns, tables)
    if not rows:
        return "No flights."
    columns = list(dict.fromkeys(r["column"] for r in rows))
    reference = reference or reference_of(columns)
    by_key = {(r["scenario"], r["speed_m_s"], r["column"]): r for r in rows}
    specs = [s for s in experiments.flights_of(tables)
             if any((s.scenario, s.speed, c) in by_key for c in columns)]
    seeds = sorted({r["seeds"] for r in rows})
    parts = []
    for q in QUANTITIES:
        family = table_family(flights, q, reference, columns, tables)
        verdict = {(c["first"], c["scenario"], c["speed_m_s"]): c["verdict"] for c in family}
        tables_here = sorted({t for s in specs for t, i in s.rows
                              if experiments.TABLES[t][i].quantity == q})
        head = f"**{q.capitalize()} IAE [{UNITS[q]}]**" + (
            " (the paper's " + ", ".join(f"Table {t}" for t in tables_here)
            + " where it scored it)" if tables_here else "")
        lines = [head, "", "| flight | paper's rows | " + " | ".join(
            experiments._label(c) for c in columns) + " |", "|---|---|" + "---|" * len(columns)]
        for spec in specs:
            cells = []
            for c in columns:
                r = by_key.get((spec.scenario, spec.speed, c))
                if r is None:
                    cells.append("–")
                    continue
                spread = f" ± {r[f'iae_{q}_ci95']:.2g}" if r["seeds"] > 1 else ""
                paper = r[f"paper_iae_{q}"]
                mark = MARKS[verdict.get((c, spec.scenario, spec.speed), "one seed")]
                cells.append(f"{r[f'iae_{q}']:.4g}{spread}"
                             + (f" ({paper:g})" if np.isfinite(paper) else "")
                             + (f" {mark}" if mark else ""))
            lines.append(f"| {spec.label} | {spec.paper_rows} | " + " | ".join(cells) + " |")
        m = family[0]["m"] if family else 0
        if m:
            lines += ["", f"Against {reference}: ↓ lower, ↑ higher IAE, shown by a paired t-test "
                          f"on log IAE over the seeds, Holm-adjusted p < {ALPHA:g} over this "
                          f"table's {m} comparisons; · not shown to differ."]
        parts.append("\n".join(lines))
    parts.append(f"One row per flight, each flight counted once in each IAE's table: the constant "
                 f"flight at a speed reruns the constant rows of Tables 2, 3 and 4, the combined "
                 f"flight Table 5's three rows (paper's rows: T3.4 is Table 3's fourth). Cells: "
                 f"mean IAE over "
                 f"{', '.join(map(str, seeds))} seed(s)"
                 + (" ± the half-width of its 95 % interval (it describes the cell; columns are "
                    "compared by the paired tests, not by these intervals)" if max(seeds) > 1
                    else "") + "; the paper's value in brackets where it scored that IAE of that "
                 "flight (its units and durations are not given: compare rankings, not magnitudes).")
    return "\n\n".join(parts)


def one_seed_ranking(flights: list[dict], first: str, second: str, tie: float
                     ) -> dict[str, dict[str, int]]:
    """Seed 0 only, no test (a column whose own run-to-run spread is known, such as ORB-SLAM3's):
    per quantity, over the flights both flew, how often ``first``'s IAE is lower than ``second``'s,
    higher, or within ``tie`` of the larger; ``"all"`` sums the quantities (27 flight IAEs for 9
    flights: each flight three times, once per IAE)."""
    flights = [f for f in experiments.unique_flights(flights) if int(f["seed"]) == 0]
    out = {}
    for q in QUANTITIES:
        n = {"lower": 0, "higher": 0, "within": 0, "flights": 0}
        for spec in experiments.FLIGHTS:
            a, b = _seeds(flights, first, spec, q), _seeds(flights, second, spec, q)
            if 0 not in a or 0 not in b:
                continue
            ours, theirs = a[0], b[0]
            n["flights"] += 1
            if abs(ours - theirs) <= tie * max(abs(ours), abs(theirs)):
                n["within"] += 1
            else:
                n["lower" if ours < theirs else "higher"] += 1
        out[q] = n
    out["all"] = {k: sum(out[q][k] for q in QUANTITIES) for k in out[QUANTITIES[0]]}
    return out


def sentences(flights: list[dict], columns=None, tables=tuple(experiments.TABLES)) -> list[str]:
    """What the flights show, as Markdown bullets, each generated from the comparisons: the key
    claim (``KEY_CLAIM``) first when both its columns flew, then the paper's claims against its
    other SLAM set-ups (``SLAM_ANALOGUES``), then for each IAE every column against the reference
    (``table_family``). Without two seeds of anything, one line saying there is no test."""
    columns = list(columns or _columns(flights))
    if not columns:
        return ["* No flights."]
    out = []
    first = KEY_CLAIM[0]
    for second in (KEY_CLAIM[1],) + tuple(s for s in SLAM_ANALOGUES if s != KEY_CLAIM[1]):
        if first in columns and second in columns:
            family = claim_family(flights, first, second, tables)
            if counts(family)["tested"]:
                head = "**The paper's key claim**" if (first, second) == KEY_CLAIM else \
                    "**The paper's claim**"
                out.append(f"* {head}: {claim_sentence(family)}")
    reference = reference_of(columns)
    for q in QUANTITIES:
        family = table_family(flights, q, reference, columns, tables)
        if counts(family)["tested"]:
            out += [f"* {sentence(family, name, q)}" for name in columns if name != reference]
    return out or ["* One seed a flight: no paired test, so nothing is shown or not shown."]
