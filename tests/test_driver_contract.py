"""Every registered driver of every kind honours the driver contract of docs/design.md §6."""

from __future__ import annotations

import asyncio
import inspect
import json
import subprocess
import sys
import typing
from pathlib import Path

import numpy as np
import pytest
from pydantic import BaseModel, ValidationError

from wheelarm.clock import LockstepClock
from wheelarm.config import load_config
from wheelarm.drivers import (
    BASES,
    GROUPS,
    ArmDriver,
    CameraDriver,
    ContactDriver,
    DriverContext,
    Health,
    RangeDriver,
    entry_points,
    load_driver_class,
)
from wheelarm.errors import DriverNotFoundError

ROOT = Path(__file__).resolve().parent.parent
ALL = [(kind, name) for kind in GROUPS for name in sorted(entry_points(kind))]
ASYNC_METHODS = {
    "camera": ("start", "stop", "next_frame"),
    "range": ("start", "stop", "read"),
    "contact": ("start", "stop", "read"),
    "arm": ("start", "stop", "read_state", "command_velocity", "set_torque"),
}
SYNC_METHODS = {
    "camera": ("health",),
    "range": ("health",),
    "contact": ("health",),
    "arm": ("health", "emergency_stop"),
}
# Top-level packages of hardware access: importing any of them means a driver not chosen was
# loaded (the sim drivers need none of them).
HARDWARE_PACKAGES = ("wheelarm_rpi", "serial", "gpiozero", "picamera2", "lgpio", "spidev")


def test_every_kind_has_a_sim_driver() -> None:
    for kind in GROUPS:
        assert "sim" in entry_points(kind), kind


@pytest.mark.parametrize(("kind", "name"), ALL, ids=[f"{k}:{n}" for k, n in ALL])
def test_static_contract(kind: str, name: str) -> None:
    cls = load_driver_class(kind, name)  # type: ignore[arg-type]
    assert issubclass(cls, BASES[kind])  # type: ignore[index]
    assert issubclass(cls.Options, BaseModel)
    assert cls.Options.model_config.get("extra") == "forbid", "unknown options must be errors"
    with pytest.raises(ValidationError):
        cls.Options.model_validate({"no_such_option_for_any_driver": 1})
    reason = cls.availability()
    assert reason is None or (isinstance(reason, str) and reason and "\n" not in reason)
    # The app awaits these and calls the others from anywhere (emergency_stop from any thread),
    # so a driver that overrides one must keep it async, or sync, as the base class has it.
    for method in ASYNC_METHODS[kind]:
        assert inspect.iscoroutinefunction(getattr(cls, method)), f"{method} must be async"
    for method in SYNC_METHODS[kind]:
        assert not inspect.iscoroutinefunction(getattr(cls, method)), f"{method} must be sync"
    hints = typing.get_type_hints(cls.health)
    assert hints["return"] is Health, "health() must be declared to return a Health"


def test_unknown_driver_names_the_installed_ones() -> None:
    with pytest.raises(DriverNotFoundError) as info:
        load_driver_class("arm", "nonexistent")
    for name in entry_points("arm"):
        assert name in str(info.value)


async def test_sim_drivers_behave_as_the_protocols_say() -> None:
    config = load_config(ROOT / "config.yaml", ["sim.clock=lockstep"])
    clock = LockstepClock()
    context = DriverContext(clock=clock, config=config)
    drivers = {
        kind: load_driver_class(kind, "sim")(  # type: ignore[arg-type]
            load_driver_class(kind, "sim").Options(),  # type: ignore[arg-type]
            context,
        )
        for kind in GROUPS
    }
    for driver in drivers.values():
        await driver.start()
    try:
        camera = drivers["camera"]
        assert isinstance(camera, CameraDriver)
        task = asyncio.create_task(camera.next_frame())
        await clock.advance(0.1)
        first = await task
        task = asyncio.create_task(camera.next_frame(first.seq))
        await clock.advance(0.1)
        second = await task
        assert second.seq > first.seq and second.stamp_s > first.stamp_s
        assert first.image.dtype == np.uint8 and first.image.shape == (480, 640, 3)

        sonar = drivers["range"]
        assert isinstance(sonar, RangeDriver)
        task = asyncio.create_task(sonar.read())
        await clock.advance(0.2)
        reading = await task
        assert reading.status in ("ok", "no_echo", "out_of_range", "stale")
        assert (reading.distance_m is not None) == (reading.status == "ok")

        contact = drivers["contact"]
        assert isinstance(contact, ContactDriver)
        touch = await contact.read()
        assert 0.0 <= touch.force <= 1.0 and touch.contact is False

        arm = drivers["arm"]
        assert isinstance(arm, ArmDriver)
        state = await arm.read_state()
        assert state.positions_rad.shape == (arm.capabilities.n_joints,)
        await arm.command_velocity(np.full(arm.capabilities.n_joints, 0.1))
        await clock.advance(0.3)
        arm.emergency_stop()
        held = (await arm.read_state()).positions_rad
        await clock.advance(0.3)
        assert np.allclose((await arm.read_state()).positions_rad, held, atol=1e-3)
        assert not np.allclose(held, state.positions_rad)
        for kind, driver in drivers.items():
            health = driver.health()
            assert isinstance(health, Health) and isinstance(health.message, str), kind
            assert health.ok is True, f"{kind}: a started sim driver is healthy ({health})"
    finally:
        for driver in drivers.values():
            await driver.stop()


IMPORTS_AFTER_LOAD = """
import asyncio, json, sys
from wheelarm.config import load_config
config = load_config(sys.argv[1], sys.argv[2:])
if config.drivers.arm.driver == "sim":
    from wheelarm.app import App
    from wheelarm.clock import LockstepClock

    async def run() -> None:
        clock = LockstepClock()
        app = App(config, clock=clock, token="t")
        await app.start()
        await clock.advance(0.1)
        assert app.status()["frame_seq"] is not None
        await app.stop()

    asyncio.run(run())
print(json.dumps(sorted(sys.modules)))
"""


def _modules_after_load(*overrides: str) -> set[str]:
    proc = subprocess.run(
        [sys.executable, "-c", IMPORTS_AFTER_LOAD, str(ROOT / "config.yaml"), *overrides],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    return set(json.loads(proc.stdout.strip().splitlines()[-1]))


def _hardware(modules: set[str]) -> list[str]:
    return sorted(m for m in modules if m.split(".")[0] in HARDWARE_PACKAGES)


def test_only_the_chosen_drivers_are_imported() -> None:
    # The whole app on the sim drivers, started and stopped: no hardware module at all.
    modules = _modules_after_load("sim.clock=lockstep")
    assert "wheelarm_sim.drivers" in modules
    assert _hardware(modules) == []
    # A config choosing one hardware driver loads that driver's module and no other driver's.
    joints = ", ".join(f"{{id: {i}, offset_ticks: 2048, direction: 1}}" for i in range(1, 6))
    modules = _modules_after_load(f"drivers.arm={{driver: dynamixel, joints: [{joints}]}}")
    drivers = {m for m in _hardware(modules) if m.startswith("wheelarm_rpi.")}
    assert "wheelarm_rpi.dynamixel_arm" in drivers
    others = {ep.value.split(":")[0] for kind in GROUPS for ep in entry_points(kind).values()}
    others -= {"wheelarm_rpi.dynamixel_arm", "wheelarm_sim.drivers"}
    assert not drivers & others, f"drivers that were not chosen were imported: {drivers & others}"
