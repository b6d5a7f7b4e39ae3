"""Contact safety in every mode, judged by the simulator's true force and finger position."""

from __future__ import annotations

import numpy as np
import pytest

from tests.task_harness import Sim, start_sim
from wheelarm.reach import solve_press_pose

pytestmark = [pytest.mark.slow, pytest.mark.lockstep_pool]


def place_at_standoff(sim: Sim, standoff_m: float = 0.05) -> dict[str, object]:
    """Teleport the true finger ``standoff_m`` in front of the central button, pointing at it."""
    button = sim.central_button()
    wall = sim.truth()["wall"]
    normal = np.asarray(wall["normal_base"], dtype=float)
    centre = np.asarray(button["center_base_m"], dtype=float)
    model = sim.world.true_model
    pose = solve_press_pose(
        model,
        sim.joints(),
        centre + standoff_m * normal,
        -normal,
        sim.app.config.robot.joint_margin_rad,
    )
    assert pose.reachable, pose.reason
    sim.world.set_joints(pose.q)
    return button


def clearance_m(sim: Sim) -> float:
    """True finger tip height over the plate (negative: pressed into it)."""
    truth = sim.truth()
    wall = truth["wall"]
    tip = np.asarray(truth["fingertip_base_m"])
    height = float(np.dot(tip - np.asarray(wall["point_base_m"]), wall["normal_base"]))
    return height - sim.world.scene.plate_thickness_m


async def jog_for(sim: Sim, linear: tuple[float, float, float], seconds: float) -> None:
    """Hold the stick as the GUI does: a command every 0.1 s."""
    for _ in range(round(seconds / 0.1)):
        sim.app.jog(linear, (0.0, 0.0, 0.0))
        await sim.clock.advance(0.1)


async def test_a_full_speed_jog_into_the_panel_stops_at_contact_and_jogs_away() -> None:
    sim = await start_sim()
    try:
        place_at_standoff(sim)
        await sim.clock.advance(0.3)
        await jog_for(sim, (0.0, 0.0, 1.0), 3.0)  # "Closer", full deflection, for 15 cm
        truth = sim.truth()
        limit = sim.app.config.task.max_force_n
        assert 0.0 < truth["max_force_n"] <= limit
        status = sim.app.status()
        assert status["contact"]["contact"]
        assert status["motion"]["motion"] == "contact"
        assert status["fault"] is None
        assert await sim.still_after(sim.clock.now()), "a touching finger went on moving"
        before = clearance_m(sim)
        await jog_for(sim, (0.0, 0.0, -1.0), 0.5)  # "Away" works at once
        assert clearance_m(sim) > before + 0.01
        assert sim.world.true_force_n() == 0.0
    finally:
        await sim.close()


@pytest.mark.parametrize("full_scale_n", [10.0, 6.0])
async def test_too_much_force_in_any_mode_backs_off_and_faults(full_scale_n: float) -> None:
    """A push past the limit (or to a sensor's full scale below it) backs off, then holds."""
    sim = await start_sim(f"sim.fsr_full_scale_n={full_scale_n}")
    try:
        place_at_standoff(sim)
        await sim.clock.advance(0.3)
        # A motion that pushes without end: only the force limit stops it.
        sim.app.control.guarded_move(None, 0.02, 0.2, pushes=True)
        await sim.until(lambda: sim.app.control.mode == "backoff", 10, "the back-off")
        await sim.until(lambda: sim.app.state == "fault", 5, "the fault after the back-off")
        config = sim.app.config
        fault = str(sim.app.status()["fault"])
        assert fault.startswith("pressed too hard") and fault.endswith("backed off 1 cm")
        if full_scale_n < config.task.max_force_n:
            assert "the sensor's full scale" in fault
        # One control cycle of pushing past the trigger at most (20 mm/s for 20 ms on 2 N/mm).
        assert sim.truth()["max_force_n"] <= min(full_scale_n, config.task.max_force_n) + 1.0
        assert sim.world.true_force_n() == 0.0
        assert clearance_m(sim) > 0.5 * config.control.backoff_m
        assert await sim.still_after(sim.clock.now())
        sim.app.jog((0.0, 0.0, -0.5), (0.0, 0.0, 0.0))  # the next command leaves the fault
        assert sim.app.status()["fault"] is None
    finally:
        await sim.close()


async def test_a_stop_during_the_press_leaves_the_finger_free() -> None:
    sim = await start_sim()
    try:
        await sim.touch()
        await sim.until(lambda: sim.world.true_force_n() > 2.0, 40, "the press")
        sim.app.stop_motion()
        await sim.until(lambda: sim.app.task is None, 2, "the end of the task")
        assert sim.app.last_task is not None and sim.app.last_task.outcome == "stopped"
        await sim.until(lambda: sim.world.true_force_n() == 0.0, 2, "the finger backing off")
        assert await sim.still_after(sim.clock.now() + 0.5)
        assert 0.0 < clearance_m(sim) <= sim.app.config.control.backoff_m
    finally:
        await sim.close()


@pytest.mark.parametrize("stall_s", [0.5])
async def test_a_host_stall_at_first_contact_stays_below_the_force_limit(stall_s: float) -> None:
    sim = await start_sim()
    try:
        await sim.touch()
        await sim.until(lambda: sim.world.true_force_n() > 0.0, 40, "the first touch")
        sim.world.inject_fault("host_stall", stall_s)
        await sim.until(lambda: sim.app.task is None, 30, "the end of the task")
        truth = sim.truth()
        assert truth["max_force_n"] <= sim.app.config.task.max_force_n
        assert sim.world.servo.watchdog_trips >= 1, "the stall was not a stall"
    finally:
        await sim.close()
