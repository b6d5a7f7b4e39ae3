"""The PTAM mapper on the simulator: its rendered panel, true lens and arm, sim faults."""

from __future__ import annotations

import asyncio
import math

import cv2
import numpy as np
import pytest
from wheelarm_sim.drivers import SimArm, SimCamera
from wheelarm_sim.world import SimWorld

from wheelarm.clock import LockstepClock
from wheelarm.config import Config, load_config
from wheelarm.drivers import DriverContext, NoOptions
from wheelarm.inline_executor import InlineExecutor
from wheelarm.kinematics import ArmModel
from wheelarm.vision.ptam import Ptam, Quality, TrackResult
from wheelarm.vision.ptam.lie import camera_centre, rotation_angle

# Lockstep simulations with the mapping inline: each is a function of its seed alone.
pytestmark = pytest.mark.lockstep_pool

FPS = 30.0


def sim_config(seed: int, *overrides: str) -> Config:
    return load_config(
        "config.yaml", overrides=[f"sim.seed={seed}", "sim.clock=lockstep", *overrides]
    )


def camera_twist(t_s: float) -> np.ndarray:
    """Camera-frame (v, ω): 3 cm/s to the right to initialise, then sway, approach and turn."""
    if t_s < 1.5:
        return np.array([0.03, 0.0, 0.0, 0.0, 0.0, 0.0])
    s = t_s - 1.5
    return np.array(
        [
            0.05 * math.cos(0.8 * s),
            0.03 * math.cos(1.1 * s),
            0.04 * math.sin(0.5 * s),
            0.1 * math.cos(0.9 * s),
            0.12 * math.cos(0.6 * s),
            0.0,
        ]
    )


def joint_rates(arm: ArmModel, q: np.ndarray, t_s: float) -> np.ndarray:
    return np.linalg.pinv(arm.jacobian(q, "camera", "camera")) @ camera_twist(t_s)


def wall_distance(world: SimWorld, camera_base: np.ndarray) -> float:
    wall = world.truth()["wall"]
    point, normal = np.array(wall["point_base_m"]), np.array(wall["normal_base"])
    return abs(float(normal @ (camera_base[:3, 3] - point)))


def umeyama(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    u, sv, vt = np.linalg.svd(b.T @ a / len(src))
    d = np.eye(3)
    d[2, 2] = np.sign(np.linalg.det(u @ vt))
    rot = u @ d @ vt
    scale = float(np.trace(np.diag(sv) @ d) / ((a**2).sum() / len(src)))
    return scale, rot, mu_d - scale * rot @ mu_s


def pose_errors(
    tracked: list[tuple[TrackResult, np.ndarray, float]],
) -> tuple[np.ndarray, np.ndarray]:
    """Per frame: position error over the camera–panel distance, and rotation error (deg)."""
    est = np.array([camera_centre(r.pose_cw) for r, _, _ in tracked if r.pose_cw is not None])
    true = np.array([pose[:3, 3] for _, pose, _ in tracked])
    scale, rot, trans = umeyama(est, true)
    rel = np.linalg.norm(scale * est @ rot.T + trans - true, axis=1)
    rel /= np.array([dist for _, _, dist in tracked])
    # Orientation: base-from-map rotation of every frame against their chordal mean.
    base_from_map = []
    for r, pose, _ in tracked:
        assert r.pose_cw is not None
        base_from_map.append(pose[:3, :3] @ r.pose_cw[:3, :3])
    u, _, vt = np.linalg.svd(np.sum(base_from_map, axis=0))
    mean = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    rot_deg = [math.degrees(rotation_angle(r @ mean.T)) for r in base_from_map]
    return rel, np.array(rot_deg)


def teleported_run(
    seed: int, n_frames: int, covered: range = range(0)
) -> tuple[list[tuple[TrackResult, np.ndarray, float]], Ptam]:
    """Move the simulated arm frame by frame; the prior is nominal FK of the encoder angles."""
    config = sim_config(seed)
    world = SimWorld(config, LockstepClock())
    arm = ArmModel.from_config(config.robot)
    q = np.array(config.sim.start_joints_rad, dtype=float)
    rng = np.random.default_rng(seed)
    ptam = Ptam(config.camera_model, config.vision, InlineExecutor())
    out = []
    for i in range(n_frames):
        t_s = i / FPS
        q = q + joint_rates(arm, q, t_s) / FPS
        world.set_joints(q)
        truth = world.true_camera_pose()
        image = cv2.cvtColor(world.renderer.render(truth, rng), cv2.COLOR_BGR2GRAY)
        if i in covered:
            image = np.zeros_like(image)  # a hand over the lens
        result = ptam.track(image, t_s, arm.forward(q, "camera"))
        out.append((result, truth, wall_distance(world, truth)))
    return out, ptam


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_initialises_on_the_panel_and_tracks_within_two_percent(seed: int) -> None:
    results, ptam = teleported_run(seed, 150)
    with ptam:
        first = next(i for i, (r, _, _) in enumerate(results) if r.initialised)
        assert first < 30  # well within the one-and-a-half-second exploratory motion
        tracked = results[first:]
        assert all(r.quality == Quality.GOOD for r, _, _ in tracked)
        rel, rot_deg = pose_errors(tracked)
        assert rel.max() < 0.02
        assert rot_deg.max() < 1.5  # the nominal model ignores the true lens distortion
        assert ptam.keyframe_count >= 4
        # The kinematic unit estimate agrees with the map: depth 1 unit ≈ initial distance.
        units = ptam.units_per_m
        assert units is not None and units == pytest.approx(1.0 / results[first][2], rel=0.1)


def test_covering_the_lens_is_lost_and_recovered_on_the_simulated_panel() -> None:
    covered = range(90, 115)
    results, ptam = teleported_run(2, 140, covered)
    with ptam:
        assert all(results[i][0].quality == Quality.LOST for i in covered)
        after = results[covered.stop : covered.stop + 3]
        assert any(r.quality == Quality.GOOD and r.relocalised for r, _, _ in after)
        assert all(r.quality == Quality.GOOD for r, _, _ in results[covered.stop + 3 :])
        first = next(i for i, (r, _, _) in enumerate(results) if r.initialised)
        good = [x for x in results[first:] if x[0].quality == Quality.GOOD]
        rel, _ = pose_errors(good)
        assert rel.max() < 0.02


async def test_camera_freeze_is_detected_and_recovered_through_the_sim_drivers() -> None:
    clock = LockstepClock()
    config = sim_config(3)
    context = DriverContext(clock, config, shared={})
    camera = SimCamera(NoOptions(), context)
    driver = SimArm(NoOptions(), context)
    await camera.start()
    await driver.start()
    world = SimWorld.shared(context)
    arm = ArmModel.from_config(config.robot)
    ptam = Ptam(config.camera_model, config.vision, InlineExecutor())
    log: list[tuple[TrackResult, np.ndarray, float]] = []

    async def control() -> None:
        while True:
            state = await driver.read_state()
            await driver.command_velocity(joint_rates(arm, state.positions_rad, clock.now()))
            await clock.sleep(0.02)

    async def vision() -> None:
        seq = -1
        while True:
            frame = await camera.next_frame(seq)
            seq = frame.seq
            state = await driver.read_state()
            truth = world.true_camera_pose()  # the frame was rendered at this pose
            gray = cv2.cvtColor(frame.image, cv2.COLOR_BGR2GRAY)
            prior = arm.forward(state.positions_rad, "camera")
            result = await clock.run_blocking(ptam.track, gray, frame.stamp_s, prior)
            log.append((result, truth, wall_distance(world, truth)))

    tasks = [asyncio.ensure_future(control()), asyncio.ensure_future(vision())]
    try:
        await clock.run_until(4.0)
        assert ptam.quality_at(clock.now()) == Quality.GOOD
        frozen_at = len(log)
        world.inject_fault("camera_freeze", duration_s=1.0)
        await clock.run_until(4.0 + ptam.cfg.stale_s + 0.05)
        assert len(log) == frozen_at  # no frames at all while frozen
        assert ptam.quality_at(clock.now()) == Quality.LOST
        await clock.run_until(5.2)
        await clock.run_until(6.5)
    finally:
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        ptam.close()
    resumed = log[frozen_at:]
    assert resumed and resumed[0][0].stamp_s >= 5.0 - 1e-6
    assert all(r.quality == Quality.GOOD for r, _, _ in resumed)
    first = next(i for i, (r, _, _) in enumerate(log) if r.initialised)
    rel, _ = pose_errors(log[first:])
    assert rel.max() < 0.02  # the arm moved 1 s unseen; the map picked up where it should
