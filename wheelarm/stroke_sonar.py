"""Where the sonar puts the panel along a press stroke: a second opinion on the vision's depth."""

from __future__ import annotations

import statistics

import numpy as np


class StrokeSonar:
    """The panel's distance from the start of a straight stroke, by the sonar alone.

    A reading taken after the finger travelled t with the finger-to-panel gap g puts the panel
    g + t from the start. The median over the stroke's readings is independent of the vision's
    scale and plane, so a finger sensor that stays silent past it has failed.
    """

    def __init__(self, min_readings: int) -> None:
        self.min_readings = min_readings
        self._times_s: list[float] = []
        self._travels_m: list[float] = []
        self._surfaces_m: list[float] = []

    def note_travel(self, now_s: float, travelled_m: float) -> None:
        """How far the stroke has come at ``now_s`` (times only increase)."""
        if self._times_s and now_s <= self._times_s[-1]:
            return
        self._times_s.append(now_s)
        self._travels_m.append(travelled_m)

    def can_place(self, stamp_s: float) -> bool:
        """Whether the travel at ``stamp_s`` is known yet (a reading newer than the last
        sample waits: placing it at that sample's travel would put the panel too near)."""
        return bool(self._times_s) and stamp_s <= self._times_s[-1]

    def add(self, stamp_s: float, gap_m: float) -> None:
        """A reading's finger-to-panel gap, placed on the stroke by its time stamp."""
        if not self.can_place(stamp_s):
            raise ValueError(f"the stroke's travel at {stamp_s:.3f} s is not known yet")
        # Readings from the hold before the first sample are at the start (travel 0 there).
        travel_m = float(np.interp(stamp_s, self._times_s, self._travels_m, left=0.0))
        self._surfaces_m.append(gap_m + travel_m)

    def surface_m(self) -> float | None:
        """The panel's distance from the stroke's start (m); None with too few readings."""
        if len(self._surfaces_m) < self.min_readings:
            return None
        return statistics.median(self._surfaces_m)

    @property
    def readings(self) -> int:
        return len(self._surfaces_m)
