"""rovlib.core.stats against closed forms and a brute-force reference."""

import itertools
import math

import numpy as np

from rovlib.core import stats


def test_wilson_matches_its_closed_form():
    z = 1.959963984540054  # the 97.5 % normal quantile
    for k, n in ((0, 300), (3, 300), (150, 300), (294, 300), (7, 12)):
        p = k / n
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
        low, high = stats.wilson(k, n)
        assert math.isclose(low, max(0.0, centre - half), abs_tol=1e-9)
        assert math.isclose(high, min(1.0, centre + half), abs_tol=1e-9)
    assert stats.wilson(0, 300)[1] < 0.013  # 0 of 300: the rate below 1.3 % at 95 %
    assert all(math.isnan(v) for v in stats.wilson(0, 0))


def test_bootstrap_interval_of_a_median_covers_it_at_its_level():
    rng = np.random.default_rng(1)
    covered = 0
    for trial in range(60):
        sample = rng.exponential(1.0, 300)  # true median ln 2
        low, high = stats.median_ci(sample, seed=trial, resamples=400)
        covered += low <= math.log(2) <= high
    assert 0.85 <= covered / 60 <= 1.0
    assert stats.median_ci([2.0, 2.0, 2.0]) == (2.0, 2.0)
    assert all(math.isnan(v) for v in stats.median_ci([1.0]))


def test_holm_is_the_step_down_of_its_definition():
    p = np.array([0.01, 0.04, 0.03, 0.005, 0.2])
    adjusted = stats.holm(p)
    # brute force: a hypothesis is rejected at alpha iff every smaller-or-equal p_(j) passes
    # p_(j) <= alpha / (m - j) (j from 0)
    for alpha in np.linspace(0.001, 0.3, 300):
        order = np.argsort(p)
        rejected = np.zeros(len(p), bool)
        for j, i in enumerate(order):
            if p[i] > alpha / (len(p) - j):
                break
            rejected[i] = True
        assert np.array_equal(rejected, adjusted <= alpha), alpha
    assert all(a <= 1 for a in stats.holm([0.9, 0.8, 0.99]))
    assert list(itertools.accumulate(sorted(adjusted), max)) == sorted(adjusted)
