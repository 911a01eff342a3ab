"""The intervals the studies publish beside their numbers, from SciPy.

- ``wilson(k, n)``: the Wilson score interval of a share k/n (E. B. Wilson, JASA 22, 1927;
  ``scipy.stats.binomtest(...).proportion_ci(method="wilson")``). 0 of n has an upper bound of about
  3.8/n at 95 %: 300 intervals bound a rate of 0 events below 1.3 %, 383 below 1 %.
- ``median_ci(values)``: a percentile bootstrap interval of a median or another quantile
  (B. Efron & R. Tibshirani, *An Introduction to the Bootstrap*, 1993; ``scipy.stats.bootstrap``),
  seeded, so a study gives the same interval twice.
- ``holm(p)``: Holm's step-down adjustment of a family of p-values (S. Holm, Scand. J. Statist.
  6, 1979): a comparison is "shown" at level α when its adjusted p-value is below α.
"""

from __future__ import annotations

import numpy as np
from scipy import stats as scipy_stats

LEVEL = 0.95


def wilson(k: int, n: int, level: float = LEVEL) -> tuple[float, float]:
    """(low, high) of the share k/n, as fractions; (nan, nan) when n is 0."""
    if n <= 0:
        return float("nan"), float("nan")
    interval = scipy_stats.binomtest(int(k), int(n)).proportion_ci(level, method="wilson")
    return float(interval.low), float(interval.high)


def median_ci(values, q: float = 50.0, level: float = LEVEL, resamples: int = 2000,
              seed: int = 0) -> tuple[float, float]:
    """(low, high) bootstrap interval of the ``q``-th percentile of ``values``; nan for fewer than
    two values (a percentile of one value has no spread to resample)."""
    values = np.asarray(values, float)
    if len(values) < 2 or np.ptp(values) == 0:
        v = float(values[0]) if len(values) else float("nan")
        return (v, v) if len(values) >= 2 else (float("nan"), float("nan"))
    result = scipy_stats.bootstrap((values,), lambda x, axis: np.percentile(x, q, axis=axis),
                                   confidence_level=level, n_resamples=resamples,
                                   method="percentile", rng=np.random.default_rng(seed))
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


def holm(p_values) -> np.ndarray:
    """Holm-adjusted p-values, in the order given (each at most 1, monotone in the sorted order)."""
    p = np.asarray(p_values, float)
    order = np.argsort(p)
    m = len(p)
    adjusted = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        adjusted[i] = running
    return adjusted
