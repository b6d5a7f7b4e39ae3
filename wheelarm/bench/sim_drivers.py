"""The simulator's camera, sonar and arm on one shared world, as the vision benches use them."""

from __future__ import annotations

from dataclasses import dataclass

from wheelarm.drivers import (
    ArmDriver,
    CameraDriver,
    Driver,
    DriverContext,
    Kind,
    NoOptions,
    RangeDriver,
    load_driver_class,
)
from wheelarm.extensions import SimulatedWorld, load_simulator

SIM_DRIVER = "sim"  # the simulator's entry point name in every driver group


@dataclass(frozen=True)
class SimRig:
    """Started sim drivers and the world they share."""

    camera: CameraDriver
    sonar: RangeDriver
    arm: ArmDriver
    world: SimulatedWorld


def _sim_driver(kind: Kind, context: DriverContext) -> Driver:
    return load_driver_class(kind, SIM_DRIVER)(NoOptions(), context)


async def start_sim_rig(context: DriverContext) -> SimRig:
    """The sim camera, sonar and arm started on ``context``; the world the first one built."""
    camera = _sim_driver("camera", context)
    sonar = _sim_driver("range", context)
    arm = _sim_driver("arm", context)
    if not (
        isinstance(camera, CameraDriver)
        and isinstance(sonar, RangeDriver)
        and isinstance(arm, ArmDriver)
    ):
        raise TypeError(f"the {SIM_DRIVER!r} drivers are not a camera, a range sensor and an arm")
    for driver in (camera, sonar, arm):
        await driver.start()
    world = load_simulator().world_in(context.shared)
    if world is None:
        raise RuntimeError("the sim drivers started without a simulated world")
    return SimRig(camera, sonar, arm, world)
