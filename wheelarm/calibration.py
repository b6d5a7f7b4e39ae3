"""Camera calibration (chessboard or ChArUco) and servo joint calibration, written to the config."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import cv2
import numpy as np

from wheelarm.clock import Clock, RealClock, wait_for
from wheelarm.command_clock import command_clock
from wheelarm.config import Config
from wheelarm.config_file import YamlPath, check_writable, save_updates, update_config_file
from wheelarm.drivers import CameraDriver, DriverContext, create_driver

Progress = Callable[[str], None]


# -- boards ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Chessboard:
    """A chessboard counted by its inner corners; origin at the first inner corner."""

    cols: int
    rows: int
    square_m: float

    def object_points(self) -> np.ndarray:
        grid = np.mgrid[0 : self.cols, 0 : self.rows].T.reshape(-1, 2)
        pts = np.zeros((self.cols * self.rows, 3), np.float32)
        pts[:, :2] = grid * self.square_m
        return pts


@dataclass(frozen=True)
class CharucoSpec:
    """A ChArUco board: chessboard squares with ArUco markers in the white ones."""

    squares_x: int
    squares_y: int
    square_m: float
    marker_m: float
    dictionary: str = "DICT_4X4_50"

    def board(self) -> Any:
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard(
            (self.squares_x, self.squares_y), self.square_m, self.marker_m, dictionary
        )


Board = Chessboard | CharucoSpec


def charuco_supported() -> bool:
    """Whether this OpenCV has the ChArUco detector (4.7 and later)."""
    return hasattr(cv2, "aruco") and hasattr(cv2.aruco, "CharucoDetector")


@dataclass(frozen=True)
class View:
    """The board's corners found in one image."""

    image_points: np.ndarray  # (N, 2) float32, pixels
    object_points: np.ndarray  # (N, 3) float32, board frame (m)


def detect_board(image: np.ndarray, board: Board) -> View | None:
    """Find the board's corners to sub-pixel accuracy, or None (CPU work: run off the loop)."""
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    if isinstance(board, Chessboard):
        # The classic detector rejects frames without a board fast; sub-pixel refinement
        # then makes it as accurate as the SB detector, at a tenth of its time or less.
        flags = (
            cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
        )
        found, corners = cv2.findChessboardCorners(gray, (board.cols, board.rows), flags=flags)
        if not found:
            return None
        criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3)
        corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), criteria)
        return View(corners.reshape(-1, 2).astype(np.float32), board.object_points())
    if not charuco_supported():
        raise RuntimeError("this OpenCV build has no ChArUco detector; use a chessboard")
    cv_board = board.board()
    corners, ids, _, _ = cv2.aruco.CharucoDetector(cv_board).detectBoard(gray)
    if ids is None or len(ids) < 6:
        return None
    object_points = np.asarray(cv_board.getChessboardCorners(), np.float32)[
        np.asarray(ids, dtype=np.intp).ravel()
    ]
    return View(corners.reshape(-1, 2).astype(np.float32), object_points)


# -- solving --------------------------------------------------------------------------------


@dataclass(frozen=True)
class CameraCalibration:
    """Intrinsics, distortion (k1, k2, p1, p2, k3) and how well they explain the views."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple[float, float, float, float, float]
    rms_px: float
    view_rms_px: tuple[float, ...]
    rejected_views: int = 0

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    def summary(self) -> str:
        d = ", ".join(f"{v:+.5f}" for v in self.dist)
        worst = max(self.view_rms_px) if self.view_rms_px else float("nan")
        return (
            f"{self.width}×{self.height}: fx {self.fx:.2f}, fy {self.fy:.2f}, "
            f"cx {self.cx:.2f}, cy {self.cy:.2f} px; dist [{d}]; reprojection error "
            f"{self.rms_px:.3f} px rms ({len(self.view_rms_px)} views, worst {worst:.3f}"
            f"{f'; {self.rejected_views} outlier views dropped' if self.rejected_views else ''})"
        )


def solve_intrinsics(
    views: Sequence[View],
    image_size: tuple[int, int],
    *,
    fix_k3: bool = True,
    prune: bool = True,
) -> CameraCalibration:
    """OpenCV calibration from the views (CPU work: run off the loop).

    With ``prune``, views whose own reprojection error is above three times the median (and
    above 0.5 px) are dropped once and the rest solved again: one misdetected or blurred view
    otherwise pulls the principal point by pixels.
    """
    first = _solve(views, image_size, fix_k3)
    if not prune:
        return first
    limit = max(3.0 * float(np.median(first.view_rms_px)), 0.5)
    keep = [v for v, e in zip(views, first.view_rms_px, strict=True) if e <= limit]
    if len(keep) == len(views) or len(keep) < max(3, len(views) // 2):
        return first
    second = _solve(keep, image_size, fix_k3)
    return dataclasses.replace(second, rejected_views=len(views) - len(keep))


def _solve(views: Sequence[View], image_size: tuple[int, int], fix_k3: bool) -> CameraCalibration:
    if len(views) < 3:
        raise ValueError(f"need at least 3 views of the board, got {len(views)}")
    width, height = image_size
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(
        [v.object_points for v in views],
        [v.image_points for v in views],
        (width, height),
        None,
        None,
        flags=flags,
    )
    view_rms = []
    for view, rvec, tvec in zip(views, rvecs, tvecs, strict=True):
        projected, _ = cv2.projectPoints(view.object_points, rvec, tvec, K, dist)
        err = projected.reshape(-1, 2) - view.image_points
        view_rms.append(float(np.sqrt(np.mean(np.sum(err**2, axis=1)))))
    d = np.zeros(5)
    d[: min(5, dist.size)] = dist.ravel()[:5]
    return CameraCalibration(
        width,
        height,
        float(K[0, 0]),
        float(K[1, 1]),
        float(K[0, 2]),
        float(K[1, 2]),
        (float(d[0]), float(d[1]), float(d[2]), float(d[3]), float(d[4])),
        float(rms),
        tuple(view_rms),
    )


async def collect_views(
    camera: CameraDriver,
    clock: Clock,
    board: Board,
    views: int,
    *,
    min_motion_px: float = 25.0,
    timeout_s: float = 300.0,
    progress: Progress | None = None,
) -> tuple[list[View], tuple[int, int]]:
    """Take views from the running camera; a view counts when the board moved enough since
    every view taken so far (so the user is guided to show it from many places and angles)."""
    accepted: list[View] = []
    size: tuple[int, int] | None = None
    seq = -1
    deadline = clock.now() + timeout_s
    while len(accepted) < views:
        if clock.now() > deadline:
            raise TimeoutError(f"only {len(accepted)} of {views} board views in {timeout_s:g} s")
        frame = await wait_for(clock, camera.next_frame(seq), 5.0)
        seq = frame.seq
        h, w = frame.image.shape[:2]
        size = (w, h)
        view = await clock.run_blocking(detect_board, frame.image, board)
        if view is None:
            continue
        motion = min((_motion_px(view, other) for other in accepted), default=math.inf)
        if motion < min_motion_px:
            continue
        accepted.append(view)
        if progress is not None:
            progress(f"view {len(accepted)}/{views}: move or tilt the board to a new place")
    assert size is not None
    return accepted, size


def _motion_px(a: View, b: View) -> float:
    if a.image_points.shape != b.image_points.shape:
        return math.inf  # ChArUco views with different corners: count as different
    return float(np.mean(np.linalg.norm(a.image_points - b.image_points, axis=1)))


async def calibrate_camera(
    camera: CameraDriver,
    clock: Clock,
    board: Board,
    views: int = 15,
    *,
    min_motion_px: float = 25.0,
    timeout_s: float = 300.0,
    fix_k3: bool = True,
    progress: Progress | None = None,
) -> CameraCalibration:
    """Collect ``views`` board views from a started camera and calibrate."""
    found, size = await collect_views(
        camera,
        clock,
        board,
        views,
        min_motion_px=min_motion_px,
        timeout_s=timeout_s,
        progress=progress,
    )
    result: CameraCalibration = await clock.run_blocking(
        lambda: solve_intrinsics(found, size, fix_k3=fix_k3)
    )
    return result


def camera_model_updates(calib: CameraCalibration) -> dict[YamlPath, Any]:
    return {
        ("camera_model", "width"): calib.width,
        ("camera_model", "height"): calib.height,
        ("camera_model", "fx"): round(calib.fx, 4),
        ("camera_model", "fy"): round(calib.fy, 4),
        ("camera_model", "cx"): round(calib.cx, 4),
        ("camera_model", "cy"): round(calib.cy, 4),
        ("camera_model", "dist"): [round(v, 6) for v in calib.dist],
    }


def write_camera_model(path: Path, calib: CameraCalibration) -> Path:
    """Write intrinsics and distortion into ``camera_model``; return the backup's path."""
    return update_config_file(path, camera_model_updates(calib))


async def calibrate_camera_command(
    config: Config,
    config_path: Path,
    *,
    views: int = 15,
    board: tuple[int, int] | Board = (9, 6),
    square_m: float = 0.025,
    clock: Clock | None = None,
    out: Callable[[str], None] = print,
) -> int:
    """``wheelarm calibrate camera``: views from the configured camera, calibrate, write.

    Without ``clock``: real time, or with ``sim.clock: lockstep`` a lockstep clock driven here
    (a simulated or recorded camera then runs as fast as the CPU allows).
    """
    spec: Board = (
        board
        if isinstance(board, Chessboard | CharucoSpec)
        else Chessboard(board[0], board[1], square_m)
    )
    if isinstance(spec, CharucoSpec):
        problem = _charuco_problem(spec)
        if problem:
            out(problem)
            return 2
    check_writable(config_path)
    out(f"Show the board ({_board_words(spec)}) to the camera; hold it still in each place.")
    async with command_clock(config, clock) as run_clock:
        camera = create_driver("camera", config, DriverContext(run_clock, config, {}))
        assert isinstance(camera, CameraDriver)
        await camera.start()
        try:
            calib = await calibrate_camera(camera, run_clock, spec, views, progress=out)
        except TimeoutError as exc:
            out(f"calibration stopped: {exc}")
            return 1
        finally:
            await camera.stop()
    out(calib.summary())
    if calib.rms_px > 1.0:
        out("reprojection error above 1 px: blurred or bent board? Not written; try again.")
        return 1
    return save_updates(config_path, camera_model_updates(calib), "camera_model", out)


def _charuco_problem(spec: CharucoSpec) -> str | None:
    if not charuco_supported():
        return "this OpenCV has no ChArUco detector (4.7 or later has): use a chessboard"
    if not spec.dictionary.startswith("DICT_") or not hasattr(cv2.aruco, spec.dictionary):
        return f"no ArUco dictionary {spec.dictionary!r} (names like DICT_4X4_50, DICT_5X5_100)"
    if not 0 < spec.marker_m < spec.square_m:
        return (
            f"the markers ({spec.marker_m} m) must be smaller than the squares ({spec.square_m} m)"
        )
    return None


def _board_words(board: Board) -> str:
    if isinstance(board, Chessboard):
        return f"chessboard, {board.cols}×{board.rows} inner corners, {board.square_m * 1000:g} mm"
    return (
        f"ChArUco {board.squares_x}×{board.squares_y} squares of {board.square_m * 1000:g} mm, "
        f"markers {board.marker_m * 1000:g} mm, {board.dictionary}"
    )


# -- joints ---------------------------------------------------------------------------------


@runtime_checkable
class RawServoArm(Protocol):
    """An arm driver that can read its servos' raw positions (the serial bus drivers)."""

    ticks_per_rev: float

    async def read_raw_ticks(self) -> list[int]: ...

    async def set_torque(self, on: bool) -> None: ...


DEFAULT_ARM_HINTS = (
    "base yaw: turn the arm to the left (counter-clockwise seen from above)",
    "shoulder: raise the upper arm",
    "elbow: raise the forearm (open the elbow)",
    "wrist pitch: tilt the hand up",
    "wrist yaw: turn the hand to the right",
)


@dataclass
class JointCalibration:
    """Zero offsets (servo ticks at 0 rad) and directions (+1/-1) per joint, base to tip."""

    offsets_ticks: list[int]
    directions: list[int]
    reference_ticks: list[int]
    moves_ticks: list[int] = field(default_factory=list)


def zero_offsets(
    reference_ticks: Sequence[int],
    reference_q_rad: Sequence[float],
    directions: Sequence[int],
    ticks_per_rev: float,
) -> list[int]:
    """Ticks at joint angle 0 from a reading taken at a known pose."""
    scale = ticks_per_rev / (2 * math.pi)
    return [
        round(t - d * q * scale)
        for t, q, d in zip(reference_ticks, reference_q_rad, directions, strict=True)
    ]


def direction_from_motion(before: int, after: int, min_ticks: int) -> int:
    """+1 when the servo counted up as the joint moved the positive way, else -1."""
    delta = after - before
    if abs(delta) < min_ticks:
        raise ValueError(f"the joint moved only {delta} ticks (need {min_ticks}); move it further")
    return 1 if delta > 0 else -1


async def calibrate_joints(
    arm: RawServoArm,
    prompt: Callable[[str], Awaitable[object]],
    reference_q_rad: Sequence[float],
    hints: Sequence[str],
    *,
    min_motion_ticks: int = 40,
) -> JointCalibration:
    """Guided steps: torque off, the reference pose, then each joint moved the positive way."""
    if len(hints) != len(reference_q_rad):
        raise ValueError("one hint per joint")
    await arm.set_torque(False)
    await prompt(
        "Torque is off: hold the arm. Put it in the reference pose "
        f"(joints {', '.join(f'{q:+.3f}' for q in reference_q_rad)} rad), then press Enter."
    )
    reference = await arm.read_raw_ticks()
    directions, moves = [], []
    for index, hint in enumerate(hints):
        before = await arm.read_raw_ticks()
        await prompt(f"Joint {index} — {hint}: move it by about 20° that way, then press Enter.")
        after = await arm.read_raw_ticks()
        directions.append(direction_from_motion(before[index], after[index], min_motion_ticks))
        moves.append(after[index] - before[index])
    offsets = zero_offsets(reference, reference_q_rad, directions, arm.ticks_per_rev)
    return JointCalibration(offsets, directions, list(reference), moves)


def joint_updates(calib: JointCalibration) -> dict[YamlPath, Any]:
    updates: dict[YamlPath, Any] = {}
    for i, (offset, direction) in enumerate(
        zip(calib.offsets_ticks, calib.directions, strict=True)
    ):
        updates[("drivers", "arm", "joints", i, "offset_ticks")] = offset
        updates[("drivers", "arm", "joints", i, "direction")] = direction
    return updates


async def calibrate_joints_command(
    config: Config,
    config_path: Path,
    *,
    reference_q_rad: Sequence[float] | None = None,
    clock: Clock | None = None,
    ask: Callable[[str], str] = input,
    out: Callable[[str], None] = print,
) -> int:
    """``wheelarm calibrate joints``: guided zero offsets and directions, written with a backup.

    The reference pose defaults to all joints at 0 rad (for the default arm: stretched straight
    forward and level, the hand pointing forward).
    """
    check_writable(config_path)
    clock = clock or RealClock()
    n = len(config.robot.joints)
    reference = list(reference_q_rad) if reference_q_rad is not None else [0.0] * n
    hints = (
        DEFAULT_ARM_HINTS
        if n == len(DEFAULT_ARM_HINTS)
        else tuple(
            f"joint {i}: the positive way (right-hand rule about its axis)" for i in range(n)
        )
    )
    arm = create_driver("arm", config, DriverContext(clock, config, {}))
    if not isinstance(arm, RawServoArm):
        kind = type(arm).__name__
        out(f"joint calibration needs a servo bus arm (dynamixel, feetech), not {kind}")
        return 2
    await arm.start()
    try:

        async def prompt(text: str) -> object:
            return await clock.run_blocking(ask, text + " ")

        calib = await calibrate_joints(arm, prompt, reference, hints)
    except ValueError as exc:
        out(f"calibration stopped: {exc}")
        return 1
    finally:
        await arm.stop()
    for i, (o, d) in enumerate(zip(calib.offsets_ticks, calib.directions, strict=True)):
        out(f"joint {i}: offset_ticks {o}, direction {d:+d}")
    return save_updates(config_path, joint_updates(calib), "drivers.arm.joints", out)
