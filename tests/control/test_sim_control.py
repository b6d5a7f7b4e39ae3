"""Closed-loop control against the simulator (model errors, servo lag, backlash, quantisation).

Targets are ground truth, fed in place of vision. "Perfect" is taken as the target where the
nominal camera would see it given the *true* finger pose: that removes the hand-eye (camera
mount) calibration error, which no control law can see, and keeps everything the control layer
must cope with (link and joint-offset errors, lag, backlash, encoder steps). A separate test
feeds the target through the true camera and shows the extra finger error is exactly the
camera-to-finger calibration error.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from wheelarm_sim.drivers import SimArm
from wheelarm_sim.world import SimWorld

from wheelarm.clock import LockstepClock
from wheelarm.config import Config, ControlConfig, load_config
from wheelarm.control.loop import ControlLoop, ControlStatus
from wheelarm.control.pbvs import TargetCam
from wheelarm.drivers import DriverContext, NoOptions
from wheelarm.geometry import invert
from wheelarm.kinematics import ArmModel

CONFIG = Path(__file__).resolve().parents[2] / "config.yaml"
START_WINDOW_S = 0.5  # "at start": this long from the first PBVS command (s)
# The true finger trails the commanded ramp (servo lag, backlash take-up), then catches up, so
# one cycle of the true speed can change a little more than the commanded step (seen: 1.02x).
START_TOLERANCE = 1.5


@dataclass
class Sample:
    """Ground truth at one control cycle."""

    t_s: float
    finger_m: np.ndarray
    camera: np.ndarray
    joints: np.ndarray
    status: ControlStatus


@dataclass
class SimRig:
    clock: LockstepClock
    config: Config
    world: SimWorld
    arm: SimArm
    loop: ControlLoop
    samples: list[Sample] = field(default_factory=list)


@asynccontextmanager
async def sim_loop(seed: int, q0: np.ndarray, *overrides: str) -> AsyncIterator[SimRig]:
    clock = LockstepClock()
    config = load_config(CONFIG, ["sim.clock=lockstep", f"sim.seed={seed}", *overrides])
    context = DriverContext(clock, config, shared={})
    arm = SimArm(NoOptions(), context)
    await arm.start()
    world = SimWorld.shared(context)
    world.set_joints(q0)
    loop = ControlLoop(arm, clock, config)
    rig = SimRig(clock, config, world, arm, loop)

    async def record() -> None:
        version = loop.status.version
        while True:
            version, status = await loop.status.next(version)
            rig.samples.append(
                Sample(
                    clock.now(),
                    world.true_fingertip(),
                    world.true_camera_pose(),
                    world.true_joints(),
                    status,
                )
            )

    tasks = [asyncio.create_task(loop.run()), asyncio.create_task(record())]
    try:
        await clock.advance(0.0)
        yield rig
    finally:
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        await arm.stop()


def virtual_camera(world: SimWorld, nominal: ArmModel) -> np.ndarray:
    """Base → camera pose as the nominal mounts place it on the *true* finger."""
    finger = world.true_model.forward(world.true_joints(), "finger")
    return finger @ invert(nominal.mounts["finger"]) @ nominal.mounts["camera"]


class TruthFeed:
    """Publishes the chosen button as ``target_cam`` every cycle, from ground truth."""

    def __init__(
        self, rig: SimRig, button: np.ndarray, normal: np.ndarray, true_camera: bool
    ) -> None:
        self.rig, self.button, self.normal = rig, button, normal
        self.nominal = ArmModel.from_config(rig.config.robot)
        self.true_camera = true_camera
        self._task = asyncio.create_task(self._run())

    async def _run(self) -> None:
        loop = self.rig.loop
        version = loop.joints.version
        while True:
            version, state = await loop.joints.next(version)
            world = self.rig.world
            cam = (
                world.true_camera_pose()
                if self.true_camera
                else virtual_camera(world, self.nominal)
            )
            to_cam = invert(cam)
            loop.targets.publish(
                TargetCam(
                    to_cam[:3, :3] @ self.button + to_cam[:3, 3],
                    to_cam[:3, :3] @ self.normal,
                    state.stamp_s,
                )
            )

    def close(self) -> None:
        self._task.cancel()


def reachable_buttons(
    world: SimWorld, config: Config, workspace: Any
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Buttons whose standoff pose the nominal arm reaches comfortably, with their goal."""
    normal = world.scene.normal_base
    out = []
    for center in world.button_centers_base():
        goal = center + config.task.standoff_m * normal
        q = workspace.solve(goal, -normal, np.array(config.sim.start_joints_rad))
        if q is None or not workspace.model.within_limits(q, config.robot.joint_margin_rad + 0.05):
            continue
        if workspace.condition(q) > 0.6 * config.control.singularity_slowdown:
            continue
        out.append((center, goal))
    return out


async def approach(
    rig: SimRig, button: np.ndarray, true_camera: bool = False, limit_s: float = 10.0
) -> float:
    """Run PBVS until converged and settled; returns the time it took (s)."""
    feed = TruthFeed(rig, button, rig.world.scene.normal_base, true_camera)
    rig.loop.approach()
    started = rig.clock.now()
    try:
        while rig.clock.now() - started < limit_s:
            await rig.clock.advance(0.1)
            recent = rig.samples[-10:]
            if all(s.status.converged for s in recent) and len(recent) == 10:
                await rig.clock.advance(0.3)  # let the servo lag settle before measuring
                return rig.clock.now() - started
        raise AssertionError(f"PBVS did not converge within {limit_s} s")
    finally:
        feed.close()


def start_steps(rig: SimRig) -> tuple[np.ndarray, float]:
    """Per-cycle change of the true finger velocity from the first real PBVS cycle on (m/s),
    and the largest change the continuous start allows (m/s per cycle).

    The first real cycle is the first one that servoed on a target (a cycle in PBVS mode before
    any target is a stale-command halt). The first step is measured against the cycle before,
    so a jump from rest on the first command counts. The bound: the law asks for
    kp·‖e₀‖ (e₀ the error at the first cycle) and the continuous start releases the fraction
    1 − exp(−r·dt) of the mismatch per cycle. r is the documented default start_blend_rate, not
    the configured one, so that configuring the start away (a huge rate) fails the check.
    """
    period = 1.0 / rig.config.control.rate_hz
    first = next(
        i
        for i, s in enumerate(rig.samples)
        if s.status.mode == "pbvs" and s.status.distance_m is not None
    )
    assert first >= 2, "the run must start at rest, before the PBVS command"
    fingers = np.array([s.finger_m for s in rig.samples[first - 2 :]])
    velocity = np.diff(fingers, axis=0) / period
    steps = np.linalg.norm(np.diff(velocity, axis=0), axis=1)
    e0 = rig.samples[first].status.distance_m
    assert e0 is not None
    rate = ControlConfig.model_fields["start_blend_rate"].default
    bound = START_TOLERANCE * rig.config.control.kp * e0 * (1.0 - math.exp(-rate * period))
    return steps[: round(START_WINDOW_S / period)], bound


@pytest.mark.slow
async def test_pbvs_in_the_simulator_reaches_random_buttons(
    workspace: Any, record_property: Any
) -> None:
    """PBVS from random start poses to random reachable buttons, targets from ground truth.

    "Perfect" targets are where the *nominal* camera on the *true* finger would see the button
    (see the module docstring): the control layer cannot see the hand-eye (camera mount) error,
    so the 2 mm is the control accuracy alone; the vision and the finger calibration carry the
    rest (the bench task measures the whole chain). With the default joint acceleration limits
    the acceleration limit, not the continuous start, is what bounds the first cycles; the next
    test shows the continuous start on its own.
    """
    rng = np.random.default_rng(11)
    worst = {
        "error_m": 0.0,
        "axis_deg": 0.0,
        "tip_speed_mps": 0.0,
        "start_dv_mps_per_cycle": 0.0,
        "start_dv_over_bound": 0.0,
        "time_s": 0.0,
        "min_margin_room_rad": np.inf,
    }
    runs = 0
    for seed in (1, 2, 3):
        probe = load_config(CONFIG, ["sim.clock=lockstep", f"sim.seed={seed}"])
        for _ in range(2):
            q0 = workspace.start_pose(rng)
            async with sim_loop(seed, q0) as rig:
                buttons = reachable_buttons(rig.world, probe, workspace)
                assert buttons, f"seed {seed}: no reachable button"
                center, goal = buttons[rng.integers(len(buttons))]
                elapsed = await approach(rig, center)
                normal = rig.world.scene.normal_base
                finger_pose = rig.world.true_model.forward(rig.world.true_joints(), "finger")
                error = float(np.linalg.norm(finger_pose[:3, 3] - goal))
                axis = float(np.degrees(np.arccos(np.clip(finger_pose[:3, 2] @ -normal, -1, 1))))
                period = 1.0 / rig.config.control.rate_hz
                fingers = np.array([s.finger_m for s in rig.samples])
                velocity = np.diff(fingers, axis=0) / period
                speeds = np.linalg.norm(velocity, axis=1)
                margin = rig.config.robot.joint_margin_rad
                model = rig.loop.model
                joints = np.array([s.joints for s in rig.samples])
                room = np.minimum(joints - (model.q_min + margin), (model.q_max - margin) - joints)
                worst["error_m"] = max(worst["error_m"], error)
                worst["axis_deg"] = max(worst["axis_deg"], axis)
                worst["tip_speed_mps"] = max(worst["tip_speed_mps"], float(speeds.max()))
                steps, bound = start_steps(rig)
                worst["start_dv_mps_per_cycle"] = max(
                    worst["start_dv_mps_per_cycle"], float(steps.max())
                )
                worst["start_dv_over_bound"] = max(
                    worst["start_dv_over_bound"], float(steps.max()) / bound
                )
                worst["time_s"] = max(worst["time_s"], elapsed)
                worst["min_margin_room_rad"] = min(worst["min_margin_room_rad"], float(room.min()))
                runs += 1
    print(f"\nPBVS in the simulator, worst case over {runs} runs: {worst}")
    record_property("pbvs_sim_worst", worst)
    assert worst["error_m"] < 0.002
    assert worst["tip_speed_mps"] <= probe.robot.max_tip_speed_mps
    assert worst["start_dv_over_bound"] <= 1.0  # no velocity jump when servoing begins
    assert worst["min_margin_room_rad"] > -0.003  # within backlash + one encoder step


async def test_continuous_start_ramps_the_finger_speed_up_without_a_jump(workspace: Any) -> None:
    """With the joint acceleration limits lifted, only the continuous start stands between a
    finger at rest and the full speed the law asks for (0.225 m/s within a cycle or two); the
    true finger's per-cycle speed change must stay within what the start allows."""
    rng = np.random.default_rng(5)
    n_joints = len(load_config(CONFIG).robot.joints)
    unlimited = [f"robot.joints.{i}.max_accel=1000" for i in range(n_joints)]
    ratios = []
    for seed in (1, 2, 3):
        probe = load_config(CONFIG, ["sim.clock=lockstep", f"sim.seed={seed}"])
        async with sim_loop(seed, workspace.start_pose(rng), *unlimited) as rig:
            buttons = reachable_buttons(rig.world, probe, workspace)
            center, _ = buttons[rng.integers(len(buttons))]
            feed = TruthFeed(rig, center, rig.world.scene.normal_base, true_camera=False)
            rig.loop.approach()
            try:
                await rig.clock.advance(START_WINDOW_S + 0.2)
            finally:
                feed.close()
            steps, bound = start_steps(rig)
            assert len(steps) == round(START_WINDOW_S * rig.config.control.rate_hz)
            assert steps.max() > 0.2 * bound  # it did start moving
            ratios.append(float(steps.max()) / bound)
    print(f"\ncontinuous start: largest speed step / allowed, per run: {np.round(ratios, 2)}")
    assert max(ratios) <= 1.0


async def test_pbvs_through_the_true_camera_leaves_only_the_hand_eye_error(workspace: Any) -> None:
    seed = 2
    probe = load_config(CONFIG, ["sim.clock=lockstep", f"sim.seed={seed}"])
    async with sim_loop(seed, np.array(probe.sim.start_joints_rad)) as rig:
        center, goal = reachable_buttons(rig.world, probe, workspace)[0]
        await approach(rig, center, true_camera=True)
        world, nominal = rig.world, rig.loop.model
        error = world.true_fingertip() - goal
        # The camera-to-finger offset as built, against the one the nominal mounts give.
        true_offset = (
            invert(world.true_model.mounts["camera"]) @ world.true_model.mounts["finger"]
        )[:3, 3]
        nominal_offset = (invert(nominal.mounts["camera"]) @ nominal.mounts["finger"])[:3, 3]
        hand_eye = world.true_camera_pose()[:3, :3] @ (true_offset - nominal_offset)
        error_mm, hand_eye_mm = np.linalg.norm(error) * 1e3, np.linalg.norm(hand_eye) * 1e3
        print(
            f"\nfinger error via the true camera {error_mm:.2f} mm, hand-eye {hand_eye_mm:.2f} mm"
        )
        assert np.linalg.norm(hand_eye) > 0.001  # the seed really has a calibration error
        assert np.linalg.norm(error - hand_eye) < 0.001


async def test_jog_in_the_simulator_moves_the_true_camera_and_stops_by_itself() -> None:
    probe = load_config(CONFIG, ["sim.clock=lockstep"])
    period = 1.0 / probe.control.rate_hz
    async with sim_loop(1, np.array(probe.sim.start_joints_rad)) as rig:
        for direction in (np.array([0.0, 0.0, 1.0]), np.array([0.7, -0.5, 0.2])):
            start = rig.world.true_camera_pose()
            for _ in range(8):  # held for 0.8 s, one command every 0.1 s
                rig.loop.jog(direction, [0.0, 0.0, 0.0])
                await rig.clock.advance(0.1)
            last_command = rig.clock.now() - 0.1
            moved = start[:3, :3].T @ (rig.world.true_camera_pose()[:3, 3] - start[:3, 3])
            cos = moved @ direction / (np.linalg.norm(moved) * np.linalg.norm(direction))
            assert cos > 0.99, f"camera moved along {moved}, asked {direction}"
            deadline = last_command + probe.control.jog_timeout_s + period
            await rig.clock.advance(1.0)
            after = [s for s in rig.samples if s.t_s >= deadline - 1e-9]
            still = after[0].camera[:3, 3]
            drift = max(np.linalg.norm(s.camera[:3, 3] - still) for s in after)
            assert drift < 1e-4, f"the camera still moved {drift * 1e3:.2f} mm after the deadman"
            assert rig.samples[-1].status.motion == "stale_command"


async def test_pbvs_then_guarded_press_hits_the_button(workspace: Any) -> None:
    seed = 3
    probe = load_config(CONFIG, ["sim.clock=lockstep", f"sim.seed={seed}"])
    task = probe.task
    async with sim_loop(seed, np.array(probe.sim.start_joints_rad)) as rig:
        buttons = reachable_buttons(rig.world, probe, workspace)
        center, _ = buttons[len(buttons) // 2]
        await approach(rig, center)
        world = rig.world
        rig.loop.guarded_move(
            speed_mps=task.press_speed_mps,
            distance_m=task.standoff_m + task.contact_search_m,
            guard=lambda: world.fsr_reading().force_n >= task.press_force_n,
        )
        for _ in range(100):
            await rig.clock.advance(0.1)
            if rig.samples[-1].status.guard_triggered:
                break
        status = rig.samples[-1].status
        assert status.guard_triggered and not status.move_done
        await rig.clock.advance(0.3)
        truth = world.truth()
        presses = [p for p in truth["presses"] if p["registered"]]
        target_id = int(np.argmin(np.linalg.norm(world.button_centers_base() - center, axis=1)))
        assert [p["button"] for p in presses] == [world.scene.buttons[target_id].id]
        offset_mm, peak_n = presses[0]["offset_m"] * 1e3, truth["max_force_n"]
        print(f"\npress offset {offset_mm:.2f} mm, peak force {peak_n:.2f} N")
        assert presses[0]["offset_m"] < 0.002
        assert truth["max_force_n"] < task.max_force_n
        assert not truth["collisions"]
        # Retract along the same line.
        rig.loop.guarded_move(direction_cam=[0.0, 0.0, -1.0], speed_mps=0.02, distance_m=0.03)
        await rig.clock.advance(2.5)
        assert rig.samples[-1].status.move_done
        assert world.true_force_n() == 0.0
