"""The feetech arm driver against emulated STS (little-endian) and SCS (big-endian) servos."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from wheelarm_rpi import feetech_protocol as ft
from wheelarm_rpi.emulator.feetech import FeetechEmulator
from wheelarm_rpi.feetech_arm import FeetechArm, FeetechOptions

from wheelarm.clock import LockstepClock
from wheelarm.config import Config
from wheelarm.errors import HardwareFaultError

from .servo_rig import FOLLOWING_LEAD_PERIODS, HOME_Q, IDS, context, joint_options, servos_at

VARIANTS = {
    "sts": {"endian": "little", "ticks": 4096.0, "options": {}},
    "scs": {"endian": "big", "ticks": 1024.0, "options": {"protocol": "scs", "sync_read": False}},
}


@pytest.fixture(params=sorted(VARIANTS))
def variant(request: pytest.FixtureRequest) -> dict[str, Any]:
    return {"name": request.param, **VARIANTS[request.param]}


@pytest.fixture
def emulator(
    variant: dict[str, Any], clock: LockstepClock, tmp_path: Path
) -> Iterator[FeetechEmulator]:
    servos = servos_at(HOME_Q, variant["ticks"])
    emu = FeetechEmulator(
        servos, endian=variant["endian"], now_s=clock.now, link_path=tmp_path / "ttyFT"
    )
    yield emu
    emu.close()


def make_arm(
    config: Config, clock: LockstepClock, emulator: FeetechEmulator, variant: dict[str, Any]
) -> FeetechArm:
    joints = joint_options()
    scale = variant["ticks"] / 4096.0
    for j in joints:
        j["offset_ticks"] = round(j["offset_ticks"] * scale)
    # A generous answer timeout: the emulator thread competes with a loaded CI machine.
    opts = {
        "port": emulator.port,
        "joints": joints,
        "timeout_s": 0.25,
        "max_lead_periods": FOLLOWING_LEAD_PERIODS,
        **variant["options"],
    }
    return FeetechArm(FeetechOptions.model_validate(opts), context(config, clock))


async def test_feedback_and_velocity_following(
    config: Config, clock: LockstepClock, emulator: FeetechEmulator, variant: dict[str, Any]
) -> None:
    arm = make_arm(config, clock, emulator, variant)
    await arm.start()
    try:
        resolution = 2 * np.pi / variant["ticks"]
        start = (await arm.read_state()).positions_rad
        assert np.allclose(start, HOME_Q, atol=1.5 * resolution)
        await arm.set_torque(True)
        qdot = np.array([0.2, 0.0, -0.1, 0.1, 0.0])
        for _ in range(50):
            await arm.read_state()
            await arm.command_velocity(qdot)
            assert emulator.drain()
            await clock.advance(0.02)
        moved = (await arm.read_state()).positions_rad - start
        assert np.allclose(moved, qdot * 0.95, atol=0.01 + 2 * resolution)
    finally:
        await arm.stop()


async def test_goals_are_sign_magnitude_in_the_variants_byte_order(
    config: Config, clock: LockstepClock, emulator: FeetechEmulator, variant: dict[str, Any]
) -> None:
    arm = make_arm(config, clock, emulator, variant)
    await arm.start()
    try:
        await arm.set_torque(True)
        await arm.read_state()
        await arm.command_velocity(np.array([0.5, 0.0, 0.0, 0.0, 0.0]))
        assert emulator.drain()
        sync_writes = [r for r in emulator.received if r[0] == ft.Instruction.SYNC_WRITE]
        body = sync_writes[-1]
        assert body[1:3] == bytes([ft.Table.GOAL_POSITION, 2])
        first_id, raw = body[3], body[4:6]
        assert first_id == IDS[0]
        goal = ft.decode_sign_magnitude(int.from_bytes(raw, variant["endian"]), 15)
        assert goal == emulator.servos[IDS[0]].goal_ticks
        assert goal > round(2048 * variant["ticks"] / 4096)
    finally:
        await arm.stop()


async def test_status_error_byte_halts_the_arm(
    config: Config, clock: LockstepClock, emulator: FeetechEmulator, variant: dict[str, Any]
) -> None:
    arm = make_arm(config, clock, emulator, variant)
    await arm.start()
    try:
        await arm.set_torque(True)
        emulator.inject_hardware_error(IDS[1], 1 << 2)
        with pytest.raises(HardwareFaultError, match="overheating"):
            await arm.read_state()
        assert not arm.health().ok
    finally:
        await arm.stop()


async def test_bad_checksum_requests_get_no_answer_and_the_bus_recovers(
    config: Config, clock: LockstepClock, emulator: FeetechEmulator, variant: dict[str, Any]
) -> None:
    arm = make_arm(config, clock, emulator, variant)
    await arm.start()
    try:
        emulator.faults.corrupt_replies = 1
        await arm.read_state()  # retried
        emulator.faults.silent = True
        with pytest.raises(HardwareFaultError, match="no answer"):
            await arm.read_state()
        emulator.faults.silent = False
        await clock.advance(1.0)
        await arm.read_state()
        assert arm.health().ok
    finally:
        await arm.stop()


async def test_servo_reports_read_temperature_and_voltage(
    config: Config, clock: LockstepClock, emulator: FeetechEmulator, variant: dict[str, Any]
) -> None:
    arm = make_arm(config, clock, emulator, variant)
    await arm.start()
    try:
        emulator.servos[IDS[0]].temperature_c = 75
        reports = await arm.servo_reports()
        assert reports[0].temperature_c == 75 and any("hot" in p for p in reports[0].problems)
        assert reports[1].voltage_v == pytest.approx(12.0)
    finally:
        await arm.stop()
