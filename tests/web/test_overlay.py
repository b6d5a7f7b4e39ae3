"""The finger path overlay on the stream: the planned finger line while a press approaches."""

from __future__ import annotations

import itertools
import math

import cv2
import numpy as np

from tests.web.conftest import ROOT, Harness
from wheelarm.config import load_config
from wheelarm.control.pbvs import finger_geometry
from wheelarm.kinematics import ArmModel
from wheelarm.vision.camera import project_points
from wheelarm.vision.finger_path import PathState, planned_finger_path
from wheelarm.vision.target import TargetEstimate

# A button 40 cm ahead, a little right of and above the optical axis, panel facing the camera.
TARGET = TargetEstimate(
    position_cam_m=np.array([0.02, -0.01, 0.40]),
    normal_cam=np.array([0.0, 0.0, -1.0]),
    uncertainty_m=0.001,
    n_points=50,
    stamp_s=0.0,
)


async def snapshot(harness: Harness) -> tuple[int, np.ndarray]:
    resp = await harness.client.get("/snapshot.jpg", headers=harness.auth)
    assert resp.status == 200
    image = cv2.imdecode(np.frombuffer(await resp.read(), np.uint8), cv2.IMREAD_COLOR)
    return int(resp.headers["X-Frame-Seq"]), image.astype(int)


async def next_frame(harness: Harness) -> None:
    await harness.clock.advance(1.0 / harness.app.config.sim.camera_fps)


def path_pixels(harness: Harness, state: PathState) -> tuple[np.ndarray, np.ndarray]:
    """Pixels along the projected path and the same pixels moved 15 px off it, sideways."""
    app = harness.app
    finger_m, axis = finger_geometry(app.model)
    path = planned_finger_path(state, finger_m, axis, TARGET, app.config.task.standoff_m)
    on: list[np.ndarray] = []
    off: list[np.ndarray] = []
    for start, end in itertools.pairwise(path):
        ends = project_points(np.array([start, end]), app.config.camera_model)
        length = float(np.linalg.norm(ends[1] - ends[0]))
        if length < 20:
            continue  # too short to tell from the tip's dot or the button's marker
        along = (ends[1] - ends[0]) / length
        side = np.array([-along[1], along[0]])
        for t in np.linspace(0.1, 0.9, 30):
            p = ends[0] + t * (ends[1] - ends[0])
            on.append(p)
            off.append(p + 15 * side)
    assert on, "the path is too short in the image to test"
    return np.round(on).astype(int), np.round(off).astype(int)


def change(a: np.ndarray, b: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """Per-pixel colour change (sum over channels) between two images at ``pixels`` (u, v)."""
    return np.abs(a[pixels[:, 1], pixels[:, 0]] - b[pixels[:, 1], pixels[:, 0]]).sum(axis=1)


async def test_the_planned_finger_line_is_drawn_while_approaching(harness: Harness) -> None:
    await next_frame(harness)
    seq_before, before = await snapshot(harness)
    harness.app.vision.target_cam.publish(TARGET)
    harness.app._task_state("approaching")  # as the press task reports it
    await next_frame(harness)
    seq_during, during = await snapshot(harness)
    assert seq_during > seq_before
    on, off = path_pixels(harness, "approaching")
    # The line's pixels change a lot; 15 px beside it only sensor noise differs.
    assert np.median(change(before, during, on)) > 120
    assert np.median(change(before, during, off)) < 30
    blue, green, red = during[on[:, 1], on[:, 0]].T
    assert np.mean((red - green > 60) & (blue - green > 60)) > 0.7  # magenta

    harness.app.stop_motion()  # no task: no finger path
    await next_frame(harness)
    _, after = await snapshot(harness)
    assert np.median(change(before, after, on)) < 30


async def test_the_press_stroke_is_drawn_while_pressing(harness: Harness) -> None:
    await next_frame(harness)
    _, before = await snapshot(harness)
    harness.app.vision.target_cam.publish(TARGET)
    harness.app._task_state("pressing")
    await next_frame(harness)
    _, during = await snapshot(harness)
    on, off = path_pixels(harness, "pressing")
    assert np.median(change(before, during, on)) > 120
    assert np.median(change(before, during, off)) < 30


def test_the_approach_path_goes_through_the_standoff_point_to_the_button() -> None:
    model = ArmModel.from_config(load_config(ROOT / "config.yaml", []).robot)
    finger_m, axis = finger_geometry(model)
    path = planned_finger_path("approaching", finger_m, axis, TARGET, 0.05)
    assert np.allclose(path[0], finger_m)
    assert np.allclose(path[1], [0.02, -0.01, 0.35])  # 5 cm in front, along the normal
    assert np.allclose(path[2], TARGET.position_cam_m)


def test_the_press_stroke_runs_along_the_finger_axis_to_the_panel() -> None:
    model = ArmModel.from_config(load_config(ROOT / "config.yaml", []).robot)
    finger_m, axis = finger_geometry(model)
    tilted = TargetEstimate(
        position_cam_m=TARGET.position_cam_m,
        normal_cam=np.array([0.0, math.sin(0.2), -math.cos(0.2)]),
        uncertainty_m=0.001,
        n_points=50,
        stamp_s=0.0,
    )
    start, end = planned_finger_path("pressing", finger_m, axis, tilted, 0.05)
    assert np.allclose(start, finger_m)
    stroke = end - start
    assert np.allclose(np.cross(stroke, axis), 0.0, atol=1e-9) and float(stroke @ axis) > 0
    n = tilted.normal_cam
    assert abs(float(n @ (end - tilted.position_cam_m))) < 1e-9  # ends on the panel plane
