"""fast_median is np.median."""

import numpy as np

from wheelarm.vision.fast_median import fast_median


def test_fast_median_equals_numpy_for_odd_and_even_counts() -> None:
    rng = np.random.default_rng(0)
    for n in (1, 2, 3, 4, 7, 30, 201):
        values = rng.normal(size=n)
        assert fast_median(values) == float(np.median(values))
