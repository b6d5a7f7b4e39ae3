"""The true pose of a sampled sensor (camera frames, sonar pings) at each sample's own time."""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable

import numpy as np


def sample_index_at(t_s: float, t0_s: float, rate_hz: float) -> int:
    """The newest sample (frame, ping) of a stream at ``rate_hz`` from ``t0_s`` by ``t_s``."""
    return max(0, math.floor((t_s - t0_s) * rate_hz + 1e-9))


def sample_time(k: int, t0_s: float, rate_hz: float) -> float:
    """When sample ``k`` of a stream at ``rate_hz`` from ``t0_s`` is taken."""
    return t0_s + k / rate_hz


class SamplePoses:
    """The sensor's pose at the physics step of each of its samples; the newest ``keep`` kept.

    A sample is taken at the first physics step at or after its time, however late its reader
    asks for it: hardware measures on its own schedule, not when a busy host gets round to it.
    """

    def __init__(
        self, t0_s: float, rate_hz: float, grid: Callable[[float], int], keep: int
    ) -> None:
        self._t0_s = t0_s
        self._rate_hz = rate_hz
        self._grid = grid
        self._keep = keep
        self._poses: OrderedDict[int, np.ndarray] = OrderedDict()
        self._next_k = 0
        self.next_n = 0  # the physics step of the next sample

    def time(self, k: int) -> float:
        return sample_time(k, self._t0_s, self._rate_hz)

    def record(self, n: int, pose: Callable[[], np.ndarray]) -> None:
        """Every sample due by physics step ``n`` gets ``pose()``, the pose at that step."""
        current: np.ndarray | None = None
        while self._grid(self.time(self._next_k)) <= n:
            if current is None:
                current = pose()
            self._poses[self._next_k] = current
            self._next_k += 1
            while len(self._poses) > self._keep:
                self._poses.popitem(last=False)
        self.next_n = self._grid(self.time(self._next_k))

    def get(self, k: int) -> np.ndarray | None:
        """Sample ``k``'s pose; None when it is not due yet or no longer kept."""
        return self._poses.get(k)
