"""The median of a small array without np.median's overhead (it runs several times a frame)."""

from __future__ import annotations

import numpy as np


def fast_median(values: np.ndarray) -> float:
    """np.median of a 1-D array (the mean of the two middle values for an even count)."""
    ordered = np.sort(values)
    n = len(ordered)
    return 0.5 * float(ordered[(n - 1) // 2] + ordered[n // 2])
