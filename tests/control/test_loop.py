"""The fixed-rate control stage and servo writer on a lockstep clock with an ideal arm."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from wheelarm.bench.control import IdealArm
from wheelarm.clock import LockstepClock
from wheelarm.config import Config
from wheelarm.control.jog import JogCommandError
from wheelarm.control.loop import ControlLoop, ControlStatus, MotionRefusedError
from wheelarm.control.pbvs import TargetCam
from wheelarm.drivers import ContactReading, Frame, JointState
from wheelarm.errors import HardwareFaultError
from wheelarm.geometry import invert
from wheelarm.give_way import DECAY, GiveWay
from wheelarm.kinematics import ArmModel
from wheelarm.topics import Topic

HOME = np.array([0.0, 1.755, -2.41, 0.655, 0.0])


@dataclass
class Rig:
    clock: LockstepClock
    arm: IdealArm
    loop: ControlLoop
    statuses: list[ControlStatus]


@asynccontextmanager
async def running(
    config: Config,
    model: ArmModel,
    arm_cls: type[IdealArm] = IdealArm,
    give_way: GiveWay | None = None,
) -> AsyncIterator[Rig]:
    clock = LockstepClock()
    arm = arm_cls(clock, config, HOME)
    loop = ControlLoop(arm, clock, config, model=model, give_way=give_way)
    statuses: list[ControlStatus] = []

    async def record() -> None:
        version = loop.status.version
        while True:
            version, status = await loop.status.next(version)
            statuses.append(status)

    tasks = [asyncio.create_task(loop.run()), asyncio.create_task(record())]
    try:
        await clock.advance(0.0)
        yield Rig(clock, arm, loop, statuses)
    finally:
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)


async def test_writer_runs_on_a_fixed_schedule(config: Config, model: ArmModel) -> None:
    async with running(config, model) as rig:
        await rig.clock.advance(1.0)
        stamps = np.array([t for t, _ in rig.arm.commands])
        period = 1.0 / config.control.rate_hz
        np.testing.assert_allclose(stamps, np.arange(len(stamps)) * period, atol=1e-12)
        assert len(stamps) == 51
        status = rig.statuses[-1]
        assert status.mode == "hold" and status.motion == "ok"
        assert status.rate_hz == pytest.approx(config.control.rate_hz)
        assert status.jitter_p99_s == pytest.approx(0.0, abs=1e-12)
        assert status.overruns == 0
        assert len(rig.statuses) == len(stamps)


async def test_jog_moves_the_camera_as_commanded_and_the_deadman_stops_it(
    config: Config, model: ArmModel
) -> None:
    period = 1.0 / config.control.rate_hz
    async with running(config, model) as rig:
        start = model.forward(rig.arm.q, "camera")
        direction = np.array([0.6, -0.3, 0.7])
        for _ in range(10):  # a joystick held for 1 s, sending every 0.1 s
            rig.loop.jog(direction, [0.0, 0.0, 0.0])
            await rig.clock.advance(0.1)
        last_command_s = rig.clock.now() - 0.1
        moved = model.forward(rig.arm.q, "camera")[:3, 3] - start[:3, 3]
        moved_cam = start[:3, :3].T @ moved
        cos = moved_cam @ direction / (np.linalg.norm(moved_cam) * np.linalg.norm(direction))
        assert cos > 0.999
        speeds = [s.tip_speed_mps for s in rig.statuses if s.mode == "jog"]
        assert max(speeds) <= config.control.jog_linear_speed_mps * np.linalg.norm(direction) + 1e-3
        await rig.clock.advance(1.0)  # no more commands
        moving = [t for t, qdot in rig.arm.commands if np.any(qdot != 0.0)]
        assert moving[-1] <= last_command_s + config.control.jog_timeout_s + period + 1e-9
        assert rig.statuses[-1].motion == "stale_command"
        assert np.all(rig.arm.qdot == 0.0)


async def test_jog_validation(config: Config, model: ArmModel) -> None:
    async with running(config, model) as rig:
        for linear, angular, match in [
            ([0.0, 0.0], [0.0, 0.0, 0.0], "3 components"),
            ([0.0, float("nan"), 0.0], [0.0, 0.0, 0.0], "finite"),
            ([0.0, 0.0, 1.5], [0.0, 0.0, 0.0], "within -1..1"),
            ([0.0, 0.0, 0.0], "abc", "list of 3 numbers"),
            ([0.0, True, 0.0], [0.0, 0.0, 0.0], "must be a number"),
        ]:
            with pytest.raises(JogCommandError, match=match):
                rig.loop.jog(linear, angular)
        assert rig.loop.mode == "hold"


async def test_stop_halts_at_once_from_a_jog(config: Config, model: ArmModel) -> None:
    async with running(config, model) as rig:
        rig.loop.jog([0.0, 0.0, 1.0], [0.0, 0.0, 0.0])
        await rig.clock.advance(0.2)
        assert np.any(rig.arm.qdot != 0.0)
        rig.loop.stop()
        assert rig.arm.emergency_stops >= 1 and np.all(rig.arm.qdot == 0.0)
        assert rig.loop.mode == "stopped"
        await rig.clock.advance(0.2)
        assert all(not qdot.any() for t, qdot in rig.arm.commands if t > 0.2)
        assert rig.statuses[-1].mode == "stopped"
        rig.loop.jog([0.0, 0.0, 1.0], [0.0, 0.0, 0.0])  # the next command leaves "stopped"
        await rig.clock.advance(0.1)
        assert rig.loop.mode == "jog" and np.any(rig.arm.qdot != 0.0)


def camera_target(
    model: ArmModel, q: np.ndarray, button: np.ndarray, normal: np.ndarray, stamp: float
) -> TargetCam:
    cam = invert(model.forward(q, "camera"))
    return TargetCam((cam[:3, :3] @ button + cam[:3, 3]), cam[:3, :3] @ normal, stamp)


class VisionStandIn:
    """Perfect target measurements from the ideal arm's pose, ``delay`` cycles late."""

    def __init__(
        self,
        rig: Rig,
        model: ArmModel,
        button: np.ndarray,
        normal: np.ndarray,
        delay: int = 0,
        every: int = 1,
    ) -> None:
        self.rig, self.model, self.button, self.normal = rig, model, button, normal
        self.delay = delay
        self.every = every  # one measurement per this many cycles (a slow vision)
        self.feeding = True
        self.seen: list[tuple[np.ndarray, float]] = []
        self._task = asyncio.create_task(self._run())

    async def _run(self) -> None:
        version = self.rig.loop.joints.version
        while True:
            version, state = await self.rig.loop.joints.next(version)
            self.seen.append((state.positions_rad.copy(), state.stamp_s))
            due = len(self.seen) % self.every == 0
            if self.feeding and due and len(self.seen) > self.delay:
                q, stamp = self.seen[-1 - self.delay]
                self.rig.loop.targets.publish(
                    camera_target(self.model, q, self.button, self.normal, stamp)
                )

    def close(self) -> None:
        self._task.cancel()


async def test_pbvs_converges_and_a_stale_target_halts(
    config: Config, model: ArmModel, workspace: Any
) -> None:
    goal = workspace.press_goal(np.random.default_rng(5))
    async with running(config, model) as rig:
        vision = VisionStandIn(rig, model, goal.button_base_m, goal.normal_base)
        rig.loop.approach()
        await rig.clock.advance(1.0)
        vision.feeding = False  # vision stops: the arm must halt once the target is too old
        await rig.clock.advance(config.control.target_timeout_s + 0.2)
        stale = [s for s in rig.statuses if s.motion == "waiting_for_vision"]
        assert stale, "a stale target must halt the approach"
        period = 1.0 / config.control.rate_hz
        assert stale[0].stamp_s <= 1.0 + config.control.target_timeout_s + period + 1e-9
        assert np.all(rig.arm.qdot == 0.0)
        vision.feeding = True
        await rig.clock.advance(8.0)
        vision.close()
        finger = model.forward(rig.arm.q, "finger")[:3, 3]
        assert np.linalg.norm(finger - goal.goal_base_m) < 1e-3
        assert rig.statuses[-1].converged and rig.statuses[-1].mode == "pbvs"


async def test_a_frozen_camera_halts_pbvs_sooner_than_an_old_target_would(
    config: Config, model: ArmModel, workspace: Any
) -> None:
    """Targets may be up to target_timeout_s old (a busy vision), but when the loop sees the
    frames a camera that stopped sending halts the approach within the twist timeout."""
    goal = workspace.press_goal(np.random.default_rng(5))
    async with running(config, model) as rig:
        frames: Topic[Frame] = Topic("frames")
        rig.loop.frames = frames
        vision = VisionStandIn(rig, model, goal.button_base_m, goal.normal_base, delay=5)
        image = np.zeros((1, 1, 3), np.uint8)

        async def camera() -> None:
            seq = 0
            while True:
                frames.publish(Frame(seq, rig.clock.now(), image))
                seq += 1
                await rig.clock.sleep(1.0 / 30.0)

        grab = asyncio.create_task(camera())
        rig.loop.approach()
        await rig.clock.advance(1.0)
        assert rig.statuses[-1].mode == "pbvs" and rig.statuses[-1].motion == "ok"
        grab.cancel()  # the camera freezes; the last targets are still young enough
        vision.feeding = False
        t_freeze = rig.clock.now()
        await rig.clock.advance(config.control.target_timeout_s)
        vision.close()
        stale = [st for st in rig.statuses if st.motion == "waiting_for_vision"]
        assert stale, "a frozen camera must halt the approach"
        period = 1.0 / config.control.rate_hz
        assert stale[0].stamp_s <= t_freeze + config.control.command_timeout_s + period + 1e-9
        assert stale[0].stamp_s < t_freeze + config.control.target_timeout_s - period


# Seen ``delay`` cycles before it is published, one more before the stage uses it: 80 ms old,
# and 220 ms — older than a twist may be (command_timeout_s), as a busy vision delivers them.
@pytest.mark.parametrize("delay", [3, 10], ids=["80ms", "220ms"])
async def test_pbvs_with_late_targets_is_retimed_and_converges(
    config: Config, model: ArmModel, workspace: Any, delay: int
) -> None:
    goal = workspace.press_goal(np.random.default_rng(7))
    async with running(config, model) as rig:
        vision = VisionStandIn(rig, model, goal.button_base_m, goal.normal_base, delay=delay)
        rig.loop.approach()
        await rig.clock.advance(8.0)
        vision.close()
        finger = model.forward(rig.arm.q, "finger")[:3, 3]
        assert np.linalg.norm(finger - goal.goal_base_m) < 1e-3
        assert rig.statuses[-1].converged
        waits = [s for s in rig.statuses if s.motion == "waiting_for_vision" and s.stamp_s > 0.4]
        assert not waits
        # The old measurements were re-expressed in the camera frame of the cycle using them:
        # the error the law saw is the true one at that cycle, not the one measured.
        joints_at = {round(stamp, 6): q for q, stamp in vision.seen}
        checked = 0
        for status in rig.statuses:
            if status.distance_m is None or status.tip_speed_mps < 0.01:
                continue
            q = joints_at[round(status.stamp_s, 6)]
            true = np.linalg.norm(goal.goal_base_m - model.forward(q, "finger")[:3, 3])
            assert status.distance_m == pytest.approx(true, abs=1e-6)
            checked += 1
        assert checked > 50


async def test_slow_vision_slows_the_approach_instead_of_halting_it(
    config: Config, model: ArmModel, workspace: Any
) -> None:
    """A Pi-class vision: 2 targets a second, each 0.4 s old when it arrives. The approach goes
    on, never faster than blind_travel_m per measured delay, and still converges."""
    goal = workspace.press_goal(np.random.default_rng(7))
    async with running(config, model) as rig:
        vision = VisionStandIn(rig, model, goal.button_base_m, goal.normal_base, delay=20, every=25)
        rig.loop.approach()
        await rig.clock.advance(30.0)
        vision.close()
        moving = [s for s in rig.statuses if s.stamp_s > 2.0 and s.mode == "pbvs"]
        assert not [s for s in moving if s.motion == "waiting_for_vision"], "it halted"
        assert any(s.motion == "slow_vision" for s in moving)
        delays = [s.vision_delay_s for s in moving if s.vision_delay_s is not None]
        assert min(delays) == pytest.approx(0.4 + 0.5, abs=0.05)
        cap = config.control.blind_travel_m / min(delays)
        assert max(s.tip_speed_mps for s in moving) <= cap * 1.05
        finger = model.forward(rig.arm.q, "finger")[:3, 3]
        assert np.linalg.norm(finger - goal.goal_base_m) < 1e-3


async def test_guarded_move_runs_a_straight_line_and_the_guard_stops_it(
    config: Config, model: ArmModel
) -> None:
    async with running(config, model) as rig:
        start = model.forward(rig.arm.q, "finger")
        touched = False
        rig.loop.guarded_move(speed_mps=0.02, distance_m=0.1, guard=lambda: touched)
        await rig.clock.advance(1.5)
        finger = model.forward(rig.arm.q, "finger")[:3, 3]
        moved = finger - start[:3, 3]
        axis = start[:3, 2]  # the default direction: the finger's pressing axis
        along = moved @ axis
        assert along == pytest.approx(0.02 * 1.5, abs=0.002)  # constant speed after the ramp
        assert np.linalg.norm(moved - along * axis) < 1e-4  # on the line
        speeds = [s.tip_speed_mps for s in rig.statuses if s.mode == "guarded"]
        assert max(speeds) == pytest.approx(0.02, rel=1e-3)
        touched = True
        await rig.clock.advance(0.04)
        status = rig.statuses[-1]
        assert status.guard_triggered and not status.move_done
        await rig.clock.advance(0.2)
        assert np.all(rig.arm.qdot == 0.0)
        stopped_at = model.forward(rig.arm.q, "finger")[:3, 3] @ axis
        await rig.clock.advance(0.5)
        assert model.forward(rig.arm.q, "finger")[:3, 3] @ axis == pytest.approx(stopped_at)


async def test_guarded_move_stops_after_its_distance(config: Config, model: ArmModel) -> None:
    async with running(config, model) as rig:
        start = model.forward(rig.arm.q, "finger")[:3, 3]
        rig.loop.guarded_move(direction_cam=[0.0, 0.0, -1.0], speed_mps=0.05, distance_m=0.03)
        await rig.clock.advance(2.0)
        assert rig.statuses[-1].move_done
        moved = model.forward(rig.arm.q, "finger")[:3, 3] - start
        assert np.linalg.norm(moved) == pytest.approx(0.03, abs=2e-4)
        # Backwards along the camera axis, i.e. along -x of the base at home.
        assert moved[0] < -0.029


@pytest.mark.parametrize(("touch_after_s", "after_touch_m"), [(0.9, 0.01), (0.3, 0.004)])
async def test_a_touch_sets_the_end_of_the_guarded_move(
    config: Config, model: ArmModel, touch_after_s: float, after_touch_m: float
) -> None:
    """A surface found late still gets the press travel; one found early ends the move early."""
    async with running(config, model) as rig:
        start = model.forward(rig.arm.q, "finger")
        axis = start[:3, 2]
        touched = False
        rig.loop.guarded_move(
            speed_mps=0.02, distance_m=0.02, touched=lambda: touched, after_touch_m=after_touch_m
        )
        await rig.clock.advance(touch_after_s)
        touched = True
        await rig.clock.advance(0.04)
        touched_at = rig.statuses[-1].touched_at_m
        assert touched_at is not None
        assert touched_at == pytest.approx(0.02 * touch_after_s, abs=0.002)
        await rig.clock.advance(2.0)
        assert rig.statuses[-1].move_done
        along = (model.forward(rig.arm.q, "finger")[:3, 3] - start[:3, 3]) @ axis
        assert along == pytest.approx(touched_at + after_touch_m, abs=3e-4)


async def test_a_shortened_search_ends_nearer_and_a_touch_there_still_extends_it(
    config: Config, model: ArmModel
) -> None:
    """The sonar's second opinion only brings the search's end nearer; a touch found at the
    new end (sensed late) still gets the press travel, so it is a press, not an abort."""
    async with running(config, model) as rig:
        start = model.forward(rig.arm.q, "finger")
        axis = start[:3, 2]
        touched = False
        rig.loop.guarded_move(
            speed_mps=0.02, distance_m=0.03, touched=lambda: touched, after_touch_m=0.004
        )
        await rig.clock.advance(0.2)
        rig.loop.end_search_at(0.05)  # never further than the move was asked to go
        rig.loop.end_search_at(0.005)
        rig.loop.end_search_at(0.01)  # the sonar's surface firms up along the stroke
        await rig.clock.advance(1.5)
        assert rig.statuses[-1].move_done and rig.statuses[-1].touched_at_m is None
        along = (model.forward(rig.arm.q, "finger")[:3, 3] - start[:3, 3]) @ axis
        assert along == pytest.approx(0.01, abs=3e-4)
        rig.loop.end_search_at(0.02)
        await rig.clock.advance(0.5)
        assert (model.forward(rig.arm.q, "finger")[:3, 3] - start[:3, 3]) @ axis == pytest.approx(
            along, abs=1e-4
        ), "a search that ended stays ended"
        touched = True
        await rig.clock.advance(1.0)
        assert rig.statuses[-1].touched_at_m == pytest.approx(0.01, abs=3e-4)
        rig.loop.end_search_at(0.0)  # after the touch the push is the press's
        await rig.clock.advance(1.0)
        along = (model.forward(rig.arm.q, "finger")[:3, 3] - start[:3, 3]) @ axis
        assert along == pytest.approx(0.014, abs=3e-4)


def sideways_m(offset: np.ndarray, axis: np.ndarray) -> float:
    """How far ``offset`` reaches off the line along ``axis``."""
    return float(np.linalg.norm(offset - (offset @ axis) * axis))


async def test_a_press_that_follows_the_target_ends_on_it_and_stops_following_at_the_touch(
    config: Config, model: ArmModel
) -> None:
    async with running(config, model) as rig:
        start = model.forward(rig.arm.q, "finger")
        axis, side = start[:3, 2], start[:3, 0]
        # The button 4 cm ahead of the finger and 3 mm to the side of its axis.
        button = start[:3, 3] + 0.04 * axis + 0.003 * side
        vision = VisionStandIn(rig, model, button, -axis)
        touched = False
        rig.loop.guarded_move(
            speed_mps=0.02,
            distance_m=0.05,
            touched=lambda: touched,
            after_touch_m=0.002,
            follow_target=True,
        )
        await rig.clock.advance(1.9)
        finger = model.forward(rig.arm.q, "finger")[:3, 3]
        assert sideways_m(finger - button, axis) < 3e-4
        # After the first touch the finger never slides sideways on the button.
        touched = True
        await rig.clock.advance(0.04)
        vision.button = button + 0.004 * start[:3, 1]
        at_touch = model.forward(rig.arm.q, "finger")[:3, 3]
        await rig.clock.advance(1.0)
        assert sideways_m(model.forward(rig.arm.q, "finger")[:3, 3] - at_touch, axis) < 1e-4
        vision.close()


async def test_a_followed_target_far_off_the_line_moves_it_only_a_bounded_amount(
    config: Config, model: ArmModel
) -> None:
    async with running(config, model) as rig:
        start = model.forward(rig.arm.q, "finger")
        axis, side = start[:3, 2], start[:3, 0]
        vision = VisionStandIn(rig, model, start[:3, 3] + 0.04 * axis + 0.03 * side, -axis)
        rig.loop.guarded_move(speed_mps=0.02, distance_m=0.03, follow_target=True)
        await rig.clock.advance(2.0)
        moved = model.forward(rig.arm.q, "finger")[:3, 3] - start[:3, 3]
        assert 0.004 < sideways_m(moved, axis) < 0.0052
        vision.close()


class FlakyArm(IdealArm):
    """An ideal arm whose bus can be made to fail."""

    broken = False

    async def read_state(self) -> JointState:
        if self.broken:
            raise HardwareFaultError("servo bus timeout")
        return await super().read_state()


class SlowArm(IdealArm):
    """An ideal arm whose reads take most of a period while ``slow`` (a starved host)."""

    slow = False

    async def read_state(self) -> JointState:
        if self.slow:
            await self.clock.sleep(0.035)
        return await super().read_state()


async def test_late_writer_periods_make_the_vision_give_way(
    config: Config, model: ArmModel
) -> None:
    period_s = 1.0 / config.control.rate_hz
    give_way = GiveWay(period_s)
    async with running(config, model, SlowArm, give_way) as rig:
        await rig.clock.advance(0.5)
        assert give_way.late_cycles == 0
        assert give_way.admits(0, rig.clock.now()) and give_way.interval_s == 0.0
        rig.arm.slow = True
        await rig.clock.advance(0.5)
        late = give_way.late_cycles
        # Every period now takes two ticks: each one is late, and the writer counts overruns.
        assert late >= 0.5 / (3 * period_s)
        assert rig.statuses[-1].overruns > 0
        assert give_way.admits(1, rig.clock.now()) and give_way.interval_s > 0.0
        assert not give_way.admits(2, rig.clock.now() + 0.01)
        rig.arm.slow = False
        await rig.clock.advance(0.5)
        assert give_way.late_cycles <= late + 1  # the period the slowness ended in
        give_way.admits(3, rig.clock.now())
        widest_s = give_way.interval_s
        await rig.clock.advance(0.1)
        give_way.admits(4, rig.clock.now())
        assert give_way.interval_s == pytest.approx(widest_s * DECAY)  # on time: closing


class SlowSensor:
    """A finger sensor that takes 8 ms to read: the control stage acts after the joints' read."""

    def __init__(self, clock: LockstepClock) -> None:
        self.clock = clock

    async def read(self) -> ContactReading:
        await self.clock.sleep(0.008)
        return ContactReading(0.0, 0.0, False, self.clock.now())


async def test_the_status_says_when_the_joints_it_acted_on_were_read(
    config: Config, model: ArmModel
) -> None:
    clock = LockstepClock()
    arm = IdealArm(clock, config, HOME)
    loop = ControlLoop(arm, clock, config, model=model, contact=SlowSensor(clock))  # type: ignore[arg-type]
    task = asyncio.create_task(loop.run())
    try:
        await clock.advance(0.2)
        status = loop.status.latest()
        assert status is not None and status.joints_stamp_s is not None
        # The travel of a guarded move is the travel at the read, 8 ms before the status.
        assert status.stamp_s - status.joints_stamp_s == pytest.approx(0.008)
        assert loop.joints.latest().stamp_s == status.joints_stamp_s  # type: ignore[union-attr]
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)


async def test_hardware_error_halts_and_faults_until_resumed(
    config: Config, model: ArmModel
) -> None:
    async with running(config, model, FlakyArm) as rig:
        rig.loop.jog([1.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        await rig.clock.advance(0.1)
        assert np.any(rig.arm.qdot != 0.0)
        stops = rig.arm.emergency_stops
        rig.arm.broken = True
        await rig.clock.advance(0.1)
        assert rig.loop.mode == "fault" and "servo bus timeout" in (rig.loop.fault or "")
        assert rig.arm.emergency_stops == stops + 1 and np.all(rig.arm.qdot == 0.0)
        with pytest.raises(MotionRefusedError, match="resume"):
            rig.loop.jog([1.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        rig.arm.broken = False
        await rig.clock.advance(0.1)
        assert rig.loop.mode == "fault" and np.all(rig.arm.qdot == 0.0)
        assert rig.statuses[-1].fault is not None
        rig.loop.resume()
        rig.loop.jog([1.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        await rig.clock.advance(0.1)
        assert rig.loop.mode == "jog" and np.any(rig.arm.qdot != 0.0)


async def test_unpowered_arm_reports_and_holds(config: Config, model: ArmModel) -> None:
    async with running(config, model) as rig:
        await rig.arm.set_torque(False)
        rig.loop.jog([1.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        await rig.clock.advance(0.1)
        assert rig.statuses[-1].motion == "unpowered"
        assert all(not qdot.any() for _, qdot in rig.arm.commands)


async def test_malformed_target_halts_instead_of_crashing(config: Config, model: ArmModel) -> None:
    async with running(config, model) as rig:
        rig.loop.approach()
        for position, normal in [
            (np.array([0.0, 0.0, 0.4]), np.zeros(3)),
            (np.array([np.nan, 0.0, 0.4]), np.array([0.0, 0.0, -1.0])),
        ]:
            rig.loop.targets.publish(TargetCam(position, normal, rig.clock.now()))
            await rig.clock.advance(0.04)
            assert rig.statuses[-1].motion == "stale_command"
            assert rig.loop.mode == "pbvs" and np.all(rig.arm.qdot == 0.0)


async def test_guarded_move_refuses_bad_requests_and_stops_on_a_failing_guard(
    config: Config, model: ArmModel
) -> None:
    async with running(config, model) as rig:
        with pytest.raises(ValueError, match="zero vector"):
            rig.loop.guarded_move(direction_cam=[0.0, 0.0, 0.0])
        with pytest.raises(ValueError, match="positive speed"):
            rig.loop.guarded_move(speed_mps=0.0)

        def broken() -> bool:
            raise RuntimeError("FSR unplugged")

        rig.loop.guarded_move(speed_mps=0.02, distance_m=0.05, guard=broken)
        await rig.clock.advance(0.2)
        assert rig.statuses[-1].guard_triggered
        assert np.all(rig.arm.qdot == 0.0)
