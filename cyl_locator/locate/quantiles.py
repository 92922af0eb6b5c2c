"""numpy's median and linear percentile of a 1-D array, bit for bit, without its per-call overhead.

``np.median`` and ``np.percentile`` take 10-30 µs a call in argument handling alone; the locator calls
them dozens of times a pair on short arrays. These give the same floats (NaN when any value is NaN).
"""

import math

import numpy as np


def median(values: np.ndarray) -> float:
    """``float(np.median(values))`` of a non-empty 1-D float array."""
    n = len(values)
    half = n // 2
    if n % 2:
        part = np.partition(values, (half, n - 1))
        middle = part[half]
    else:
        part = np.partition(values, (half - 1, half, n - 1))
        middle = (part[half - 1] + part[half]) / 2.0
    return math.nan if math.isnan(part[n - 1]) else float(middle)


def percentile(values: np.ndarray, q: float) -> float:
    """``float(np.percentile(values, q))`` (linear interpolation) of a non-empty 1-D float array, q in [0, 100]."""
    n = len(values)
    virtual = (n - 1) * (q / 100.0)
    below = min(max(math.floor(virtual), 0), n - 1)
    above = min(below + 1, n - 1)
    part = np.partition(values, sorted({below, above, n - 1}))
    if math.isnan(part[n - 1]):
        return math.nan
    a, b, t = float(part[below]), float(part[above]), virtual - below
    difference = b - a
    return b - difference * (1.0 - t) if t >= 0.5 else a + difference * t
