"""``rovlib.core.small_arrays`` gives ``np.median``'s and ``np.linalg.norm``'s values bit for bit
(the per-frame loop's numbers must not change with it): float64 and float32, odd and even sizes,
1-D and 2-D, NaN, infinities, signed zeros and ties; integer and empty arrays as NumPy does."""

import numpy as np
import pytest

from rovlib.core.small_arrays import median, norm2


def same(a, b) -> bool:
    return type(a) is type(b) and np.asarray(a).tobytes() == np.asarray(b).tobytes()


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_median_is_numpys_bit_for_bit(dtype):
    rng = np.random.default_rng(5)
    with np.errstate(all="ignore"):  # 1e40 cast to float32, inf * 0.0, the mean of 1e38s
        check_many(rng, dtype)


def check_many(rng, dtype):
    for trial in range(3000):
        n = int(rng.integers(1, 320))
        x = (rng.normal(size=n) * 10.0 ** rng.integers(-40, 40)).astype(dtype)
        if trial % 3 == 0:
            x = np.round(x)  # ties
        if trial % 5 == 0:
            x[rng.integers(n, size=max(n // 2, 1))] = rng.choice([0.0, -0.0, np.inf, -np.inf])
        if trial % 7 == 0:
            x[rng.integers(n)] = np.nan
        if trial % 11 == 0:
            x = -np.abs(x) * 0.0  # all -0.0: np.mean's sum makes them +0.0
        if trial % 13 == 0 and n % 2 == 0:
            x = x.reshape(-1, 2)
        expected, found = np.median(x), median(x)
        assert same(found, expected), (trial, x, expected, found)


def test_median_of_integers_and_of_nothing_is_numpys():
    assert same(median(np.array([3, 1, 2, 8])), np.median(np.array([3, 1, 2, 8])))
    with pytest.warns(RuntimeWarning):
        assert np.isnan(median(np.empty(0)))


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_norm2_is_numpys_norm_over_the_last_axis_bit_for_bit(dtype):
    rng = np.random.default_rng(6)
    with np.errstate(all="ignore"):  # squares of 1e20 overflow float32, as in np.linalg.norm
        for trial in range(300):
            v = (rng.normal(size=(int(rng.integers(1, 70)), 2)) *
                 10.0 ** rng.integers(-25, 25)).astype(dtype)
            v[:3] = [[-0.0, 0.0], [np.inf, 1.0], [np.nan, 0.0]][:len(v)]
            if trial % 3 == 0:
                v = v.reshape(1, -1, 2).repeat(3, axis=0)
            expected, found = np.linalg.norm(v, axis=-1), norm2(v)
            assert found.dtype == expected.dtype and found.tobytes() == expected.tobytes()
    ints = np.array([[3, 4], [-5, 12]])
    assert norm2(ints).tobytes() == np.linalg.norm(ints, axis=-1).tobytes()
