"""The vision gives way to the control loop: it takes frames less often while cycles run late."""

from __future__ import annotations

import math
from collections import OrderedDict

# A writer period this much longer than nominal is late: the servos' watchdog (a few periods)
# is then one more delay away from stopping the arm.
LATE_FACTOR = 1.5
# Each decision after late cycles widens the gap between admitted frames by this much (s);
# each decision after on-time cycles only shrinks it by DECAY, so the gap settles just wide
# enough (additive increase, multiplicative decrease).
STEP_S = 0.04
DECAY = 0.85
# The vision never drops below this many frames a second for the control loop's sake: a target
# older than about a second stops the approach anyway.
MAX_INTERVAL_S = 0.5
_NEGLIGIBLE_S = 1e-3
_DECISIONS = 16  # frames whose verdict is kept, so every stage sees the same frames


class GiveWay:
    """Which camera frames the vision may work on, so that the control loop keeps its rate.

    On a computer with CPU to spare every frame is admitted. When the servo writer's periods
    run late (reported through ``note_period``), the vision's threads are what delays it (they
    hold the CPU and the interpreter lock the control path needs), so frames are admitted at
    most every ``interval_s`` until the control loop is on time again. The verdict is per frame
    and remembered: the tracker and the mapper work on the same frames, which the target
    estimate needs (it pairs a fix with the pose of the same frame).
    """

    def __init__(self, period_s: float) -> None:
        self.late_after_s = LATE_FACTOR * period_s
        self.interval_s = 0.0
        self.late_cycles = 0
        self._late = False
        self._admitted_stamp_s = -math.inf
        self._decisions: OrderedDict[int, bool] = OrderedDict()

    def note_period(self, period_s: float) -> None:
        """One servo-writer period as it happened (s)."""
        if period_s > self.late_after_s:
            self._late = True
            self.late_cycles += 1

    def admits(self, seq: int, stamp_s: float) -> bool:
        """Whether the vision works on frame ``seq`` captured at ``stamp_s``."""
        verdict = self._decisions.get(seq)
        if verdict is not None:
            return verdict
        if self._late:
            self.interval_s = min(MAX_INTERVAL_S, self.interval_s + STEP_S)
        else:
            self.interval_s *= DECAY
            if self.interval_s < _NEGLIGIBLE_S:
                self.interval_s = 0.0
        self._late = False
        verdict = self.interval_s == 0.0 or stamp_s - self._admitted_stamp_s >= self.interval_s
        if verdict:
            self._admitted_stamp_s = max(self._admitted_stamp_s, stamp_s)
        self._decisions[seq] = verdict
        while len(self._decisions) > _DECISIONS:
            self._decisions.popitem(last=False)
        return verdict
