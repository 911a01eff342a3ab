"""A flown loop's numbers: its summary (IAE, loop-time percentiles, overruns, faults) and the IAE
and step overshoot of a controlled quantity against its setpoint (paper §3, Tables 2–5).
"""

from __future__ import annotations

import math

import numpy as np

from rovlib.core.errors import RovlibError


def summarise(log, period_s: float, **counts) -> dict:
    """IAE per quantity, loop-time percentiles, overruns, vision/safe fractions, fault counts."""
    loop_ms = np.asarray(log["loop_ms"], float)
    commands = np.column_stack([log[c] for c in ("yaw_command", "surge_command",
                                                 "heave_command")])
    summary = {"loops": len(log), "period_ms": period_s * 1e3}
    for quantity in ("heading", "surge", "distance"):
        summary[f"iae_{quantity}"] = iae(log, quantity) if len(log) > 1 else math.nan
    if len(loop_ms):
        for p in (50, 95, 99):
            summary[f"loop_ms_p{p}"] = float(np.percentile(loop_ms, p))
        summary["loop_ms_max"] = float(loop_ms.max())
    summary.update(overruns=int(counts.pop("overruns", 0)),
                   missed_ticks=int(counts.pop("missed_ticks", 0)),
                   vision_valid_fraction=float(np.mean(log["vision_valid"])) if len(log) else 0.0,
                   safe_loops=int(np.sum(log["safe"])),
                   non_finite_commands=int(np.sum(~np.isfinite(commands))),
                   nan_sensor_readings=int(counts.pop("nan_readings", 0)),
                   bottom_contacts=int(counts.pop("bottom_contacts", 0)))
    for key, value in counts.pop("source_stats", {}).items():
        summary[f"frames_{key}"] = value
    return summary


def describe_summary(summary: dict) -> str:
    """The summary of a run as a few readable lines."""
    s = summary
    lines = [f"{s['loops']} loops of {s['period_ms']:.0f} ms: IAE heading {s['iae_heading']:.3f} "
             f"deg s, surge {s['iae_surge']:.4f} m, distance {s['iae_distance']:.4f} m s"]
    if "loop_ms_p50" in s:
        lines.append(f"loop time median {s['loop_ms_p50']:.1f} ms, p95 {s['loop_ms_p95']:.1f}, "
                     f"p99 {s['loop_ms_p99']:.1f}, max {s['loop_ms_max']:.1f}; overruns "
                     f"{s['overruns']}, missed ticks {s['missed_ticks']}")
    frames = ", ".join(f"{k.removeprefix('frames_')} {v}" for k, v in s.items()
                       if k.startswith("frames_"))
    lines.append(f"vision valid {s['vision_valid_fraction']:.0%} of loops; safe state "
                 f"{s['safe_loops']} loops; bottom touched in {s['bottom_contacts']} loops; "
                 f"NaN sensor readings {s['nan_sensor_readings']}; "
                 f"non-finite commands {s['non_finite_commands']}"
                 + (f"; frames: {frames}" if frames else ""))
    if "peer_failure" in s:
        lines.append(f"ORB-SLAM3 peer: {s['peer_frames']} frames, {s['peer_lost_frames']} not "
                     f"tracked; loaded in {s['peer_load_s']:.1f} s; per frame median "
                     f"{s['peer_wall_ms_median']:.0f} ms wall, {s['peer_cpu_ms_median']:.0f} ms "
                     f"CPU; " + (f"failed: {s['peer_failure']}" if s["peer_failure"]
                                 else "no failure"))
    if "heading_reference" in s:
        at = s["heading_at_arming_deg"]
        lines.append("heading setpoints: the mission's " + (
            f"+ {at:.1f}°, the heading at arming" if at is not None else
            "as they are (absolute): no compass reading at arming"))
    if "vehicle" in s:
        lines.append(f"vehicle {s['vehicle']}: " + (
            f"dry run, {s['vehicle_not_sent']} commands not sent" if s["vehicle_dry_run"] else
            f"{s['vehicle_commands_sent']} MANUAL_CONTROL sent") +
            f"; now {s['vehicle_mode']}, {'armed' if s['vehicle_armed'] else 'disarmed'}" +
            "".join(f"\n  {event}" for event in s["vehicle_events"]))
    return "\n".join(lines)


def iae(log, quantity: str) -> float:
    """Integral of the absolute error, ∫|setpoint − true value| dt, over the log (paper §3).

    ``heading`` in degree-seconds (the error wrapped to ±180°), ``surge`` in metres
    ((m/s)·s), ``distance`` in metre-seconds.
    """
    setpoint, value = _setpoint_and_value(log, quantity)
    error = setpoint - value
    if quantity == "heading":
        error = _wrap_deg(error)
    t = np.asarray(log["t"], float)
    return float(np.sum(np.abs(error[:-1]) * np.diff(t)))


def step_overshoot(log, quantity: str) -> float:
    """The largest overshoot of the true value past a new setpoint, over every step of
    ``quantity``'s setpoint in the log (degrees, m/s or m; headings wrapped to ±180°): how far
    the value goes beyond the setpoint in the direction of the step, until the next step. 0 if
    it never passes it or the setpoint never steps."""
    setpoint, value = _setpoint_and_value(log, quantity)
    jump = np.diff(setpoint)
    if quantity == "heading":
        jump = _wrap_deg(jump)
    steps = np.flatnonzero(np.abs(jump) > 1e-9) + 1
    worst = 0.0
    for start, end, direction in zip(steps, [*steps[1:], len(setpoint)], np.sign(jump[steps - 1])):
        past = value[start:end] - setpoint[start]
        if quantity == "heading":
            past = _wrap_deg(past)
        worst = max(worst, float(np.nanmax(past * direction, initial=0.0)))
    return worst


def _setpoint_and_value(log, quantity: str) -> tuple[np.ndarray, np.ndarray]:
    columns = {"heading": ("heading_setpoint_deg", "heading_deg"),
               "surge": ("surge_setpoint_m_s", "surge_m_s"),
               "distance": ("distance_setpoint_m", "distance_m")}
    if quantity not in columns:
        raise RovlibError(f"unknown quantity {quantity!r}; known: {', '.join(columns)}")
    return tuple(np.asarray(log[c], float) for c in columns[quantity])


def _wrap_deg(degrees: np.ndarray) -> np.ndarray:
    return (degrees + 180.0) % 360.0 - 180.0
