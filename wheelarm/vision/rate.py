"""How fast the vision delivers, and how late: a sliding window of results and their ages."""

from __future__ import annotations

from collections import deque

import numpy as np

WINDOW_S = 2.0  # results kept to measure the rate and the latency (s)


class RateMeter:
    """Results per second and the p95 of their latency (frame capture to result) over a window.

    Bounded by the window: at most ``WINDOW_S`` seconds of results are kept, whatever the rate.
    """

    def __init__(self, window_s: float = WINDOW_S) -> None:
        self.window_s = window_s
        self._done: deque[tuple[float, float]] = deque()

    def add(self, now_s: float, latency_s: float) -> None:
        self._done.append((now_s, latency_s))
        self._forget(now_s)

    def _forget(self, now_s: float) -> None:
        while self._done and self._done[0][0] < now_s - self.window_s:
            self._done.popleft()

    def fps(self, now_s: float) -> float | None:
        """Results per second over the window; None before two results."""
        self._forget(now_s)
        if len(self._done) < 2:
            return None
        span_s = max(now_s - self._done[0][0], self._done[-1][0] - self._done[0][0])
        return (len(self._done) - 1) / span_s if span_s > 0 else None

    def latency_s(self, now_s: float) -> float | None:
        """95th percentile of the results' latency over the window; None without results."""
        self._forget(now_s)
        if not self._done:
            return None
        return float(np.percentile([lat for _, lat in self._done], 95))

    def reset(self) -> None:
        self._done.clear()
