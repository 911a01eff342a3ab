"""Timing that survives a shared, noisy machine: calls interleaved, medians and tails reported.

Benchmarks (``benchmarks/``, ``rovlib bench``) use this; tests never assert on time.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def summary_ms(samples_ms) -> dict[str, float]:
    """Median, 95th and 99th percentiles and max of a list of times in milliseconds."""
    t = np.asarray(samples_ms, float)
    return {"median": float(np.median(t)), "p95": float(np.percentile(t, 95)),
            "p99": float(np.percentile(t, 99)), "max": float(t.max()), "runs": int(t.size)}


def round_robin(calls: dict[str, Callable[[], object]], repeats: int) -> dict[str, dict[str, float]]:
    """Time each call ``repeats`` times, one call of each in turn, after one warm-up call each.

    Interleaving means a burst of load from another process slows every candidate alike, so their
    medians can be compared side by side.
    """
    if repeats < 1:
        raise ValueError("repeats must be at least 1")
    for call in calls.values():  # first calls allocate buffers and page code in
        call()
    times = {name: [] for name in calls}
    for _ in range(repeats):
        for name, call in calls.items():
            start = time.perf_counter()
            call()
            times[name].append((time.perf_counter() - start) * 1e3)
    return {name: summary_ms(t) for name, t in times.items()}


def save_json(result: dict, path) -> None:
    """Write a benchmark's result as indented JSON to ``path`` (nothing when ``path`` is None)."""
    if path:
        import json

        with open(path, "w") as file:
            json.dump(result, file, indent=2)
