"""The dynamixel arm driver against emulated XL430 servos on a pseudo-terminal, in lockstep."""

from __future__ import annotations

from collections.abc import AsyncIterator, Iterator
from pathlib import Path

import numpy as np
import pytest
from wheelarm_rpi import dynamixel_protocol as dxl
from wheelarm_rpi.dynamixel_arm import DynamixelArm, DynamixelOptions
from wheelarm_rpi.emulator.bridge import ServoJointBridge
from wheelarm_rpi.emulator.dynamixel import DynamixelEmulator

from wheelarm.clock import LockstepClock
from wheelarm.config import Config
from wheelarm.errors import ConfigError, DriverUnavailableError, HardwareFaultError

from .servo_rig import FOLLOWING_LEAD_PERIODS, HOME_Q, IDS, context, joint_options, servos_at

RAD_PER_TICK = 2 * np.pi / 4096
TIMEOUT_S = 0.25  # generous: the emulator thread competes with a loaded CI machine


@pytest.fixture
def emulator(clock: LockstepClock, tmp_path: Path) -> Iterator[DynamixelEmulator]:
    emu = DynamixelEmulator(servos_at(HOME_Q), now_s=clock.now, link_path=tmp_path / "ttyDXL")
    yield emu
    emu.close()


def make_arm(config: Config, clock: LockstepClock, port: str, **extra: object) -> DynamixelArm:
    options = {"port": port, "joints": joint_options(), "timeout_s": TIMEOUT_S}
    options["max_lead_periods"] = FOLLOWING_LEAD_PERIODS
    opts = DynamixelOptions.model_validate({**options, **extra})
    return DynamixelArm(opts, context(config, clock))


@pytest.fixture
async def arm(
    config: Config, clock: LockstepClock, emulator: DynamixelEmulator
) -> AsyncIterator[DynamixelArm]:
    driver = make_arm(config, clock, emulator.port)
    await driver.start()
    yield driver
    await driver.stop()


async def drive(
    arm: DynamixelArm,
    clock: LockstepClock,
    emulator: DynamixelEmulator,
    qdot: np.ndarray,
    seconds: float,
) -> None:
    """The servo writer's cycle at 50 Hz: read feedback, command, wait a period."""
    for _ in range(round(seconds * 50)):
        await arm.read_state()
        await arm.command_velocity(qdot)
        assert emulator.drain()  # the goal lands at this simulated time, not a later one
        await clock.advance(0.02)


async def test_feedback_maps_ticks_to_joint_angles(arm: DynamixelArm) -> None:
    state = await arm.read_state()
    assert np.allclose(state.positions_rad, HOME_Q, atol=RAD_PER_TICK)
    assert not state.torque_on
    assert arm.health().ok


async def test_start_configures_position_mode_and_the_bus_watchdog(
    arm: DynamixelArm, emulator: DynamixelEmulator
) -> None:
    for servo_id in IDS:
        table = emulator.tables[servo_id]
        assert table[dxl.XTable.OPERATING_MODE] == dxl.OPERATING_MODE_POSITION
        assert table[dxl.XTable.BUS_WATCHDOG] == 5  # 0.1 s in 20 ms units


@pytest.mark.parametrize("lead_periods", [1.0, 4.0])
async def test_velocity_commands_become_goals_the_servos_follow(
    config: Config, clock: LockstepClock, emulator: DynamixelEmulator, lead_periods: float
) -> None:
    arm = make_arm(config, clock, emulator.port, max_lead_periods=lead_periods)
    await arm.start()
    await arm.set_torque(True)
    qdot = np.array([0.2, -0.1, 0.15, 0.0, -0.3])
    start = (await arm.read_state()).positions_rad
    await drive(arm, clock, emulator, qdot, 1.0)
    moved = (await arm.read_state()).positions_rad - start
    await arm.stop()
    # The servos (tau = 0.05 s) lag their goal by about v·tau. A goal held within one period's
    # travel (20 ms) of them moves them at about half the speed, never faster; a lead of 4
    # periods (above tau) lets them hold the commanded speed.
    if lead_periods == 1.0:
        assert np.all(np.abs(moved) <= 0.6 * np.abs(qdot) + 2 * RAD_PER_TICK)
        assert np.all(np.abs(moved) >= 0.4 * np.abs(qdot) - 2 * RAD_PER_TICK)
    else:
        assert np.allclose(moved, qdot * (1.0 - 0.05), atol=0.01)


async def test_goal_never_leads_by_more_than_one_period_at_the_commanded_speed(
    config: Config, clock: LockstepClock, emulator: DynamixelEmulator
) -> None:
    arm = make_arm(config, clock, emulator.port, max_lead_periods=1.0)  # the default
    await arm.start()
    await arm.set_torque(True)
    emulator.servos[IDS[1]].external = True  # an obstacle: the shoulder does not move
    qdot_rps = 0.5
    await drive(arm, clock, emulator, np.array([0.0, qdot_rps, 0.0, 0.0, 0.0]), 2.0)
    servo = emulator.servos[IDS[1]]
    lead_rad = abs(servo.goal_ticks - servo.present_ticks) * RAD_PER_TICK
    await arm.stop()
    # What the servo was last told is what it does if the host stalls now: one period's travel.
    assert 0.5 * qdot_rps * 0.02 < lead_rad <= qdot_rps * 0.02 + 2 * RAD_PER_TICK


async def test_joint_limits_bound_the_goals(
    arm: DynamixelArm, clock: LockstepClock, emulator: DynamixelEmulator, config: Config
) -> None:
    await arm.set_torque(True)
    await drive(arm, clock, emulator, np.array([0.0, 0.0, 0.0, 1.5, 0.0]), 4.0)
    q = (await arm.read_state()).positions_rad
    assert q[3] == pytest.approx(config.robot.joints[3].max, abs=2 * RAD_PER_TICK)


async def test_emergency_stop_holds_where_the_arm_was_measured(
    arm: DynamixelArm, clock: LockstepClock, emulator: DynamixelEmulator
) -> None:
    await arm.set_torque(True)
    await drive(arm, clock, emulator, np.array([0.5, 0.0, 0.0, 0.0, 0.0]), 0.5)
    measured = (await arm.read_state()).positions_rad
    arm.emergency_stop()
    assert emulator.drain()
    await clock.advance(0.5)
    emulator.tick()
    base = emulator.servos[IDS[0]]
    held = (base.present_ticks - 2048) * RAD_PER_TICK
    assert held == pytest.approx(measured[0], abs=2 * RAD_PER_TICK)


async def test_lost_replies_are_retried_without_a_fault(
    arm: DynamixelArm, emulator: DynamixelEmulator
) -> None:
    for fault in ("drop_replies", "corrupt_replies", "truncate_replies"):
        setattr(emulator.faults, fault, 1)
        await arm.read_state()
        assert getattr(emulator.faults, fault) == 0
    assert arm.health().ok and arm.faults == 0


async def test_a_dead_bus_halts_reports_and_reconnects(
    arm: DynamixelArm, clock: LockstepClock, emulator: DynamixelEmulator
) -> None:
    await arm.set_torque(True)
    emulator.faults.silent = True
    with pytest.raises(HardwareFaultError, match="no answer"):
        await arm.read_state()
    assert not arm.health().ok and "halted" in arm.health().message
    emulator.faults.silent = False
    with pytest.raises(HardwareFaultError):
        await arm.read_state()  # too soon: reconnects only every reconnect_interval_s
    await clock.advance(1.0)
    state = await arm.read_state()
    assert np.allclose(state.positions_rad, HOME_Q, atol=2 * RAD_PER_TICK)
    assert arm.health().ok and state.torque_on


async def test_unplugged_adapter_is_reopened_through_its_stable_name(
    arm: DynamixelArm, clock: LockstepClock, emulator: DynamixelEmulator
) -> None:
    emulator.pty.replug()
    with pytest.raises(HardwareFaultError):
        await arm.read_state()
    await clock.advance(1.0)
    await arm.read_state()
    assert arm.health().ok and arm.faults == 1


async def test_hardware_error_halts_and_names_the_fault(
    arm: DynamixelArm, clock: LockstepClock, emulator: DynamixelEmulator
) -> None:
    await arm.set_torque(True)
    emulator.inject_hardware_error(IDS[2], 1 << 5)
    with pytest.raises(HardwareFaultError, match="overload"):
        await arm.read_state()
    await clock.advance(1.0)
    with pytest.raises(HardwareFaultError, match="overload"):
        await arm.read_state()  # still broken: reconnecting does not hide it
    assert "overload" in arm.health().message


async def test_tripped_bus_watchdog_is_detected_and_rearmed(
    arm: DynamixelArm, clock: LockstepClock, emulator: DynamixelEmulator
) -> None:
    await arm.set_torque(True)
    await clock.advance(0.5)  # the control loop stalls for 0.5 s
    emulator.tick()
    assert emulator.watchdog_tripped(IDS[0])
    await drive(arm, clock, emulator, np.array([0.3, 0.0, 0.0, 0.0, 0.0]), 0.5)
    assert not emulator.watchdog_tripped(IDS[0])
    assert (await arm.read_state()).positions_rad[0] > 0.1


async def test_servo_reports_cover_every_servo(
    arm: DynamixelArm, emulator: DynamixelEmulator
) -> None:
    emulator.servos[IDS[4]].voltage_v = 5.9
    reports = await arm.servo_reports()
    assert [r.reachable for r in reports] == [True] * 5
    assert reports[0].temperature_c == 36 and reports[0].voltage_v == pytest.approx(12.0)
    assert any("supply 5.9 V" in p for p in reports[4].problems)
    assert not reports[0].problems


async def test_missing_servo_fails_start_with_its_id(
    config: Config, clock: LockstepClock, emulator: DynamixelEmulator
) -> None:
    emulator.faults.missing_ids = {IDS[3]}
    driver = make_arm(config, clock, emulator.port)
    with pytest.raises(HardwareFaultError, match=f"servo {IDS[3]} does not answer"):
        await driver.start()


async def test_limits_outside_one_turn_are_refused_with_the_fix(
    config: Config, clock: LockstepClock, emulator: DynamixelEmulator
) -> None:
    joints = joint_options()
    joints[0]["offset_ticks"] = 100
    driver = make_arm(config, clock, emulator.port)
    driver = DynamixelArm(
        DynamixelOptions.model_validate(
            {"port": emulator.port, "joints": joints, "timeout_s": TIMEOUT_S}
        ),
        driver.context,
    )
    with pytest.raises(DriverUnavailableError, match=r"joints\[0\].*offset_ticks"):
        await driver.start()


async def test_missing_port_is_a_clear_error(config: Config, clock: LockstepClock) -> None:
    driver = make_arm(config, clock, "/dev/ttyNOPE")
    with pytest.raises(HardwareFaultError, match="/dev/ttyNOPE"):
        await driver.start()


async def test_bridge_lets_an_outside_arm_model_close_the_loop(
    arm: DynamixelArm, clock: LockstepClock, emulator: DynamixelEmulator, config: Config
) -> None:
    bridge = ServoJointBridge.from_options(emulator, joint_options(), config.robot.joints)
    q = HOME_Q.copy()
    bridge.set_positions_rad(q)
    await arm.set_torque(True)
    qdot = np.array([0.1, 0.05, 0.0, -0.1, 0.2])
    for _ in range(50):
        assert np.allclose((await arm.read_state()).positions_rad, q, atol=RAD_PER_TICK)
        await arm.command_velocity(qdot)
        goal = bridge.goals_rad()
        assert bridge.torque_on().all()
        q = q + 0.5 * (goal - q)  # the outside model: a servo that halves its error per step
        bridge.set_positions_rad(q)
        await clock.advance(0.02)
    assert np.allclose(q - HOME_Q, qdot * 1.0, atol=0.02)


def test_one_servo_per_joint_is_a_config_error(config: Config, clock: LockstepClock) -> None:
    opts = DynamixelOptions.model_validate({"joints": joint_options()[:4]})
    with pytest.raises(ConfigError, match=r"4 servos but robot\.joints has 5"):
        DynamixelArm(opts, context(config, clock))
