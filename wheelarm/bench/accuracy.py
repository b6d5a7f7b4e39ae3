"""The paper's accuracy experiment in the lockstep simulator: estimated vs true target depth."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wheelarm.bench.sim_drivers import start_sim_rig
from wheelarm.clock import LockstepClock
from wheelarm.config import Config
from wheelarm.drivers import DriverContext, Frame, JointState, RangeReading
from wheelarm.errors import TargetRejectedError
from wheelarm.geometry import invert
from wheelarm.kinematics import ArmModel
from wheelarm.topics import Topic
from wheelarm.vision.pipeline import CameraPose, TargetPixel, VisionPipeline
from wheelarm.vision.target import TargetEstimate

DISTANCE_RANGE_M = (0.18, 0.50)
LATERAL_OFFSET_M = 0.02  # camera axis passes up to this far beside the button
TILT_RAD = math.radians(4.0)
# Exploratory motion: a sideways sweep (a fraction of the distance, so the parallax is alike
# at every distance) with a little in-and-out, then back and still.
EXPLORE_S = 3.0
EXPLORE_SIDEWAYS_REL = 0.1
EXPLORE_AXIAL_REL = 0.03
SETTLE_S = 0.5
CONTROL_HZ = 50.0
MOTION_GAIN = 8.0  # 1/s, pulls the camera back onto the planned path


# A camera path: time since its start (s) → position, optical axis, velocity (base frame).
CameraPath = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]


@dataclass
class _Motion:
    """The camera path the joint loop follows; None holds still."""

    path: CameraPath | None = None
    start_s: float = 0.0


@dataclass
class _Rig:
    """Everything one run of trials shares."""

    world: Any
    model: ArmModel
    pipeline: VisionPipeline
    motion: _Motion
    clock: LockstepClock
    rng: np.random.Generator
    record: _Record
    poses: dict[float, CameraPose]
    pixels: dict[float, TargetPixel]
    frames: Topic[Frame]
    ranges: Topic[RangeReading]


@dataclass
class _Record:
    estimated_m: list[float] = field(default_factory=list)
    sonar_m: list[float] = field(default_factory=list)
    unscaled_m: list[float] = field(default_factory=list)
    truth_m: list[float] = field(default_factory=list)
    failures: dict[str, int] = field(default_factory=dict)
    trials: list[dict[str, Any]] = field(default_factory=list)

    def fail(self, why: str) -> None:
        self.failures[why] = self.failures.get(why, 0) + 1


def error_stats(
    measured: list[float] | np.ndarray, truth: list[float] | np.ndarray
) -> dict[str, Any]:
    """The paper's Table 2: min/max absolute error, std, MAE and R² of measured vs real."""
    m = np.asarray(measured, dtype=float)
    t = np.asarray(truth, dtype=float)
    ok = np.isfinite(m) & np.isfinite(t)
    m, t = m[ok], t[ok]
    if m.size == 0:
        return {
            "n": 0,
            "min_error_m": None,
            "max_error_m": None,
            "std_m": None,
            "mae_m": None,
            "r2": None,
        }
    err = m - t
    ss_tot = float(np.sum((t - t.mean()) ** 2))
    r2 = 1.0 - float(np.sum(err**2)) / ss_tot if ss_tot > 0 else None
    return {
        "n": int(m.size),
        "min_error_m": float(np.min(np.abs(err))),
        "max_error_m": float(np.max(np.abs(err))),
        "std_m": float(np.std(err)),
        "mae_m": float(np.mean(np.abs(err))),
        "r2": r2,
    }


def camera_ik(
    model: ArmModel, q0: np.ndarray, position: np.ndarray, axis: np.ndarray, iterations: int = 200
) -> np.ndarray | None:
    """Joint angles putting the camera at ``position`` with its optical axis along ``axis``."""
    q = np.asarray(q0, dtype=float).copy()
    for _ in range(iterations):
        task, err = camera_task(model, q, position, axis)
        if np.linalg.norm(err[:3]) < 1e-6 and np.linalg.norm(err[3:]) < 1e-6:
            return q if model.within_limits(q, 0.05) else None
        q = q + task.T @ np.linalg.solve(task @ task.T + 1e-6 * np.eye(5), err)
    return None


def camera_task(
    model: ArmModel, q: np.ndarray, position: np.ndarray, axis: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """5×n Jacobian and 5-error: camera position (base) and the two tilts of its optical axis."""
    pose = model.forward(q, "camera")
    tilt = pose[:3, :3].T @ np.cross(pose[:3, 2], axis)
    err = np.concatenate([position - pose[:3, 3], tilt[:2]])
    jac = model.jacobian(q, "camera", expressed_in="base")
    omega_cam = pose[:3, :3].T @ jac[3:]
    return np.vstack([jac[:3], omega_cam[:2]]), err


def _tilted(axis: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    perp = np.cross(axis, rng.normal(size=3))
    perp /= np.linalg.norm(perp)
    angle = rng.uniform(0, TILT_RAD)
    return axis * math.cos(angle) + perp * math.sin(angle)


def run_accuracy_bench(
    config: Config, n: int = 30, plot_path: str | None = None, details: bool = False
) -> dict[str, Any]:
    """Run ``n`` trials at random distances over 18–50 cm and compare with the truth.

    Each trial places the camera (seeded lateral offset and tilt), resets the map, touches a
    button at its true pixel, sweeps the camera sideways so the map initialises and the sonar
    collects pairs, returns, holds still and compares the estimated depth of the button along
    the optical axis with the simulator's truth. ``sonar_only`` is the raw range reading there;
    ``unscaled`` the same estimate with the map's scale from the arm's kinematics alone.
    """
    return asyncio.run(_run(config, n, plot_path, details))


async def _run(config: Config, n: int, plot_path: str | None, details: bool) -> dict[str, Any]:
    clock = LockstepClock()
    sim = await start_sim_rig(DriverContext(clock=clock, config=config))
    camera, sonar, arm, world = sim.camera, sim.sonar, sim.arm, sim.world
    model = ArmModel.from_config(config.robot)
    frames: Topic[Frame] = Topic("frames")
    ranges: Topic[RangeReading] = Topic("ranges")
    joints: Topic[JointState] = Topic("joints")
    pipeline = VisionPipeline(config, clock, frames, ranges, joints)
    rig = _Rig(
        world,
        model,
        pipeline,
        _Motion(),
        clock,
        np.random.default_rng(config.sim.seed),
        _Record(),
        {},
        {},
        frames,
        ranges,
    )

    async def grab() -> None:
        seq = -1
        while True:
            frame = await camera.next_frame(seq)
            seq = frame.seq
            frames.publish(frame)

    async def ping() -> None:
        while True:
            ranges.publish(await sonar.read())

    async def servo() -> None:
        period = 1.0 / CONTROL_HZ
        t_next = clock.now()
        while True:
            state = await arm.read_state()
            joints.publish(state)
            qdot = np.zeros(model.n)
            if rig.motion.path is not None:
                position, axis, velocity = rig.motion.path(clock.now() - rig.motion.start_s)
                task, err = camera_task(model, state.positions_rad, position, axis)
                want = np.concatenate([velocity + MOTION_GAIN * err[:3], MOTION_GAIN * err[3:]])
                qdot = task.T @ np.linalg.solve(task @ task.T + 1e-5 * np.eye(5), want)
                qdot = np.clip(qdot, -model.max_speed, model.max_speed)
            await arm.command_velocity(qdot)
            t_next += period
            await clock.sleep_until(t_next)

    async def watch() -> None:
        pv, tv = pipeline.camera_pose.version, pipeline.target_px.version
        while True:
            pose_next = asyncio.ensure_future(pipeline.camera_pose.next(pv))
            px_next = asyncio.ensure_future(pipeline.target_px.next(tv))
            done, pending = await asyncio.wait(
                {pose_next, px_next}, return_when=asyncio.FIRST_COMPLETED
            )
            for fut in pending:
                fut.cancel()
            if pose_next in done:
                pv, pose = pose_next.result()
                rig.poses[pose.stamp_s] = pose
            if px_next in done:
                tv, px = px_next.result()
                rig.pixels[px.stamp_s] = px

    tasks = [asyncio.create_task(c) for c in (grab(), ping(), servo(), watch(), pipeline.run())]
    record = rig.record
    try:
        await clock.advance(0.2)
        while len(record.truth_m) < n and sum(record.failures.values()) < 2 * n + 10:
            await _trial(rig)
            rig.poses.clear()
            rig.pixels.clear()
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        await pipeline.close()
        for driver in (arm, sonar, camera):
            await driver.stop()
    result = error_stats(record.estimated_m, record.truth_m)
    result["sonar_only"] = error_stats(record.sonar_m, record.truth_m)
    result["unscaled"] = error_stats(record.unscaled_m, record.truth_m)
    result["failed"] = dict(record.failures)
    result["distance_range_m"] = [
        min(record.truth_m, default=None),
        max(record.truth_m, default=None),
    ]
    if details:
        result["trials"] = record.trials
    if plot_path is not None:
        _plot(record, plot_path)
    return result


async def _trial(rig: _Rig) -> None:
    """One placement, touch, sweep and measurement."""
    world, model, pipeline, clock, rng, record = (
        rig.world,
        rig.model,
        rig.pipeline,
        rig.clock,
        rig.rng,
        rig.record,
    )
    truth = world.truth()
    normal = np.asarray(truth["wall"]["normal_base"], dtype=float)  # towards the arm
    buttons = truth["buttons"]
    button = buttons[int(rng.integers(len(buttons)))]
    centre = np.asarray(button["center_base_m"], dtype=float)
    side = np.cross(normal, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    up = np.cross(side, normal)
    distance = float(rng.uniform(*DISTANCE_RANGE_M))
    lateral = rng.uniform(-LATERAL_OFFSET_M, LATERAL_OFFSET_M, 2)
    start = centre + normal * distance + side * lateral[0] + up * lateral[1]
    axis = _tilted(-normal, rng)
    q = camera_ik(model, world.joint_state()[0], start, axis)
    if q is None:
        record.fail("unreachable")
        return
    rig.motion.path = None
    world.set_joints(q)
    pipeline.clear_target()
    await clock.advance(0.15)
    # A new map from frames of this pose only (not one seen mid-teleport).
    pipeline.reset_map()
    await clock.advance(0.1)
    pixel = next(b["pixel"] for b in world.truth()["buttons"] if b["id"] == button["id"])
    latest = rig.frames.latest()
    if pixel is None or latest is None:
        record.fail("button not in view")
        return
    try:
        await pipeline.select((pixel[0], pixel[1]), latest.seq)
    except TargetRejectedError:
        record.fail("touch rejected")
        return

    def path(t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if t_s >= EXPLORE_S:
            return start, axis, np.zeros(3)
        w = 2 * math.pi / EXPLORE_S
        sideways, axial = EXPLORE_SIDEWAYS_REL * distance, EXPLORE_AXIAL_REL * distance
        s = sideways * math.sin(w * t_s)
        a = axial * (1 - math.cos(w * t_s)) / 2
        ds = sideways * w * math.cos(w * t_s)
        da = axial * w * math.sin(w * t_s) / 2
        position = start + side * s - axis * a
        return position, axis, side * ds - axis * da

    rig.motion.start_s = clock.now()
    rig.motion.path = path
    await clock.advance(EXPLORE_S + SETTLE_S)
    estimate = pipeline.target_cam.latest()
    settle_from = clock.now() - 0.2
    if estimate is None or estimate.stamp_s < settle_from:
        why = "no estimate" if estimate is None else "no fresh estimate"
        record.fail(why)
        record.trials.append(
            {
                "failed": why,
                "status": pipeline.status(),
                "verdicts": dict(pipeline.stats.scale_verdicts),
                "tracked": pipeline.stats.frames_tracked,
                "lost": pipeline.stats.frames_lost,
            }
        )
        pipeline.stats.scale_verdicts.clear()
        return
    camera_pose = world.true_camera_pose()
    centre_cam = invert(camera_pose) @ np.append(centre, 1.0)
    reading = rig.ranges.latest()
    record.truth_m.append(float(centre_cam[2]))
    record.estimated_m.append(float(estimate.position_cam_m[2]))
    record.sonar_m.append(
        float(reading.distance_m)
        if reading is not None and reading.distance_m is not None
        else math.nan
    )
    record.unscaled_m.append(_unscaled(pipeline, estimate, rig.poses, rig.pixels))
    scale = pipeline.scale_estimator.status
    record.trials.append(
        {
            "truth_m": record.truth_m[-1],
            "error_m": record.estimated_m[-1] - record.truth_m[-1],
            "scale": scale.value,
            "scale_samples": scale.samples,
            "scale_rel_sigma": scale.relative_sigma,
            "units_per_m": _units(rig.poses, estimate.stamp_s),
            "layer_points": estimate.layer_points,
            "n_points": estimate.n_points,
            "uncertainty_m": estimate.uncertainty_m,
            "verdicts": dict(pipeline.stats.scale_verdicts),
        }
    )
    pipeline.stats.scale_verdicts.clear()


def _units(poses: dict[float, CameraPose], stamp_s: float) -> float | None:
    pose = poses.get(stamp_s)
    return None if pose is None else pose.units_per_m


def _unscaled(
    pipeline: VisionPipeline,
    estimate: TargetEstimate,
    poses: dict[float, CameraPose],
    pixels: dict[float, TargetPixel],
) -> float:
    """The same estimate with the map's own scale (arm kinematics at initialisation), no eq. 4."""
    pose = poses.get(estimate.stamp_s)
    px = pixels.get(estimate.stamp_s)
    if pose is None or px is None or pose.pose_cw is None or px.track.corners_px is None:
        return math.nan
    scale = pose.units_per_m if pose.units_per_m else 1.0
    pts = pose.points_map @ pose.pose_cw[:3, :3].T + pose.pose_cw[:3, 3]
    est = pipeline.target_estimator.estimate(
        pts, estimate.pixel, px.track.corners_px, scale, estimate.stamp_s
    )
    return math.nan if est is None else float(est.position_cam_m[2])


def _plot(record: _Record, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    truth = np.asarray(record.truth_m) * 100
    measured = np.asarray(record.estimated_m) * 100
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.5))
    ax1.plot(truth, measured, "o", ms=4, label="measured")
    lim = [min(truth.min(), measured.min()) - 1, max(truth.max(), measured.max()) + 1]
    ax1.plot(lim, lim, "k--", lw=1, label="ideal")
    ax1.set_xlabel("real distance (cm)")
    ax1.set_ylabel("measured distance (cm)")
    ax1.set_title("Real vs measured distance (optical axis)")
    ax1.legend()
    ax2.hist((measured - truth) * 10, bins=15)
    ax2.set_xlabel("error (mm)")
    ax2.set_ylabel("count")
    ax2.set_title("Measured distance error")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
