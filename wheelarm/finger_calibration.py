"""Finger calibration: where the finger tip really is, seen by the camera it is mounted beside."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from wheelarm.clock import Clock, LockstepClock, wait_for
from wheelarm.command_clock import command_clock
from wheelarm.config import CameraModelConfig, Config
from wheelarm.config_file import check_writable, save_updates
from wheelarm.drivers import ArmDriver, CameraDriver, DriverContext, create_driver
from wheelarm.geometry import invert
from wheelarm.kinematics import ArmModel
from wheelarm.vision.camera import undistort_pixels

# The marker: a white ball (or disc) on the finger tip with a dark rim, as in the README.
STATIC_RANGE_GREY = 30  # a pixel that changes less than this over all views is on the finger
BRIGHT_GREY = 170
MIN_RADIUS_PX = 5.0
MIN_CIRCULARITY = 0.75
RIM_MAX_GREY = 110  # the ring just outside the bright disc is dark
MAX_CORRECTION_M = 0.01  # a marker further than this from the configured finger is not it
WRIST_SPEED_RPS = 0.25
WRIST_STEP_S = 0.4
SETTLE_S = 0.3
WRIST_PATTERN = (1, 1, -1, -1, -1, -1, 1, 1)  # out and back both ways: ends where it started


class FingerNotFoundError(RuntimeError):
    """No finger marker in the views; the message says what to check."""


@dataclass(frozen=True)
class Marker:
    """The finger marker in the image: centre (px, sub-pixel) and radius (px)."""

    u: float
    v: float
    radius_px: float


@dataclass(frozen=True)
class FingerCalibration:
    """The measured finger tip, in the camera frame and as the flange mount the config holds."""

    marker: Marker
    finger_in_camera_m: np.ndarray
    mount_xyz_m: np.ndarray
    correction_m: np.ndarray  # measured minus configured finger position (flange frame)

    def summary(self) -> str:
        dx, dy, dz = (1000.0 * float(c) for c in self.correction_m)
        return (
            f"finger tip seen at pixel ({self.marker.u:.1f}, {self.marker.v:.1f}); "
            f"mount moves by ({dx:+.2f}, {dy:+.2f}, {dz:+.2f}) mm to "
            f"{[round(float(c), 5) for c in self.mount_xyz_m]} m"
        )


def find_marker(images: Sequence[np.ndarray]) -> Marker:
    """The finger marker: the one round bright blob with a dark rim that stays put in the image
    while the view behind it changes (the finger moves with the camera, the world does not)."""
    if len(images) < 3:
        raise ValueError("need at least three views to tell the finger from the background")
    grey = np.stack([_grey(im) for im in images])
    spread = grey.max(axis=0).astype(np.int16) - grey.min(axis=0)
    median = np.median(grey, axis=0).astype(np.uint8)
    static = spread < STATIC_RANGE_GREY
    bright = (static & (median >= BRIGHT_GREY)).astype(np.uint8)
    bright = cv2.morphologyEx(bright, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    contours, _ = cv2.findContours(bright, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    best: Marker | None = None
    for contour in contours:
        marker = _round_marker(contour, median)
        if marker is not None and (best is None or marker.radius_px > best.radius_px):
            best = marker
    if best is None:
        raise FingerNotFoundError(
            "no finger marker in view: the finger tip needs a white ball or disc with a dark "
            "rim, in the camera image, in front of a background that changes as the wrist turns"
        )
    return best


def _grey(image: np.ndarray) -> np.ndarray:
    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def _round_marker(contour: np.ndarray, median: np.ndarray) -> Marker | None:
    area = float(cv2.contourArea(contour))
    perimeter = float(cv2.arcLength(contour, True))
    if area < math.pi * MIN_RADIUS_PX**2 or perimeter <= 0:
        return None
    if 4.0 * math.pi * area / perimeter**2 < MIN_CIRCULARITY:
        return None
    h, w = median.shape
    x, y, bw, bh = cv2.boundingRect(contour)
    if x <= 1 or y <= 1 or x + bw >= w - 1 or y + bh >= h - 1:
        return None  # cut by the image border: its centre would be biased
    radius = math.sqrt(area / math.pi)
    inside = np.zeros_like(median)
    cv2.drawContours(inside, [contour], -1, 1, -1)
    grown = cv2.dilate(inside, np.ones((3, 3), np.uint8), iterations=max(2, int(radius * 0.15)))
    rim = (grown > 0) & (inside == 0)
    if not rim.any() or float(median[rim].mean()) > RIM_MAX_GREY:
        return None
    # Brightness-weighted centroid over the disc and its anti-aliased edge: sub-pixel centre.
    region = cv2.dilate(inside, np.ones((3, 3), np.uint8)) > 0
    weight = np.where(region, np.clip(median.astype(float) - RIM_MAX_GREY, 0.0, None), 0.0)
    total = float(weight.sum())
    if total <= 0:
        return None
    vs, us = np.mgrid[0:h, 0:w]
    return Marker(float((weight * us).sum() / total), float((weight * vs).sum() / total), radius)


def finger_from_marker(
    model: ArmModel, camera_model: CameraModelConfig, marker: Marker
) -> FingerCalibration:
    """The finger tip on the marker's ray at the configured depth along the optical axis.

    Only the sideways position is measured; the depth stays as configured (the press finds the
    surface by touch, so a depth error costs nothing but a millimetre of search).
    """
    configured = invert(model.mounts["camera"]) @ model.mounts["finger"]
    depth_m = float(configured[2, 3])
    x, y = undistort_pixels(np.array([[marker.u, marker.v]]), camera_model)[0]
    in_camera = np.array([x * depth_m, y * depth_m, depth_m])
    mount = model.mounts["camera"][:3, :3] @ in_camera + model.mounts["camera"][:3, 3]
    return FingerCalibration(marker, in_camera, mount, mount - model.mounts["finger"][:3, 3])


async def collect_views(
    camera: CameraDriver, arm: ArmDriver, clock: Clock, joint: int = -1
) -> list[np.ndarray]:
    """Turn one wrist joint a few degrees out and back, taking a still frame after each step."""
    state = await arm.read_state()
    n = len(state.positions_rad)
    index = joint % n
    images: list[np.ndarray] = [(await _still_frame(camera, clock)).copy()]
    try:
        for sign in WRIST_PATTERN:
            qdot = np.zeros(n)
            qdot[index] = sign * WRIST_SPEED_RPS
            end_s = clock.now() + WRIST_STEP_S
            while clock.now() < end_s:
                await arm.command_velocity(qdot)  # servo watchdogs want a steady stream
                await clock.sleep(0.02)
            await arm.command_velocity(np.zeros(n))
            images.append((await _still_frame(camera, clock)).copy())
    finally:
        await arm.command_velocity(np.zeros(n))
    return images


async def _still_frame(camera: CameraDriver, clock: Clock) -> np.ndarray:
    await clock.sleep(SETTLE_S)
    latest = await wait_for(clock, camera.next_frame(-1), 5.0)
    frame = await wait_for(clock, camera.next_frame(latest.seq), 5.0)
    return frame.image


async def calibrate_finger(
    camera: CameraDriver, arm: ArmDriver, clock: Clock, config: Config
) -> FingerCalibration:
    """Views while the wrist turns, the marker in them, the finger mount it implies."""
    images = await collect_views(camera, arm, clock)
    marker = await clock.run_blocking(find_marker, images)
    calib = finger_from_marker(ArmModel.from_config(config.robot), config.camera_model, marker)
    off_m = float(np.linalg.norm(calib.correction_m))
    if off_m > MAX_CORRECTION_M:
        raise FingerNotFoundError(
            f"the marker found is {off_m * 1000:.0f} mm from where robot.mounts.finger puts the "
            "finger tip: is it the marker, and is the finger mounted as configured?"
        )
    return calib


async def calibrate_configured(
    config: Config, clock: Clock, shared: dict[str, object] | None = None
) -> FingerCalibration:
    """Start the configured camera and arm, calibrate the finger, stop them again."""
    context = DriverContext(clock, config, {} if shared is None else shared)
    camera = create_driver("camera", config, context)
    arm = create_driver("arm", config, context)
    assert isinstance(camera, CameraDriver) and isinstance(arm, ArmDriver)
    await camera.start()
    await arm.start()
    try:
        await arm.set_torque(True)
        return await calibrate_finger(camera, arm, clock, config)
    finally:
        await arm.stop()
        await camera.stop()


async def calibrate_lockstep(
    config: Config, clock: LockstepClock, shared: dict[str, object], step_s: float
) -> tuple[Config, FingerCalibration]:
    """``wheelarm calibrate finger`` on the lockstep world drivers find in ``shared``, moving
    its clock in steps of ``step_s``; ``config`` with the measured finger mount."""
    job = asyncio.ensure_future(calibrate_configured(config, clock, shared))
    while not job.done():
        await clock.advance(step_s)
    calib = job.result()
    out = config.model_copy(deep=True)
    mount = out.robot.mounts.finger
    xyz = tuple(float(v) for v in calib.mount_xyz_m)
    out.robot.mounts.finger = mount.model_copy(update={"xyz": xyz})
    return out, calib


def finger_updates(calib: FingerCalibration) -> dict[tuple[str | int, ...], object]:
    return {("robot", "mounts", "finger", "xyz"): [round(float(v), 5) for v in calib.mount_xyz_m]}


async def calibrate_finger_command(
    config: Config,
    config_path: Path,
    *,
    clock: Clock | None = None,
    shared: dict[str, object] | None = None,
    out: Callable[[str], None] = print,
) -> int:
    """``wheelarm calibrate finger``: find the finger tip marker, write the mount with a backup.

    Without ``clock``: real time, or with ``sim.clock: lockstep`` a lockstep clock driven here
    as fast as the CPU allows (the simulator's tests and benches).
    """
    check_writable(config_path)
    out("The wrist turns a few degrees each way: keep the space in front of the arm clear.")
    try:
        async with command_clock(config, clock) as run_clock:
            calib = await calibrate_configured(config, run_clock, shared)
    except (FingerNotFoundError, TimeoutError) as exc:
        out(f"finger calibration stopped: {exc}")
        return 1
    out(calib.summary())
    return save_updates(config_path, finger_updates(calib), "robot.mounts.finger", out)
