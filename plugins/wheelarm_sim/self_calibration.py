"""The simulated finger measured at start, as `wheelarm calibrate finger` measures a real one."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from wheelarm.clock import LockstepClock
from wheelarm.finger_calibration import calibrate_lockstep
from wheelarm_sim.sim_config import sim_config

if TYPE_CHECKING:
    from wheelarm.config import Config

log = logging.getLogger(__name__)

STEP_S = 0.1  # simulated time the calibration's clock moves at a time (s)
DEVICES = ("camera", "arm")  # the calibration looks with the one and moves the other


def needs_calibration(config: Config) -> bool:
    """A wall-clock app on the simulated arm and camera that asks for it (lockstep runs, the
    tests' and benchmarks', set their finger themselves)."""
    sim = sim_config(config)
    on_sim = all(getattr(config.drivers, kind).driver == "sim" for kind in DEVICES)
    return on_sim and sim.calibrate_finger and sim.clock == "realtime"


async def calibrated_config(config: Config) -> Config:
    """``config`` with the finger mount the calibration measures on a lockstep copy of the
    configured world (same seed, so the same build errors), before the app starts."""
    from wheelarm_sim.world import SHARED_KEY, SimWorld

    copy = config.model_copy(deep=True)
    sim = sim_config(copy)
    sim.clock = "lockstep"
    sim.world = None  # the copy has its own world, whatever the app connects to
    sim.render_finger = True  # the camera sees the finger's marker, as a real one does
    clock = LockstepClock()
    world = SimWorld(copy, clock)
    measured, calib = await calibrate_lockstep(copy, clock, {SHARED_KEY: world}, STEP_S)
    log.info("simulator: finger calibrated at start: %s", calib.summary())
    out = config.model_copy(deep=True)
    out.robot.mounts.finger = measured.robot.mounts.finger
    # The simulated arm stays built to the drawing: a world the app builds from ``out`` would
    # otherwise put its true finger the measured correction further (the press off by it).
    built = sim_config(out)
    if built.built_finger_xyz is None:
        built.built_finger_xyz = list(config.robot.mounts.finger.xyz)
    return out
