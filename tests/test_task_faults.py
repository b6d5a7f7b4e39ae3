"""Failure handling of the press task in the simulator: every fault halts, explains, recovers."""

from __future__ import annotations

import dataclasses
import logging
from typing import Any

import numpy as np
import pytest

from tests.task_harness import Sim, start_sim
from wheelarm.errors import TargetRejectedError
from wheelarm.task import CAMERA_STOPPED, ECHO_SURFACES, LOST_SIGHT, STROKE_SONAR_SEARCH_M
from wheelarm.vision.target import TargetEstimate

pytestmark = [pytest.mark.slow, pytest.mark.lockstep_pool]

FAR_BIAS_M = 0.004  # a vision that puts the button this much too far (m)
NEAR_BIAS_M = 0.006  # ... and this much too near: its search ends 2 mm short of the cap (m)
SERVO_OVERSHOOT_M = 0.001  # how far the finger runs on after a halt at the push speed (m)


async def approaching(sim: Sim) -> None:
    """Touch the central button and run until the arm is servoing towards it."""
    await sim.touch()
    await sim.until(lambda: sim.app.state == "approaching", 30, "approach start")
    await sim.clock.advance(0.3)


async def recover_and_start_again(sim: Sim) -> None:
    """A new task starts after the fault without a restart (and the status still answers)."""
    sim.world.clear_faults()
    await sim.clock.advance(0.5)
    await sim.touch()
    await sim.until(
        lambda: sim.app.state in ("mapping", "approaching"), 5, "a new task after the fault"
    )
    sim.app.stop_motion()


async def test_camera_freeze_halts_within_100_ms_and_aborts() -> None:
    sim = await start_sim()
    try:
        await approaching(sim)
        t_fault = sim.clock.now()
        sim.world.inject_fault("camera_freeze")
        # The loop sees a frame's arrival at its next cycle: halted within two periods of the
        # 0.1 s timeout.
        period_s = 1.0 / sim.app.config.control.rate_hz
        assert await sim.still_after(t_fault + 0.1 + 2 * period_s), "a frozen image drove the arm"
        await sim.until(lambda: sim.app.task is None, 10, "abort after the freeze")
        last = sim.app.last_task
        assert last is not None and last.outcome == "aborted"
        assert last.reason in (CAMERA_STOPPED, LOST_SIGHT)
        assert sim.app.status()["last_task"]["reason"] == last.reason
        await recover_and_start_again(sim)
    finally:
        await sim.close()


async def test_servo_bus_timeout_halts_reports_and_recovers() -> None:
    sim = await start_sim()
    try:
        await approaching(sim)
        t_fault = sim.clock.now()
        sim.world.inject_fault("bus_timeout", 1.0)
        await sim.clock.advance(0.1)
        assert sim.app.state == "fault"
        assert sim.app.status()["fault"]
        assert await sim.still_after(t_fault + 0.06)
        await sim.until(lambda: sim.app.task is None, 10, "abort after the bus fault")
        last = sim.app.last_task
        assert last is not None and last.outcome == "aborted" and "arm stopped" in str(last.reason)
        await sim.clock.advance(1.0)  # the bus answers again
        await recover_and_start_again(sim)
    finally:
        await sim.close()


class TaskLog(logging.Handler):
    """The task's log lines, collected in the process the test runs in."""

    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.lines: list[str] = []
        logger = logging.getLogger("wheelarm.task")
        logger.addHandler(self)
        logger.setLevel(logging.INFO)

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(record.getMessage())

    def close(self) -> None:
        logging.getLogger("wheelarm.task").removeHandler(self)
        super().close()

    def heard(self) -> str:
        said = [line for line in self.lines if line.startswith("at the press the sonar hears ")]
        assert said, "the task did not say which surface the sonar hears"
        return said[-1].removeprefix("at the press the sonar hears ")


async def _stuck_at_zero_when_pressing(sim: Sim) -> dict[str, Any]:
    """Inject a finger sensor stuck at zero as the press starts; the truth after the abort."""
    await sim.touch()
    await sim.until(lambda: sim.app.state == "pressing", 40, "press start")
    sim.world.inject_fault("contact_stuck")  # stuck at what it reads now: nothing
    await sim.until(lambda: sim.app.task is None, 20, "abort with a stuck sensor")
    last = sim.app.last_task
    assert last is not None and last.outcome == "aborted"
    assert last.reason == "the finger sensor did not respond: check the sensor and its cable"
    truth = sim.truth()
    assert truth["max_force_n"] <= sim.app.config.task.max_force_n
    fingertip = np.asarray(truth["fingertip_base_m"])
    wall = truth["wall"]
    clearance = float(np.dot(fingertip - np.asarray(wall["point_base_m"]), wall["normal_base"]))
    assert clearance > 0.01, "the arm must back off after the abort"
    return truth


@pytest.mark.parametrize(("panel", "surface"), [("classic", "plate"), ("dense", "cap")])
async def test_a_sensor_stuck_at_zero_is_caught_within_the_press_travel(
    panel: str, surface: str
) -> None:
    """Where the sonar hears the plate behind the caps (classic panels) its bound is narrow;
    where it hears a neighbouring cap (dense grids) it is wider: both stop a dead sensor within
    the press travel."""
    log = TaskLog()
    sim = await start_sim(f"sim.panel={panel}")
    try:
        truth = await _stuck_at_zero_when_pressing(sim)
        assert log.heard() == ECHO_SURFACES[surface]
        assert 0.0 < truth["max_depth_m"] <= sim.app.config.task.press_travel_m
    finally:
        log.close()
        await sim.close()


def _vision_biased(sim: Sim, further_m: float) -> None:
    """The vision's estimate of the button ``further_m`` further than it is along its normal
    (nearer when negative)."""
    targets = sim.app.vision.target_cam
    publish = targets.publish

    def biased(estimate: TargetEstimate) -> None:
        normal = np.asarray(estimate.normal_cam, dtype=float)
        shifted = np.asarray(estimate.position_cam_m) - further_m * normal
        publish(dataclasses.replace(estimate, position_cam_m=shifted))

    targets.publish = biased  # type: ignore[method-assign]


async def test_the_sonar_ends_a_silent_stroke_when_the_vision_puts_the_button_too_far() -> None:
    sim = await start_sim()
    try:
        # The vision's estimate of the button 4 mm further than it is, along its normal: alone,
        # the search would end 8 mm past the surface.
        _vision_biased(sim, FAR_BIAS_M)
        truth = await _stuck_at_zero_when_pressing(sim)
        # The stroke ends STROKE_SONAR_SEARCH_M past the sonar's surface; here the sonar hears
        # the plate, which the button's cap stands proud of, and the servos' lag comes on top.
        bound_m = sim.world.scene.cap_height_m + STROKE_SONAR_SEARCH_M + SERVO_OVERSHOOT_M
        assert 0.0 < truth["max_depth_m"] <= bound_m
        assert truth["max_depth_m"] < FAR_BIAS_M + sim.app.config.task.contact_search_m
    finally:
        await sim.close()


async def test_a_stroke_short_of_the_button_searches_on_as_far_as_the_sonar_puts_it() -> None:
    log = TaskLog()
    sim = await start_sim()
    try:
        _vision_biased(sim, -NEAR_BIAS_M)
        button = await sim.touch()
        await sim.until(lambda: sim.app.task is None, 60, "the press")
        last = sim.app.last_task
        assert last is not None and last.outcome == "done", last
        presses = [p for p in sim.truth()["presses"] if p["registered"]]
        assert [p["button"] for p in presses] == [button["id"]]
        assert any("searching on" in line for line in log.lines)
        # The touch counts from the first stroke's start: past the vision's surface by its bias.
        assert last.surface_error_m is not None
        assert last.surface_error_m == pytest.approx(NEAR_BIAS_M, abs=0.003)
    finally:
        log.close()
        await sim.close()


async def test_a_dead_sensor_searching_on_stops_at_the_sonars_bound() -> None:
    sim = await start_sim()
    try:
        _vision_biased(sim, -NEAR_BIAS_M)
        truth = await _stuck_at_zero_when_pressing(sim)
        # As the sonar's own end during the stroke: the plate it hears plus its margin, the
        # cap proud of it, the servos' lag on top.
        bound_m = sim.world.scene.cap_height_m + STROKE_SONAR_SEARCH_M + SERVO_OVERSHOOT_M
        assert 0.0 < truth["max_depth_m"] <= bound_m
    finally:
        await sim.close()


async def test_the_sonar_measures_the_finger_gap_before_the_press() -> None:
    sim = await start_sim()
    try:
        await sim.touch()
        await sim.until(lambda: sim.app.state == "pressing", 40, "press start")
        assert sim.app.task is not None
        gap_m = sim.app.task.sonar_gap_m()
        truth = sim.truth()
        wall = truth["wall"]
        fingertip = np.asarray(truth["fingertip_base_m"])
        to_plate = float(np.dot(fingertip - np.asarray(wall["point_base_m"]), wall["normal_base"]))
        to_plate -= sim.world.scene.plate_thickness_m
        assert gap_m is not None
        # Sonar noise (a median of a few 3 mm readings) and caps proud of the plate in its cone.
        assert gap_m == pytest.approx(to_plate, abs=0.005)
        assert to_plate == pytest.approx(sim.app.config.task.standoff_m, abs=0.01)
    finally:
        await sim.close()


async def test_bad_sonar_and_dropped_frames_degrade_gracefully() -> None:
    """Sonar dropouts and outliers are gated and dropped frames never drive the arm on stale
    targets: the press still lands on the touched button (one full press covers both)."""
    sim = await start_sim("sim.faults.sonar_dropout_rate=0.3", "sim.faults.sonar_outlier_rate=0.1")
    try:
        button = await sim.touch()
        await sim.until(lambda: sim.app.state == "approaching", 30, "approach start")
        sim.world.inject_fault("camera_drop", 1.0)
        await sim.until(lambda: sim.app.task is None, 60, "task end with a bad sonar")
        last = sim.app.last_task
        assert last is not None and last.outcome == "done", last
        truth = sim.truth()
        assert not truth["collisions"]
        presses = [p for p in truth["presses"] if p["registered"]]
        assert [p["button"] for p in presses] == [button["id"]]
        assert truth["max_force_n"] < sim.app.config.task.max_force_n
    finally:
        await sim.close()


async def test_unreachable_button_is_refused_before_the_arm_moves() -> None:
    # Short links: the panel is in view but beyond the arm's reach.
    sim = await start_sim("robot.joints.1.a=0.15", "robot.joints.2.a=0.15")
    try:
        start_q = sim.joints()
        with pytest.raises(TargetRejectedError, match="out of reach"):
            await sim.touch()
        await sim.clock.advance(0.5)
        assert np.abs(sim.joints() - start_q).max() < 1e-3
        assert sim.app.task is None
    finally:
        await sim.close()


async def test_one_wild_sonar_reading_does_not_refuse_a_reachable_button() -> None:
    sim = await start_sim("sim.faults.sonar_outlier_rate=0.2")
    try:
        for _ in range(3):
            await sim.clock.advance(1.0)  # a fresh window of readings each time

            def wild() -> bool:
                reading = sim.app.topics.ranges.latest()
                return reading is not None and (reading.distance_m or 0.0) > 1.0

            await sim.until(wild, 30, "a wild sonar reading")
            await sim.touch()
            assert sim.app.task is not None
            sim.app.stop_motion()
            await sim.until(lambda: sim.app.task is None, 2, "stop")
    finally:
        await sim.close()


async def test_target_refused_while_unpowered_or_busy() -> None:
    sim = await start_sim()
    try:
        await sim.app.set_power(False)
        await sim.clock.advance(0.1)
        with pytest.raises(TargetRejectedError, match="powered off"):
            await sim.touch()
        await sim.app.set_power(True)
        await sim.clock.advance(0.1)
        await sim.touch()
        with pytest.raises(TargetRejectedError, match="already running"):
            await sim.touch()
        sim.app.stop_motion()
        await sim.until(lambda: sim.app.task is None, 2, "stop")
        assert sim.app.last_task is not None and sim.app.last_task.outcome == "stopped"
        assert sim.app.state == "stopped"
    finally:
        await sim.close()


async def test_client_disconnect_during_a_task_follows_the_config() -> None:
    for policy, expect_running in (("continue", True), ("stop", False)):
        sim = await start_sim(f"task.on_client_disconnect={policy}")
        try:
            await approaching(sim)
            sim.app.client_disconnected(jogging=False)
            await sim.clock.advance(0.3)
            assert (sim.app.task is not None) is expect_running, policy
        finally:
            await sim.close()


async def test_a_failing_stage_ends_the_task_with_its_reason_not_as_a_user_stop() -> None:
    sim = await start_sim()
    try:
        await sim.touch()
        await sim.clock.advance(0.2)
        sim.app._stage_failed("SIFT tracker", RuntimeError("boom"))
        await sim.until(lambda: sim.app.task is None, 5, "task end after a stage failure")
        last = sim.app.last_task
        assert last is not None and last.outcome == "aborted"
        assert "SIFT tracker failed: boom" in str(last.reason)
        assert await sim.still_after(sim.clock.now())
    finally:
        await sim.close()
