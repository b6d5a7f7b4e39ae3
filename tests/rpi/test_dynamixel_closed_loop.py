"""The Dynamixel driver in the closed loop: emulated servos on a pty move the simulated arm."""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from wheelarm_rpi.dynamixel_arm import DynamixelArm, DynamixelOptions
from wheelarm_rpi.emulator.bridge import ServoJointBridge
from wheelarm_rpi.emulator.dynamixel import DynamixelEmulator
from wheelarm_rpi.emulator.sim_bridge import SimServoCoupling, emulated_servos
from wheelarm_rpi.servo_joints import JointMap, ServoJointOptions
from wheelarm_sim.world import SimWorld

from tests.task_harness import Sim
from wheelarm.app import App
from wheelarm.clock import LockstepClock
from wheelarm.config import Config, load_config
from wheelarm.drivers import DriverContext

from .servo_rig import FOLLOWING_LEAD_PERIODS, joint_options

ROOT = Path(__file__).resolve().parents[2]
RAD_PER_TICK = 2 * np.pi / 4096
# Wall time, and simulated time stands still meanwhile: the emulator thread shares the GIL
# with rendering and the mapper on a loaded 2-core machine (250 ms was seen to run out).
TIMEOUT_S = 1.0
RETRIES = 2
CONTROL_PERIOD_S = 0.02


def sim_config(*overrides: str) -> Config:
    return load_config(ROOT / "config.yaml", ["sim.clock=lockstep", "sim.seed=1", *overrides])


def joint_map(config: Config) -> JointMap:
    options = [ServoJointOptions.model_validate(j) for j in joint_options()]
    return JointMap.from_options(options, config.robot.joints, 4096.0)


@dataclass
class Bus:
    """Emulated XL430s at the simulator's start pose, bridged to its joints."""

    emulator: DynamixelEmulator
    bridge: ServoJointBridge


def make_bus(config: Config, clock: LockstepClock) -> Bus:
    jmap = joint_map(config)
    emulator = DynamixelEmulator(
        emulated_servos(jmap, config.sim.start_joints_rad), now_s=clock.now
    )
    return Bus(emulator, ServoJointBridge(emulator, jmap))


@dataclass
class Rig:
    """A world with no sim arm driver, the Dynamixel driver on the bus, the coupling running."""

    clock: LockstepClock
    world: SimWorld
    arm: DynamixelArm
    bus: Bus
    coupling: SimServoCoupling


@pytest.fixture
async def rig() -> AsyncIterator[Rig]:
    clock = LockstepClock()
    config = sim_config()
    bus = make_bus(config, clock)
    try:
        world = SimWorld(config, clock)
        coupling = SimServoCoupling(bus.bridge, world)
        opts = DynamixelOptions.model_validate(
            {
                "port": bus.emulator.port,
                "joints": joint_options(),
                "timeout_s": TIMEOUT_S,
                "retries": RETRIES,
                "max_lead_periods": FOLLOWING_LEAD_PERIODS,
            }
        )
        arm = DynamixelArm(opts, DriverContext(clock, config, {}))
        await arm.start()
        runner = asyncio.create_task(coupling.run(clock))
        try:
            yield Rig(clock, world, arm, bus, coupling)
        finally:
            await arm.stop()
            runner.cancel()
            await asyncio.gather(runner, return_exceptions=True)
    finally:
        bus.emulator.close()


async def drive(arm: DynamixelArm, clock: LockstepClock, qdot: np.ndarray, seconds: float) -> None:
    """The servo writer's cycle: read feedback, command, wait a control period."""
    for _ in range(round(seconds / CONTROL_PERIOD_S)):
        await arm.read_state()
        await arm.command_velocity(qdot)
        await clock.advance(CONTROL_PERIOD_S)


def test_goal_positions_are_clamped_and_replace_the_velocity_command() -> None:
    config = sim_config()
    world = SimWorld(config, LockstepClock())
    world.command_velocity(np.array([0.5, 0, 0, 0, 0]))
    q_max = np.array([j.max for j in config.robot.joints])
    world.set_goal_positions(q_max + 1.0)
    assert np.allclose(world.servo.goal, q_max)
    assert not world.servo.command.any()
    with pytest.raises(ValueError, match="5 finite joint angles"):
        world.set_goal_positions([0.0, np.nan, 0.0, 0.0, 0.0])


async def test_position_goals_move_the_simulated_joints_with_the_servo_lag() -> None:
    clock = LockstepClock()
    config = sim_config("sim.backlash_rad=0", "sim.encoder_ticks_per_rev=16777216")
    world = SimWorld(config, clock)
    q0 = world.true_joints()
    step = np.array([0.0, 0.0, 0.0, 0.001, 0.0])  # tiny: the accel limit hardly binds
    world.set_goal_positions(q0 + step)
    lag_s = config.sim.servo_lag_s
    await clock.advance(lag_s)
    moved = (world.true_joints() - q0)[3]
    assert moved == pytest.approx(step[3] * (1 - np.exp(-1.0)), rel=0.1)
    await clock.advance(1.0)
    assert np.allclose(world.true_joints(), q0 + step, atol=1e-6)


async def test_torque_off_ignores_goals() -> None:
    clock = LockstepClock()
    world = SimWorld(sim_config(), clock)
    q0 = world.true_joints()
    world.set_torque(False)
    world.set_goal_positions(q0 + 0.3)
    await clock.advance(0.5)
    assert np.array_equal(world.true_joints(), q0)


async def test_driver_velocities_move_the_simulated_arm_through_the_bus(rig: Rig) -> None:
    clock, world, arm = rig.clock, rig.world, rig.arm
    q0 = world.true_joints()
    assert not world.servo.torque_on, "the emulated servos start unpowered, so does the arm"
    await arm.set_torque(True)
    await clock.advance(CONTROL_PERIOD_S)
    assert world.servo.torque_on
    qdot = np.array([0.2, -0.1, 0.15, 0.1, -0.3])
    await drive(arm, clock, qdot, 1.0)
    moved = world.true_joints() - q0
    # The goal ramps at qdot; the simulated servo trails it by about qdot·lag.
    lag_s = world.sim.servo_lag_s
    assert np.allclose(moved, qdot * (1.0 - lag_s), atol=0.02)
    state = await arm.read_state()
    encoder = world.joint_state()[0]
    assert np.allclose(state.positions_rad, encoder, atol=1.5 * RAD_PER_TICK)
    assert np.allclose(state.velocities_rps, qdot, atol=0.05)
    assert not world.servo.command.any(), "the world's arm saw a velocity command"
    assert rig.coupling.steps >= 1.0 / world.dt_s


async def test_torque_off_on_the_bus_releases_the_simulated_arm(rig: Rig) -> None:
    clock, world, arm = rig.clock, rig.world, rig.arm
    await arm.set_torque(True)
    await drive(arm, clock, np.array([0.3, 0, 0, 0, 0]), 0.3)
    await arm.set_torque(False)
    await clock.advance(CONTROL_PERIOD_S)
    assert not world.servo.torque_on
    held = world.true_joints()
    await drive(arm, clock, np.array([0.3, 0, 0, 0, 0]), 0.3)
    assert np.array_equal(world.true_joints(), held)


async def test_a_servo_with_a_hardware_error_holds_while_the_others_move(rig: Rig) -> None:
    clock, world, arm, bus = rig.clock, rig.world, rig.arm, rig.bus
    await arm.set_torque(True)
    await clock.advance(CONTROL_PERIOD_S)
    q0 = world.true_joints()
    bus.emulator.inject_hardware_error(bus.bridge.joint_map.ids[0], 1 << 2)
    for _ in range(20):
        # The driver halts on the alert; write goals straight to the bus as another master.
        bus.emulator.servos[bus.bridge.joint_map.ids[1]].goal_ticks -= 10
        await clock.advance(CONTROL_PERIOD_S)
    moved = world.true_joints() - q0
    assert abs(moved[0]) < 1e-9
    assert moved[1] > 100 * RAD_PER_TICK  # direction -1: fewer ticks, a larger angle


@pytest.mark.slow
async def test_full_press_with_the_dynamixel_driver_in_the_closed_loop(
    record_property: Any,
) -> None:
    clock = LockstepClock()
    bus = make_bus(sim_config(), clock)
    arm_section = {
        "driver": "dynamixel",
        "port": bus.emulator.port,
        "joints": joint_options(),
        "timeout_s": TIMEOUT_S,
        "retries": RETRIES,
        "max_lead_periods": FOLLOWING_LEAD_PERIODS,
    }
    config = sim_config(f"drivers.arm={json.dumps(arm_section)}")
    app = App(config, clock=clock, token="test")
    runner: asyncio.Task[None] | None = None
    wall_start = time.monotonic()
    try:
        await app.start()
        sim = Sim(app, clock)
        assert isinstance(app.arm, DynamixelArm), "the sim arm driver would drive the world too"
        coupling = SimServoCoupling(bus.bridge, sim.world)
        runner = asyncio.create_task(coupling.run(clock))
        await clock.advance(0.3)
        await app.set_power(True)
        await clock.advance(0.2)
        assert app.powered() and sim.world.servo.torque_on
        q_start = sim.joints()
        button = await sim.touch()
        t_touch = clock.now()
        await sim.until(lambda: app.task is None, 90, "the press task's end")
        duration_s = clock.now() - t_touch
        truth = sim.truth()
        last = app.last_task
        assert last is not None and last.outcome == "done", (last, sim.brief())
        registered = [p for p in truth["presses"] if p["registered"]]
        assert [p["button"] for p in registered] == [button["id"]]
        assert not truth["collisions"]
        assert np.abs(sim.joints() - q_start).max() > 0.05, "the arm never moved"
        assert not sim.world.servo.command.any(), "the world's arm saw a velocity command"
        assert app.arm.faults == 0 and app.arm.health().ok
        press = registered[0]
        record_property("button", button["id"])
        record_property("contact_offset_m", press["offset_m"])
        record_property("peak_force_n", press["peak_force_n"])
        record_property("max_force_n", truth["max_force_n"])
        record_property("task_s", duration_s)
        record_property("wall_s", time.monotonic() - wall_start)
        record_property("coupling_steps", coupling.steps)
    finally:
        await app.stop()
        if runner is not None:
            runner.cancel()
            await asyncio.gather(runner, return_exceptions=True)
        bus.emulator.close()
