"""A task stage's time limit, counted in the seconds the computer ran at its usual pace."""

from __future__ import annotations

# The vision gives a fresh target this often on a Pi that is not busy (frames/s); slower
# than that, a second of the approach counts only the share the vision managed.
NOMINAL_TARGET_FPS = 5.0
# A pace below this share of the usual is what the user is told about ("going slowly"), until
# it is back above the second: a pace that wavers at the line does not make the words flicker.
BUSY_SHARE = 0.6
NOT_BUSY_SHARE = 0.8
MIN_SHARE = 0.05  # a stalled computer still uses up the limit, only slowly


def pace_share(
    target_fps: float | None, control_hz: float | None, nominal_control_hz: float
) -> float:
    """The share of the usual pace the computer runs the task at now (0..1): the slower of the
    vision's target rate and the control loop's rate, each against what a free computer
    gives. Unknown rates count as the usual pace (there is nothing to wait for)."""
    shares = [1.0]
    if target_fps is not None:
        shares.append(target_fps / NOMINAL_TARGET_FPS)
    if control_hz is not None and nominal_control_hz > 0:
        shares.append(control_hz / nominal_control_hz)
    return max(MIN_SHARE, min(shares))


class StageBudget:
    """``limit_s`` of paced time (a second at share s counts s), within ``max_s`` of wall time.

    A busy computer gets longer, up to the wall-time cap a user would still wait; the verdict
    says which limit ran out.
    """

    def __init__(self, limit_s: float, max_s: float, started_s: float) -> None:
        self.limit_s = limit_s
        self.max_s = max_s
        self.started_s = started_s
        self.paced_s = 0.0
        self.busy = False
        self._last_s = started_s

    def tick(self, now_s: float, share: float) -> None:
        """Count the time since the last tick at ``share`` of its worth (0: not at all)."""
        self.paced_s += max(0.0, now_s - self._last_s) * min(1.0, max(0.0, share))
        self._last_s = now_s
        if share > 0:  # time the vision held the arm back says nothing about the pace
            self.busy = share < (NOT_BUSY_SHARE if self.busy else BUSY_SHARE)

    def expired(self, now_s: float) -> bool:
        return self.paced_s > self.limit_s or now_s - self.started_s > self.max_s

    def elapsed_s(self, now_s: float) -> float:
        return now_s - self.started_s
