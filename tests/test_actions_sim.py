"""Issue 26 in the lockstep simulator: a hold lasts as asked, a knock taps where touched."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

from tests.task_harness import STEP_S, Sim, start_sim
from wheelarm.actions import parse_action

pytestmark = [pytest.mark.slow, pytest.mark.lockstep_pool]

WALL_PX = (80.0, 420.0)  # bare wall beside the panel at the home pose (tests/web/test_buttons)
DURATION_TOLERANCE_S = 0.3
KNOCK_RADIUS_M = 0.010


@dataclass
class Contact:
    """One true finger contact, as sampled from the truth every step."""

    points_base_m: list[np.ndarray] = field(default_factory=list)
    peak_force_n: float = 0.0


@dataclass
class Watch:
    """What the truth shows over a task: time above the actuation force, each contact."""

    actuation_n: float
    above_s: float = 0.0
    contacts: list[Contact] = field(default_factory=list)
    _touching: bool = False

    def sample(self, truth: dict[str, Any]) -> None:
        force_n = float(truth["force_n"])
        if force_n > self.actuation_n:
            self.above_s += STEP_S
        if force_n > 0.0 and not self._touching:
            self.contacts.append(Contact())
        self._touching = force_n > 0.0
        if self._touching:
            self.contacts[-1].points_base_m.append(np.asarray(truth["fingertip_base_m"]))
            self.contacts[-1].peak_force_n = max(self.contacts[-1].peak_force_n, force_n)


async def run_task(sim: Sim, watch: Watch, timeout_s: float = 90.0) -> None:
    deadline_s = sim.clock.now() + timeout_s
    while sim.app.task is not None:
        assert sim.clock.now() < deadline_s, f"the task did not end: {sim.brief()}"
        await sim.clock.advance(STEP_S)
        watch.sample(sim.truth())


def touched_point_base(sim: Sim, truth: dict[str, Any], pixel: tuple[float, float]) -> np.ndarray:
    """Where the ray through ``pixel`` meets the true wall, from the true camera pose."""
    cam = sim.app.config.camera_model
    pose = np.asarray(truth["camera_pose_base"])
    ray = pose[:3, :3] @ np.array([(pixel[0] - cam.cx) / cam.fx, (pixel[1] - cam.cy) / cam.fy, 1])
    origin = pose[:3, 3]
    wall_point = np.asarray(truth["wall"]["point_base_m"])
    normal = np.asarray(truth["wall"]["normal_base"])
    depth = float(normal @ (wall_point - origin)) / float(normal @ ray)
    return origin + depth * ray


async def test_a_hold_of_4_s_keeps_the_button_pressed_4_s() -> None:
    sim = await start_sim()
    try:
        frame = sim.app.topics.frames.latest()
        assert frame is not None
        button = sim.central_button()
        await sim.app.select_target(
            *button["pixel"], frame.seq, action=parse_action("hold", 4.0, None)
        )
        watch = Watch(sim.app.config.sim.button_actuation_n)
        await run_task(sim, watch)
        last = sim.app.last_task
        assert last is not None and last.outcome == "done", last
        truth = sim.truth()
        presses = truth["presses"]
        assert len(presses) == 1 and presses[0]["button"] == button["id"], presses
        assert abs(watch.above_s - 4.0) <= DURATION_TOLERANCE_S, watch.above_s
        if "duration_s" in presses[0]:  # the simulator's own count, where it keeps one
            assert abs(presses[0]["duration_s"] - 4.0) <= DURATION_TOLERANCE_S, presses
        assert truth["max_force_n"] < sim.app.config.task.max_force_n
    finally:
        await sim.close()


async def test_stop_during_a_hold_stops_the_arm_and_the_hold() -> None:
    sim = await start_sim()
    try:
        frame = sim.app.topics.frames.latest()
        assert frame is not None
        button = sim.central_button()
        await sim.app.select_target(
            *button["pixel"], frame.seq, action=parse_action("hold", 8.0, None)
        )
        actuation_n = sim.app.config.sim.button_actuation_n
        await sim.until(lambda: sim.truth()["force_n"] > actuation_n, 60, "the hold's press")
        await sim.clock.advance(1.0)
        t_stop = sim.clock.now()
        sim.app.stop_motion()
        await sim.until(lambda: sim.app.task is None, 2, "the task's end after STOP")
        last = sim.app.last_task
        assert last is not None and last.outcome == "stopped", last
        # The finger left pressing is backed off the button, then nothing moves.
        await sim.until(lambda: sim.truth()["force_n"] == 0.0, 3, "the back-off after STOP")
        assert sim.clock.now() - t_stop < 3.0
        assert await sim.still_after(sim.clock.now() + 0.5)
        assert sim.app.state == "stopped"
    finally:
        await sim.close()


async def test_a_knock_of_3_taps_the_touched_point_of_a_bare_wall_three_times() -> None:
    sim = await start_sim()
    try:
        frame = sim.app.topics.frames.latest()
        assert frame is not None
        aim = touched_point_base(sim, sim.truth(), WALL_PX)
        await sim.app.select_target(*WALL_PX, frame.seq, 50.0, parse_action("knock", None, 3))
        watch = Watch(sim.app.config.sim.button_actuation_n)
        await run_task(sim, watch)
        last = sim.app.last_task
        assert last is not None and last.outcome == "done" and last.knocked == 3, last
        truth = sim.truth()
        max_force_n = sim.app.config.task.max_force_n
        assert len(watch.contacts) == 3, [c.peak_force_n for c in watch.contacts]
        for contact in watch.contacts:
            first = contact.points_base_m[0]
            assert float(np.linalg.norm(first - aim)) < KNOCK_RADIUS_M, (first, aim)
            assert 0.0 < contact.peak_force_n < max_force_n
        if "contacts" in truth:  # the simulator's own log, where it keeps one
            logged = truth["contacts"]
            assert len(logged) == 3, logged
            for contact in logged:
                error_m = float(np.linalg.norm(np.asarray(contact["point_base_m"]) - aim))
                assert error_m < KNOCK_RADIUS_M and contact["peak_force_n"] < max_force_n
        assert truth["presses"] == [] and truth["collisions"] == []
        assert truth["max_force_n"] < max_force_n
    finally:
        await sim.close()
