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


def test_holm_on_the_worked_example_of_its_reference():
    # Wikipedia, "Holm–Bonferroni method", Example: four hypotheses at alpha = 0.05 with unadjusted
    # p-values 0.01, 0.04, 0.03 and 0.005; hypotheses one and four are rejected, two and three not.
    # By hand: sorted 0.005 x 4 = 0.02, 0.01 x 3 = 0.03, 0.03 x 2 = 0.06, 0.04 x 1 = 0.04 -> 0.06
    # (never below the one before it)
    adjusted = stats.holm([0.01, 0.04, 0.03, 0.005])
    np.testing.assert_allclose(adjusted, [0.03, 0.06, 0.06, 0.02])
    assert list(adjusted < 0.05) == [True, False, False, True]
    # an untested comparison (one seed: no p) is not one of the family's m
    np.testing.assert_allclose(stats.holm([0.01, np.nan, 0.04, 0.03, 0.005]),
                               [0.03, np.nan, 0.06, 0.06, 0.02])
    assert np.isnan(stats.holm([np.nan])).all() and stats.holm([]).size == 0


def test_paired_t_on_students_sleep_data():
    # Cushny & Peebles (1905), Student's first paired t-test (Biometrika 6, 1908): the sleep
    # prolongations of ten patients, drug 2 over drug 1 (R: datasets::sleep). Mean 1.58 h; R's
    # t.test(..., paired = TRUE) gives t = 4.0621, df = 9, p = 0.002833, 95 % interval
    # 0.7001142 to 2.4598858
    drug1 = np.array([0.7, -1.6, -0.2, -1.2, -0.1, 3.4, 3.7, 0.8, 0.0, 2.0])
    drug2 = np.array([1.9, 0.8, 1.1, 0.1, -0.1, 4.4, 5.5, 1.6, 4.6, 3.4])
    result = stats.paired_t(drug2, drug1)
    assert result["n"] == 10 and math.isclose(result["mean"], 1.58, abs_tol=1e-12)
    assert math.isclose(result["t"], 4.0621, abs_tol=5e-5)
    assert math.isclose(result["p"], 0.002833, abs_tol=5e-7)
    assert math.isclose(result["low"], 0.7001142, abs_tol=5e-7)
    assert math.isclose(result["high"], 2.4598858, abs_tol=5e-7)
    # the same pairs the other way round: the sign changes, p does not
    back = stats.paired_t(drug1, drug2)
    assert math.isclose(back["t"], -result["t"]) and math.isclose(back["p"], result["p"])


def test_paired_t_without_spread_or_pairs():
    assert stats.paired_t([2.0, 3.0, 4.0], [1.0, 2.0, 3.0])["p"] == 0.0  # the same 1.0 each time
    assert stats.paired_t([2.0, 3.0], [2.0, 3.0])["p"] == 1.0  # no difference at all
    one = stats.paired_t([2.0], [1.0])
    assert one["mean"] == 1.0 and math.isnan(one["p"]) and math.isnan(one["low"])


def test_five_pairs_a_permutation_test_cannot_reject_and_a_t_test_can():
    # why the campaign's comparisons are t-tests (rovlib.studies.verdicts): with five paired seeds
    # the exact sign-flip permutation test and the signed-rank test have 2^5 = 32 equally likely
    # sign patterns under the null, so their smallest two-sided p is 2/32 = 1/16, above 0.05 even
    # before any correction for the family
    from scipy import stats as scipy_stats

    d = np.array([0.30, 0.31, 0.29, 0.32, 0.30])  # five differences of one sign, tight
    exact = scipy_stats.permutation_test((d,), np.mean, permutation_type="samples",
                                         n_resamples=np.inf).pvalue
    assert math.isclose(exact, 1 / 16) and math.isclose(scipy_stats.wilcoxon(d).pvalue, 1 / 16)
    # the t-test on the same pairs rejects even after Holm over a family of 45
    assert stats.paired_t(d, np.zeros(5))["p"] * 45 < 0.05
