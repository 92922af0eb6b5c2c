"""quantiles: numpy's median and linear percentile, bit for bit, on the shapes the locator gives them."""

import numpy as np
import pytest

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
