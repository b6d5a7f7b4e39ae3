"""Where the arm was: recent joint states by stamp, and the camera's motion between two of them."""

from __future__ import annotations

import bisect
import math
from collections import deque

import numpy as np

from wheelarm.drivers import JointState
from wheelarm.geometry import invert
from wheelarm.kinematics import ArmModel


class JointHistory:
    """Recent joint states, interpolated to any stamp inside the window.

    At most ``max_states`` states are kept, none older than ``keep_s`` before the newest. A
    stamp past either end gets that end's joints while it is at most ``hold_s`` away, else
    None. A state older than the newest is ignored; one at the newest's stamp replaces it.
    """

    def __init__(
        self, max_states: int | None = None, keep_s: float = math.inf, hold_s: float = math.inf
    ) -> None:
        self._keep_s = keep_s
        self._hold_s = hold_s
        self._stamps: deque[float] = deque(maxlen=max_states)
        self._q: deque[np.ndarray] = deque(maxlen=max_states)

    def add(self, state: JointState) -> None:
        stamp_s = state.stamp_s
        q = np.array(state.positions_rad, dtype=float)
        if self._stamps and stamp_s <= self._stamps[-1]:
            if stamp_s == self._stamps[-1]:
                self._q[-1] = q
            return
        self._stamps.append(stamp_s)
        self._q.append(q)
        while self._stamps[0] < stamp_s - self._keep_s:
            self._stamps.popleft()
            self._q.popleft()

    def at(self, stamp_s: float) -> np.ndarray | None:
        """Joint angles at ``stamp_s``, or None."""
        if not self._stamps:
            return None
        if stamp_s >= self._stamps[-1]:
            return self._q[-1].copy() if stamp_s - self._stamps[-1] <= self._hold_s else None
        if stamp_s <= self._stamps[0]:
            return self._q[0].copy() if self._stamps[0] - stamp_s <= self._hold_s else None
        i = bisect.bisect_left(self._stamps, stamp_s)
        t0, t1 = self._stamps[i - 1], self._stamps[i]
        w = (stamp_s - t0) / (t1 - t0)
        return (1.0 - w) * self._q[i - 1] + w * self._q[i]


def camera_motion(arm: ArmModel, q_then: np.ndarray, q_now: np.ndarray) -> np.ndarray:
    """The camera at joints ``q_then`` seen from the camera at ``q_now`` (4×4, metric): it maps
    points of the earlier camera frame into the current one."""
    return invert(arm.forward(q_now, "camera")) @ arm.forward(q_then, "camera")
