"""The vision pipeline on the lockstep simulator: touch, initialise, scale, metric target."""

from __future__ import annotations

import asyncio
import itertools
import math
from collections.abc import AsyncIterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest

from wheelarm.bench.accuracy import camera_ik, camera_task, error_stats, run_accuracy_bench
from wheelarm.clock import LockstepClock
from wheelarm.config import load_config
from wheelarm.drivers import DriverContext, Frame, JointState, NoOptions, RangeReading
from wheelarm.errors import TargetRejectedError
from wheelarm.geometry import invert
from wheelarm.give_way import MAX_INTERVAL_S, GiveWay
from wheelarm.kinematics import ArmModel
from wheelarm.topics import Topic
from wheelarm.vision.pipeline import CameraPose, VisionPipeline
from wheelarm.vision.scale import ScaleEstimator
from wheelarm.vision.sift_tracker import TrackResult
from wheelarm.vision.sonar_footprint import beam_foot
from wheelarm.vision.target import TargetEstimate

CONFIG = Path(__file__).resolve().parents[2] / "config.yaml"


@pytest.mark.parametrize("tilt_deg", [0.0, 5.0, 15.0])
def test_beam_foot_matches_the_range_the_scale_estimator_expects(tilt_deg: float) -> None:
    """The footprint the pipeline looks up and the range model of the scale estimator agree."""
    config = load_config(CONFIG)
    est = ScaleEstimator.from_config(config)
    arm = ArmModel.from_config(config.robot)
    sonar = invert(arm.mounts["camera"]) @ arm.mounts["sonar"]
    t = math.radians(tilt_deg)
    normal = np.array([0.0, math.sin(t), -math.cos(t)])  # towards the camera
    offset = 0.3  # camera 30 cm from the plane
    half = math.radians(config.vision.sonar_cone_deg) / 2
    foot = beam_foot(normal, offset, sonar[:3, 3], sonar[:3, 2], half)
    assert foot is not None
    assert float(normal @ foot) + offset == pytest.approx(0.0, abs=1e-12)  # on the plane
    range_m = float(np.linalg.norm(foot - sonar[:3, 3]))
    metric = est.metric_distance(range_m, normal)
    assert metric == pytest.approx(offset, abs=1e-12)
    angle = math.degrees(math.acos((foot - sonar[:3, 3]) @ sonar[:3, 2] / range_m))
    assert angle <= config.vision.sonar_cone_deg / 2 + 1e-9  # inside the beam


@dataclass
class Rig:
    """Sim drivers feeding the pipeline's input topics, and a camera path to follow."""

    clock: LockstepClock
    world: object
    pipeline: VisionPipeline
    frames: Topic[Frame]
    path: object = None
    covered: bool = False


@pytest.fixture
async def rig() -> AsyncIterator[Rig]:
    from wheelarm_sim.drivers import SimArm, SimCamera, SimRangeSensor
    from wheelarm_sim.world import SimWorld

    config = load_config(CONFIG, ["sim.seed=3"])
    clock = LockstepClock()
    context = DriverContext(clock=clock, config=config)
    camera, sonar, arm = (c(NoOptions(), context) for c in (SimCamera, SimRangeSensor, SimArm))
    for d in (camera, sonar, arm):
        await d.start()
    frames: Topic[Frame] = Topic("frames")
    ranges: Topic[RangeReading] = Topic("ranges")
    joints: Topic[JointState] = Topic("joints")
    pipeline = VisionPipeline(config, clock, frames, ranges, joints)
    rig = Rig(clock, SimWorld.shared(context), pipeline, frames)
    model = ArmModel.from_config(config.robot)

    async def grab() -> None:
        seq = -1
        while True:
            frame = await camera.next_frame(seq)
            seq = frame.seq
            if rig.covered:  # a hand over the lens
                frame = Frame(frame.seq, frame.stamp_s, np.zeros_like(frame.image))
            frames.publish(frame)

    async def ping() -> None:
        while True:
            ranges.publish(await sonar.read())

    async def servo() -> None:
        t_next = clock.now()
        while True:
            state = await arm.read_state()
            joints.publish(state)
            qdot = np.zeros(model.n)
            if rig.path is not None:
                position, axis, velocity = rig.path(clock.now())  # type: ignore[operator]
                task, err = camera_task(model, state.positions_rad, position, axis)
                want = np.concatenate([velocity + 8 * err[:3], 8 * err[3:]])
                qdot = task.T @ np.linalg.solve(task @ task.T + 1e-5 * np.eye(5), want)
            await arm.command_velocity(np.clip(qdot, -model.max_speed, model.max_speed))
            t_next += 0.02
            await clock.sleep_until(t_next)

    tasks = [asyncio.create_task(c) for c in (grab(), ping(), servo(), pipeline.run())]
    try:
        yield rig
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        await pipeline.close()
        for d in (arm, sonar, camera):
            await d.stop()


async def test_touch_sweep_and_hold_gives_a_metric_target(rig: Rig) -> None:
    world, pipeline, clock = rig.world, rig.pipeline, rig.clock
    truth = world.truth()  # type: ignore[attr-defined]
    normal = np.asarray(truth["wall"]["normal_base"])
    button = truth["buttons"][1]
    centre = np.asarray(button["center_base_m"])
    model = ArmModel.from_config(pipeline.config.robot)
    start = centre + normal * 0.28
    q = camera_ik(model, world.joint_state()[0], start, -normal)  # type: ignore[attr-defined]
    assert q is not None
    world.set_joints(q)  # type: ignore[attr-defined]
    await clock.advance(0.3)
    assert pipeline.status()["map"]["quality"] == "uninitialized"
    assert pipeline.status()["target"] == {"pixel": None, "camera_m": None, "tracking": False}

    with pytest.raises(TargetRejectedError):
        await pipeline.select((700.0, 100.0), rig.frames.latest().seq)  # type: ignore[union-attr]
    pixel = next(b["pixel"] for b in world.truth()["buttons"] if b["id"] == button["id"])  # type: ignore[attr-defined]
    tap = (pixel[0] + 7.0, pixel[1] - 5.0)  # a slightly trembling touch
    snapped = await pipeline.select(tap, rig.frames.latest().seq)  # type: ignore[union-attr]
    assert math.dist(snapped, pixel) < 3.0

    side = np.cross(normal, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    t0 = clock.now()

    def path(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = t - t0
        if s > 3.0:
            return start, -normal, np.zeros(3)
        w = 2 * math.pi / 3.0
        return start + side * 0.03 * math.sin(w * s), -normal, side * 0.03 * w * math.cos(w * s)

    rig.path = path
    results: list[TrackResult] = []
    sift_step = pipeline.sift_step

    def counted(frame: Frame, hint: tuple[float, float] | None) -> TrackResult:
        results.append(sift_step(frame, hint))
        return results[-1]

    pipeline.sift_step = counted  # type: ignore[method-assign]
    await clock.advance(3.6)
    pipeline.sift_step = sift_step  # type: ignore[method-assign]
    # Most frames need only the half-resolution pass (a quarter of SIFT's cost), and the
    # pipeline counts them.
    halves = sum(r.half_resolution for r in results)
    assert halves > 0.6 * len(results)
    assert pipeline.stats.frames_half_resolution == halves
    status = pipeline.status()
    assert status["map"]["quality"] == "good" and status["map"]["points"] > 50
    assert status["scale"]["converged"] and status["scale"]["samples"] >= 20
    assert status["target"]["tracking"]
    estimate = pipeline.target_cam.latest()
    assert estimate is not None and estimate.stamp_s > clock.now() - 0.1
    cam = world.true_camera_pose()  # type: ignore[attr-defined]
    centre_cam = (invert(cam) @ np.append(centre, 1.0))[:3]
    assert abs(estimate.position_cam_m[2] - centre_cam[2]) < 0.004
    assert np.linalg.norm(estimate.position_cam_m - centre_cam) < 0.006
    assert status["target"]["camera_m"] == pytest.approx(list(estimate.position_cam_m))
    # The normal points from the panel towards the camera.
    assert float(estimate.normal_cam @ (invert(cam)[:3, :3] @ normal)) > 0.99

    image = rig.frames.latest().image.copy()  # type: ignore[union-attr]
    before = image.copy()
    pipeline.draw_overlay(image, rig.frames.latest())  # type: ignore[arg-type]
    assert np.count_nonzero(np.any(image != before, axis=2)) > 200

    # A hand over the lens: the target is lost and redetection starts in the background.
    rig.covered = True
    await clock.advance(0.3)
    assert not pipeline.status()["target"]["tracking"]
    assert pipeline.stats.redetections >= 1
    rig.covered = False
    await clock.advance(0.5)
    assert pipeline.status()["target"]["tracking"]
    fresh = pipeline.target_cam.latest()
    assert fresh is not None and fresh.stamp_s > clock.now() - 0.2

    # A lock onto a look-alike 120 px away (the next button of the same make): the map says
    # the target is elsewhere, so no estimate comes from it and the search goes back.
    real_step, published = pipeline.sift_step, []
    real_publish = pipeline.target_cam.publish
    shift = np.array([120.0, 0.0])

    def look_alike(frame: Frame, hint: tuple[float, float] | None) -> TrackResult:
        result = real_step(frame, hint)
        if pipeline.stats.false_locks or not result.tracked:
            return result
        assert result.pixel is not None and result.corners_px is not None
        move = np.array([[1.0, 0.0, shift[0]], [0.0, 1.0, shift[1]], [0.0, 0.0, 1.0]])
        return replace(
            result,
            pixel=tuple(np.add(result.pixel, shift)),
            corners_px=result.corners_px + shift,
            matched_px=result.matched_px + shift,
            homography=move @ result.homography,
        )

    def record(estimate: TargetEstimate) -> None:
        published.append(estimate)
        real_publish(estimate)

    pipeline.sift_step = look_alike  # type: ignore[method-assign]
    pipeline.target_cam.publish = record  # type: ignore[method-assign]
    await clock.advance(0.6)
    assert pipeline.stats.false_locks == 1
    truth_px = next(b["pixel"] for b in world.truth()["buttons"] if b["id"] == button["id"])  # type: ignore[attr-defined]
    assert published and all(math.dist(e.pixel, truth_px) < 20.0 for e in published)
    assert published[-1].stamp_s > clock.now() - 0.2
    assert pipeline.status()["target"]["tracking"]

    pipeline.clear_target()
    assert pipeline.status()["target"]["tracking"] is False


def test_error_stats_match_their_definitions() -> None:
    truth = np.array([0.2, 0.3, 0.4, 0.5])
    measured = truth + np.array([0.001, -0.002, 0.0005, np.nan])
    stats = error_stats(measured, truth)
    assert stats["n"] == 3
    assert stats["min_error_m"] == pytest.approx(0.0005)
    assert stats["max_error_m"] == pytest.approx(0.002)
    assert stats["mae_m"] == pytest.approx(0.0035 / 3)
    err = np.array([0.001, -0.002, 0.0005])
    assert stats["std_m"] == pytest.approx(float(np.std(err)))
    t = truth[:3]
    assert stats["r2"] == pytest.approx(1 - np.sum(err**2) / np.sum((t - t.mean()) ** 2))


@pytest.mark.slow
def test_accuracy_bench_reports_the_paper_table_and_baselines() -> None:
    result = run_accuracy_bench(load_config(CONFIG, ["sim.seed=2"]), n=1)
    assert result["n"] == 1 and result["failed"] == {}
    for key in ("min_error_m", "max_error_m", "std_m", "mae_m", "r2"):
        assert key in result and key in result["sonar_only"] and key in result["unscaled"]
    assert result["mae_m"] < 0.004


async def test_a_touch_measures_ptam_rate_afresh_after_the_idle_trickle(rig: Rig) -> None:
    world, pipeline, clock = rig.world, rig.pipeline, rig.clock
    await clock.advance(3.0)  # a still arm, no target: PTAM looks at a frame a second
    idle_fps = pipeline.pose_rate.fps(clock.now())
    assert idle_fps is not None and idle_fps < 2.0
    pixel = next(b["pixel"] for b in world.truth()["buttons"] if b["pixel"] is not None)  # type: ignore[attr-defined]
    await pipeline.select(tuple(pixel), rig.frames.latest().seq)  # type: ignore[union-attr]
    # The mapping's motion follows this rate: the idle one must not make it crawl.
    assert pipeline.pose_rate.fps(clock.now()) is None
    await clock.advance(1.0)
    busy_fps = pipeline.pose_rate.fps(clock.now())
    assert busy_fps is not None and busy_fps > 20.0


async def test_while_the_vision_gives_way_tracker_and_mapper_share_its_frames(rig: Rig) -> None:
    world, pipeline, clock = rig.world, rig.pipeline, rig.clock
    gate = GiveWay(0.02)
    pipeline.give_way = gate
    worked: dict[str, list[int]] = {"sift": [], "ptam": []}
    sift_step, ptam_step = pipeline.sift_step, pipeline.ptam_step

    def sift(frame: Frame, hint: tuple[float, float] | None) -> TrackResult:
        worked["sift"].append(frame.seq)
        return sift_step(frame, hint)

    def ptam(frame: Frame, prior: np.ndarray | None) -> CameraPose:
        worked["ptam"].append(frame.seq)
        return ptam_step(frame, prior)

    pipeline.sift_step, pipeline.ptam_step = sift, ptam  # type: ignore[method-assign]
    pixel = next(b["pixel"] for b in world.truth()["buttons"] if b["pixel"] is not None)  # type: ignore[attr-defined]
    selected = rig.frames.latest().seq  # type: ignore[union-attr]
    await pipeline.select(tuple(pixel), selected)
    for _ in range(200):  # a control loop that stays late, told more often than frames come
        gate.note_period(0.05)
        await clock.advance(0.01)
    assert gate.interval_s == pytest.approx(MAX_INTERVAL_S)
    sift_seqs = [s for s in worked["sift"] if s > selected]
    ptam_seqs = [s for s in worked["ptam"] if s > selected]
    assert len(sift_seqs) >= 3
    assert set(sift_seqs) <= set(ptam_seqs)  # every fix has its frame's pose to pair with
    # 2 s at 30 frames/s, but once the gap is open only about two frames a second.
    assert len(sift_seqs) <= 2.0 / MAX_INTERVAL_S + 2
    frame_s = 1.0 / pipeline.config.sim.camera_fps
    gaps_s = [(b - a) * frame_s for a, b in itertools.pairwise(sift_seqs)]
    assert all(g >= MAX_INTERVAL_S - 1e-9 for g in gaps_s[1:])
