"""A touch the finger sensor feels below its contact threshold: a steady, living small force."""

from __future__ import annotations

from collections import deque

LIGHT_TOUCH_N = 0.04  # mean force of the recent readings that counts as a touch (N)
LIGHT_TOUCH_READINGS = 5
LIGHT_TOUCH_WAIT_S = 0.5  # a stroke that ended on a light force waits this long for it (s)


class LightTouch:
    """Whether the finger rests on something the sensor feels but has not flagged yet.

    An unloaded force sensor reads its rest value (an FSR is an open circuit: zero), so a
    steady small force in every one of the last readings is something touching the finger, not
    noise. It counts only while the readings vary as a loaded sensor's do: a sensor stuck at
    one value never feels a light touch, and a dead one stuck at zero never does either.
    """

    def __init__(self) -> None:
        self._forces_n: deque[float] = deque(maxlen=LIGHT_TOUCH_READINGS)
        self._stamp_s: float | None = None

    def update(self, stamp_s: float, force_n: float) -> None:
        """One reading (repeats of the same reading are ignored)."""
        if stamp_s == self._stamp_s:
            return
        self._stamp_s = stamp_s
        self._forces_n.append(force_n)

    @property
    def loaded(self) -> bool:
        """The newest reading is off its rest value: something may be starting to touch."""
        return bool(self._forces_n) and self._forces_n[-1] > 0.0

    @property
    def felt(self) -> bool:
        forces = self._forces_n
        if len(forces) < LIGHT_TOUCH_READINGS or len(set(forces)) == 1:
            return False
        return min(forces) > LIGHT_TOUCH_N / 4 and sum(forces) / len(forces) >= LIGHT_TOUCH_N
