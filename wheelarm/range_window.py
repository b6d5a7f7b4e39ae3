"""Recent sonar readings and their median, so one wild echo never decides anything alone."""

from __future__ import annotations

import statistics
from collections import deque

from wheelarm.drivers import RangeReading


class RangeWindow:
    """The newest valid sonar ranges; the median of the fresh ones is a robust single range."""

    def __init__(self, size: int = 9) -> None:
        self._readings: deque[tuple[float, float]] = deque(maxlen=size)

    def add(self, reading: RangeReading) -> None:
        if reading.status == "ok" and reading.distance_m is not None:
            self._readings.append((reading.stamp_s, reading.distance_m))

    def since(self, stamp_s: float) -> list[tuple[float, float]]:
        """(stamp, range) of the kept readings newer than ``stamp_s``, oldest first."""
        return [(stamp, d) for stamp, d in self._readings if stamp > stamp_s]

    def median_m(self, now_s: float, max_age_s: float, min_count: int) -> float | None:
        """Median of the readings younger than ``max_age_s``; None with fewer than ``min_count``."""
        fresh = [d for stamp, d in self._readings if now_s - stamp <= max_age_s]
        if len(fresh) < min_count:
            return None
        return statistics.median(fresh)
