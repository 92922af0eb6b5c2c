"""numpy's reductions the locator computes its own way (median, percentile, sum): bit for bit the same floats."""

import numpy as np
import pytest

from cyl_locator.locate.lines import pairwise_sum
from cyl_locator.locate.quantiles import median, percentile


def _samples():
    rng = np.random.default_rng(1)
    for trial in range(3000):
        n = int(rng.integers(1, 60))
        x = rng.normal(size=n) * 10.0 ** rng.integers(-6, 6)
        if trial % 3 == 1:
            x = rng.integers(0, 5, n).astype(float)  # many ties
        if trial % 3 == 2 and n > 1:
            x[rng.integers(n)] = np.nan
        yield x


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_the_same_floats_as_numpy_also_with_ties_and_nan():
    for x in _samples():
        np.testing.assert_array_equal(median(x), np.median(x))  # NaN equals NaN here
        for q in (0, 10, 25, 33.3, 50, 75, 90, 100):
            np.testing.assert_array_equal(percentile(x, q), np.percentile(x, q))


def test_the_kernels_sum_is_numpys_pairwise_sum():
    """RANSAC's draws follow the cumulative scores over their sum: one bit off moves a draw's pick."""
    rng = np.random.default_rng(2)
    for n in [*range(0, 140), 255, 256, 257, 1000, 4099, 8192, 8193, 100_003]:
        x = rng.normal(size=n) * 10.0 ** rng.integers(-3, 6)
        assert pairwise_sum(x) == x.sum(), n
