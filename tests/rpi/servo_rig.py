"""Shared set-up for the servo arm tests: an emulated bus bridged to a driver under lockstep."""

from __future__ import annotations

from typing import Any

import numpy as np
from wheelarm_rpi.emulator.servo import EmulatedServo

from wheelarm.clock import LockstepClock
from wheelarm.config import Config
from wheelarm.drivers import DriverContext

HOME_Q = np.array([0.0, 1.755, -2.41, 0.655, 0.0])
IDS = [11, 12, 13, 14, 15]
# The emulated servos lag their goal by 50 ms: goals led by 4 control periods let them keep the
# commanded speed (the default of one period bounds what a stalled host leaves them doing).
FOLLOWING_LEAD_PERIODS = 4.0
DIRECTIONS = [1, -1, 1, -1, 1]
OFFSETS = [2048, 2000, 2100, 2048, 1900]


def joint_options() -> list[dict[str, Any]]:
    return [
        {"id": i, "offset_ticks": o, "direction": d}
        for i, o, d in zip(IDS, OFFSETS, DIRECTIONS, strict=True)
    ]


def ticks_for(q: np.ndarray) -> list[float]:
    return [
        o + d * qi * 4096 / (2 * np.pi) for qi, o, d in zip(q, OFFSETS, DIRECTIONS, strict=True)
    ]


def servos_at(q: np.ndarray, ticks_per_rev: float = 4096.0) -> list[EmulatedServo]:
    scale = ticks_per_rev / 4096.0
    return [
        EmulatedServo(i, present_ticks=round(t * scale) if scale != 1 else round(t))
        for i, t in zip(IDS, ticks_for(q), strict=True)
    ]


def context(config: Config, clock: LockstepClock) -> DriverContext:
    return DriverContext(clock, config, {})
