"""The truth log's press durations and its contacts with every surface, driven through the arm."""

from __future__ import annotations

import numpy as np
import pytest

from .conftest import Rig
from .test_contact import finger_velocity, place_finger_before, retract


async def push_and_hold(
    rig: Rig, force_n: float, hold_s: float, speed_mps: float = 0.01
) -> list[tuple[float, float]]:
    """Push into the wall until the true force reaches ``force_n``, hold still for ``hold_s``,
    then retract; returns (time, true force) every 5 ms throughout."""
    world = rig.world
    normal = world.scene.normal_base
    trace: list[tuple[float, float]] = []

    async def tick(qdot: np.ndarray) -> None:
        await rig.arm.command_velocity(qdot)
        for _ in range(2):
            await rig.clock.advance(0.005)
            trace.append((world.now(), world.true_force_n()))

    for _ in range(1000):
        if world.true_force_n() >= force_n:
            break
        await tick(finger_velocity(world, -speed_mps * normal))
    else:
        raise AssertionError(f"force {force_n} N never reached")
    for _ in range(round(hold_s / 0.01)):
        await tick(np.zeros(5))
    for _ in range(80):
        await tick(finger_velocity(world, speed_mps * normal))
    await tick(np.zeros(5))
    return trace


def time_above(trace: list[tuple[float, float]], threshold_n: float) -> float:
    return sum(0.005 for _, force in trace if force > threshold_n)


async def test_a_held_press_logs_its_duration_and_one_contact(rig_factory) -> None:
    rig: Rig = await rig_factory()
    world = rig.world
    button = world.scene.buttons[1]
    place_finger_before(world, button.center_uv_m, 0.002)
    trace = await push_and_hold(rig, 3.0, hold_s=1.5)
    truth = world.truth()
    (press,) = truth["presses"]
    assert press["button"] == button.id and press["registered"]
    expected_s = time_above(trace, world.sim.button_actuation_n)
    assert expected_s > 1.5
    assert press["duration_s"] == pytest.approx(expected_s, abs=0.02)
    (contact,) = truth["contacts"]
    assert contact["surface"] == "cap"
    assert contact["peak_force_n"] == pytest.approx(max(f for _, f in trace), abs=0.05)
    assert contact["peak_force_n"] == pytest.approx(truth["max_force_n"])
    centre = np.asarray(truth["buttons"][button.id]["center_base_m"])
    assert np.linalg.norm(np.asarray(contact["point_base_m"]) - centre) < 0.002
    assert contact["duration_s"] >= press["duration_s"]
    assert contact["duration_s"] == pytest.approx(time_above(trace, 0.02), abs=0.02)
    assert contact["time_s"] <= press["time_s"]


async def test_a_press_in_progress_reports_its_duration_so_far(rig_factory) -> None:
    rig: Rig = await rig_factory()
    world = rig.world
    place_finger_before(world, world.scene.buttons[0].center_uv_m, 0.002)
    normal = world.scene.normal_base
    while world.true_force_n() < 3.0:
        await rig.arm.command_velocity(finger_velocity(world, -0.01 * normal))
        await rig.clock.advance(0.01)
    await rig.arm.command_velocity(np.zeros(5))
    first = world.truth()["presses"][0]["duration_s"]
    await rig.clock.advance(0.5)  # the servos rest: no physics steps, the time still counts
    (press,) = world.truth()["presses"]
    assert press["duration_s"] == pytest.approx(first + 0.5, abs=0.01)
    assert world.truth()["contacts"][0]["duration_s"] > 0.5


async def test_touches_of_the_plate_and_wall_are_contacts_not_presses(rig_factory) -> None:
    rig: Rig = await rig_factory()
    world = rig.world
    scene = world.scene
    hw, hh = 0.5 * scene.plate_size_m[0], 0.5 * scene.plate_size_m[1]
    spots = [((hw - 0.004, -hh + 0.004), "plate"), ((hw + 0.03, 0.0), "wall")]
    for spot, _ in spots:
        place_finger_before(world, spot, 0.002)
        # A light touch: above the contact threshold, below the actuation force.
        for _ in range(100):
            if world.true_force_n() >= 1.0:
                break
            await rig.arm.command_velocity(finger_velocity(world, -0.01 * scene.normal_base))
            await rig.clock.advance(0.01)
        await rig.arm.command_velocity(np.zeros(5))
        await rig.clock.advance(0.1)
        await retract(rig)
    truth = world.truth()
    assert truth["presses"] == []
    assert [c["surface"] for c in truth["contacts"]] == [s for _, s in spots]
    for contact, (spot, _) in zip(truth["contacts"], spots, strict=True):
        height = scene.plate_thickness_m if contact["surface"] == "plate" else 0.0
        expected = scene.to_base(np.array([*spot, height]))
        assert np.linalg.norm(np.asarray(contact["point_base_m"]) - expected) < 0.002
        assert 0.9 < contact["peak_force_n"] < 2.0
        assert contact["duration_s"] > 0.1
