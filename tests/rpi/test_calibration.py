"""Camera calibration recovers a distorted camera's intrinsics; the config is edited in place."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest
import yaml

from wheelarm.calibration import (
    CameraCalibration,
    CharucoSpec,
    Chessboard,
    JointCalibration,
    calibrate_camera,
    calibrate_joints,
    charuco_supported,
    detect_board,
    direction_from_motion,
    joint_updates,
    solve_intrinsics,
    write_camera_model,
    zero_offsets,
)
from wheelarm.clock import LockstepClock
from wheelarm.config import CameraModelConfig, Config
from wheelarm.config_file import set_yaml_values
from wheelarm.drivers import CameraDriver, DriverContext, Frame

from .board_render import BoardRenderer, board_poses
from .conftest import ROOT

TRUE_K = np.array([[508.0, 0, 324.0], [0, 503.0, 236.5], [0, 0, 1]])
TRUE_DIST = np.array([-0.12, 0.06, 0.0008, -0.0006, 0.0])
SIZE = (640, 480)
CHESS = Chessboard(9, 6, 0.025)


@pytest.fixture(scope="module")
def renderer() -> BoardRenderer:
    return BoardRenderer(TRUE_K, TRUE_DIST, SIZE, CHESS)


class BoardCamera(CameraDriver):
    """A camera (30 frames/s on the clock) looking at a board someone moves between frames."""

    def __init__(self, renderer: BoardRenderer, context: DriverContext) -> None:
        super().__init__(CameraDriver.Options(), context)
        self.renderer = renderer
        self.poses = board_poses(10 * 0.025, 7 * 0.025, 24)
        self.seq = -1
        self.rng = np.random.default_rng(5)

    async def next_frame(self, after_seq: int = -1) -> Frame:
        self.seq = max(self.seq + 1, after_seq + 1)
        await self.context.clock.sleep(1 / 30)
        rvec, tvec = self.poses[self.seq % len(self.poses)]
        image = await self.context.clock.run_blocking(self.renderer.render, rvec, tvec, self.rng)
        return Frame(self.seq, self.context.clock.now(), image)


def assert_recovers_truth(calib: CameraCalibration) -> None:
    for got, want in ((calib.fx, 508.0), (calib.fy, 503.0), (calib.cx, 324.0), (calib.cy, 236.5)):
        assert got == pytest.approx(want, rel=0.01)
    assert calib.dist[0] == pytest.approx(TRUE_DIST[0], abs=0.02)
    assert calib.rms_px < 0.3


async def test_chessboard_views_from_a_camera_recover_the_true_intrinsics(
    config: Config, renderer: BoardRenderer
) -> None:
    clock = LockstepClock()
    camera = BoardCamera(renderer, DriverContext(clock, config, {}))
    messages: list[str] = []
    task = asyncio.ensure_future(
        calibrate_camera(camera, clock, CHESS, views=12, progress=messages.append)
    )
    while not task.done():
        await clock.advance(1 / 30)
    calib = task.result()
    assert (calib.width, calib.height) == SIZE
    assert_recovers_truth(calib)
    assert len(messages) == 12 and len(calib.view_rms_px) == 12
    # Tighter than the 1 % the issue asks: these numbers are what the report quotes.
    assert abs(calib.fx / 508.0 - 1) < 0.002 and abs(calib.cx - 324.0) < 1.0


def test_a_view_without_the_board_is_rejected(renderer: BoardRenderer) -> None:
    blank = np.full((480, 640, 3), 110, np.uint8)
    assert detect_board(blank, CHESS) is None
    rvec, tvec = board_poses(0.25, 0.175, 1)[0]
    view = detect_board(renderer.render(rvec, tvec, np.random.default_rng(0)), CHESS)
    assert view is not None and view.image_points.shape == (54, 2)


@pytest.mark.skipif(not charuco_supported(), reason="OpenCV without ChArUco")
def test_charuco_views_recover_the_true_intrinsics() -> None:
    spec = CharucoSpec(7, 5, 0.03, 0.022)
    renderer = BoardRenderer(TRUE_K, TRUE_DIST, SIZE, spec)
    rng = np.random.default_rng(2)
    views = []
    for rvec, tvec in board_poses(7 * 0.03, 5 * 0.03, 12, seed=9):
        view = detect_board(renderer.render(rvec, tvec, rng), spec)
        if view is not None:
            views.append(view)
    assert len(views) >= 10
    assert_recovers_truth(solve_intrinsics(views, SIZE))


def test_too_few_views_is_an_error() -> None:
    with pytest.raises(ValueError, match="at least 3"):
        solve_intrinsics([], SIZE)


CALIBRATED = CameraCalibration(
    800, 600, 612.3456789, 611.0, 401.25, 299.5, (-0.1, 0.02, 0.001, -0.002, 0.0), 0.21, (0.2,)
)


def test_camera_model_is_written_in_place_with_a_backup(tmp_path: Path) -> None:
    path = tmp_path / "config.yaml"
    original = (ROOT / "config.yaml").read_text()
    path.write_text(original)
    backup = write_camera_model(path, CALIBRATED)
    assert backup.read_text() == original
    text = path.read_text()
    model = CameraModelConfig.model_validate(yaml.safe_load(text)["camera_model"])
    assert (model.width, model.height) == (800, 600)
    assert model.fx == pytest.approx(612.3457) and model.cy == 299.5
    assert model.dist == pytest.approx((-0.1, 0.02, 0.001, -0.002, 0.0))
    assert "# focal length along x (px)" in text  # comments survive
    changed = [a for a, b in zip(original.splitlines(), text.splitlines(), strict=True) if a != b]
    assert len(changed) == 7  # exactly the seven camera_model lines


def test_missing_keys_and_sections_are_added() -> None:
    text = "robot: {a: 1}\ndrivers:\n  arm: {driver: dynamixel, port: /dev/x}  # bus\n"
    edited = set_yaml_values(
        text,
        {
            ("drivers", "arm", "baudrate"): 57600,
            ("drivers", "camera", "driver"): "picamera2",
            ("camera_model", "fx"): 600.5,
        },
    )
    data = yaml.safe_load(edited)
    assert data["drivers"]["arm"] == {"driver": "dynamixel", "port": "/dev/x", "baudrate": 57600}
    assert data["drivers"]["camera"] == {"driver": "picamera2"}
    assert data["camera_model"] == {"fx": 600.5}
    assert "# bus" in edited


def test_small_and_special_floats_read_back_as_floats() -> None:
    values = [5e-05, -1e-12, 1e20, 0.08, float("inf")]
    edited = set_yaml_values("robot: {a: 1}\n", {("robot", "xyz"): values})
    assert yaml.safe_load(edited)["robot"]["xyz"] == values


def test_joint_calibration_writes_offsets_into_the_pi_config(tmp_path: Path) -> None:
    path = tmp_path / "config.pi.yaml"
    path.write_text((ROOT / "config.pi.yaml").read_text())
    calib = JointCalibration([2000, 1100, 3000, 2048, 1500], [1, -1, 1, 1, -1], [0] * 5)
    from wheelarm.config_file import update_config_file

    update_config_file(path, joint_updates(calib))
    joints = yaml.safe_load(path.read_text())["drivers"]["arm"]["joints"]
    assert [j["offset_ticks"] for j in joints] == calib.offsets_ticks
    assert [j["direction"] for j in joints] == calib.directions


def test_zero_offsets_and_directions() -> None:
    assert zero_offsets([3072, 1024], [np.pi / 2, np.pi / 2], [1, -1], 4096) == [2048, 2048]
    assert direction_from_motion(2000, 2300, 40) == 1
    assert direction_from_motion(2000, 1700, 40) == -1
    with pytest.raises(ValueError, match="moved only"):
        direction_from_motion(2000, 2010, 40)


class HandMovedArm:
    """A torque-off arm that a person moves: raw ticks follow the true joint angles."""

    ticks_per_rev = 4096.0

    def __init__(self, offsets: list[int], directions: list[int]) -> None:
        self.offsets, self.directions = offsets, directions
        self.q = np.zeros(len(offsets))
        self.torque: bool | None = None

    async def read_raw_ticks(self) -> list[int]:
        scale = 4096 / (2 * np.pi)
        return [
            round(o + d * q * scale)
            for o, d, q in zip(self.offsets, self.directions, self.q, strict=True)
        ]

    async def set_torque(self, on: bool) -> None:
        self.torque = on


async def test_guided_joint_calibration_finds_offsets_and_directions() -> None:
    arm = HandMovedArm([2100, 900, 3000, 2048, 1700], [1, -1, -1, 1, 1])
    reference = [0.0, 1.2, -1.0, 0.0, 0.3]
    steps: list[str] = []

    async def person(text: str) -> None:
        steps.append(text)
        if len(steps) == 1:
            arm.q = np.array(reference)  # put the arm in the reference pose
        else:
            arm.q[len(steps) - 2] += 0.35  # move the joint the positive way

    calib = await calibrate_joints(arm, person, reference, [f"j{i}" for i in range(5)])
    assert arm.torque is False
    assert calib.directions == arm.directions
    assert calib.offsets_ticks == pytest.approx(arm.offsets, abs=1)
