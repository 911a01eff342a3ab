"""The intervals the studies publish beside their numbers, from SciPy.

- ``wilson(k, n)``: the Wilson score interval of a share k/n (E. B. Wilson, JASA 22, 1927;
  ``scipy.stats.binomtest(...).proportion_ci(method="wilson")``). 0 of n has an upper bound of about
  3.8/n at 95 %: 300 intervals bound a rate of 0 events below 1.3 %, 383 below 1 %.
- ``median_ci(values)``: a percentile bootstrap interval of a median or another quantile
  (B. Efron & R. Tibshirani, *An Introduction to the Bootstrap*, 1993; ``scipy.stats.bootstrap``),
  seeded, so a study gives the same interval twice.
- ``paired_t(first, second)``: Student's paired t-test (Student, Biometrika 6, 1908;
  ``scipy.stats.ttest_rel``): the mean of the differences, its 95 % interval and the two-sided p.
- ``holm(p)``: Holm's step-down adjustment of a family of p-values (S. Holm, Scand. J. Statist.
  6, 1979): a comparison is "shown" at level α when its adjusted p-value is below α. It holds the
  family-wise error rate at α whatever the dependence between the tests (one flight's three IAEs
  are not independent).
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


def paired_t(first, second, level: float = LEVEL) -> dict:
    """Student's paired t-test of ``first`` against ``second`` (equal lengths, pair k with pair k):
    ``n`` pairs, ``mean`` of first − second, ``low``/``high`` of its ``level`` interval, ``t`` and
    the two-sided ``p``. Fewer than two pairs: NaN for everything but ``n`` and ``mean``. Pairs
    that differ by the same amount (to rounding) have no spread: p is 0 (t infinite) unless that
    amount is 0 (p 1), as the t statistic's limit says; SciPy warns and gives NaN or a p of
    rounding noise there."""
    a, b = np.asarray(first, float), np.asarray(second, float)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"paired samples need one value each, got {a.shape} and {b.shape}")
    d = a - b
    n = len(d)
    nan = float("nan")
    out = {"n": n, "mean": float(d.mean()) if n else nan, "low": nan, "high": nan, "t": nan,
           "p": nan}
    if n < 2:
        return out
    if np.ptp(d) <= 1e-12 * np.max(np.abs(d)):  # the same difference each time, to rounding
        same = out["mean"] == 0.0
        return {**out, "low": out["mean"], "high": out["mean"],
                "t": 0.0 if same else float(np.sign(out["mean"]) * np.inf),
                "p": 1.0 if same else 0.0}
    result = scipy_stats.ttest_rel(a, b)
    interval = result.confidence_interval(level)
    return {**out, "low": float(interval.low), "high": float(interval.high),
            "t": float(result.statistic), "p": float(result.pvalue)}


def holm(p_values) -> np.ndarray:
    """Holm-adjusted p-values, in the order given: the i-th smallest of m times (m − i + 1), made
    monotone in the sorted order, at most 1. A NaN (a comparison that could not be tested: one
    seed) stays NaN and is not one of the family's m."""
    p = np.asarray(p_values, float)
    adjusted = np.full(len(p), np.nan)
    tested = np.flatnonzero(np.isfinite(p))
    m = len(tested)
    running = 0.0
    for rank, i in enumerate(tested[np.argsort(p[tested], kind="stable")]):
        running = max(running, min(1.0, (m - rank) * p[i]))
        adjusted[i] = running
    return adjusted
