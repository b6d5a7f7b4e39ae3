"""Which surface the sonar hears at a press, from where its spot falls in the picture."""

from __future__ import annotations

import numpy as np
import pytest

from tests.vision.test_snap import panel
from wheelarm.config import CameraModelConfig
from wheelarm.vision.echo_surface import echo_surface, sonar_spot_cam

CAMERA = CameraModelConfig(width=640, height=480, fx=500.0, fy=500.0, cx=320.0, cy=240.0)
DEPTH_M = 0.2  # the panel this far in front of the camera


def spot_at(pixel: tuple[float, float]) -> np.ndarray:
    """The point on the panel that projects to ``pixel``."""
    u, v = pixel
    return np.array([(u - CAMERA.cx) / CAMERA.fx, (v - CAMERA.cy) / CAMERA.fy, 1.0]) * DEPTH_M


def test_the_spot_on_a_button_is_a_cap_and_between_buttons_the_plate() -> None:
    image, centres, _ = panel(np.random.default_rng(3))
    gray = image[..., 1]
    (cx, cy), (nx, _) = centres[0], centres[1]
    assert echo_surface(gray, CAMERA, spot_at((cx + 5, cy - 4))) == "cap"
    # Half way to the next button, on the brushed plate.
    assert echo_surface(gray, CAMERA, spot_at(((cx + nx) / 2, cy + 60))) == "plate"
    # On the outline itself it may be either: the sonar's margin stays the narrow one.
    assert echo_surface(gray, CAMERA, spot_at((cx + 30, cy))) == "unknown"
    assert echo_surface(gray, CAMERA, spot_at((700.0, cy))) == "unknown"
    assert echo_surface(gray, CAMERA, None) == "unknown"


def test_the_spot_is_where_the_sonar_axis_meets_the_target_plane() -> None:
    # The sonar 4 cm below the camera, looking along its axis, tilted 10° up.
    tilt = np.radians(10.0)
    sonar = np.eye(4)
    sonar[:3, 3] = [0.0, 0.04, 0.0]
    sonar[:3, 2] = [0.0, -np.sin(tilt), np.cos(tilt)]
    normal = np.array([0.0, 0.0, -1.0])  # towards the camera
    spot = sonar_spot_cam(sonar, np.array([0.01, 0.0, 0.3]), normal)
    assert spot is not None
    assert spot == pytest.approx([0.0, 0.04 - 0.3 * np.tan(tilt), 0.3])
    # A sonar that looks away from the plane has no spot on it.
    sonar[:3, 2] = [0.0, 0.0, -1.0]
    assert sonar_spot_cam(sonar, np.array([0.0, 0.0, 0.3]), normal) is None
