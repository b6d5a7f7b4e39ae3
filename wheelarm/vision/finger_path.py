"""The finger path overlay: where a press will move the finger tip, projected into the image."""

from __future__ import annotations

import itertools
from typing import Literal

import cv2
import numpy as np

from wheelarm.config import CameraModelConfig
from wheelarm.vision.camera import project_points
from wheelarm.vision.target import TargetEstimate

PathState = Literal["approaching", "pressing"]

# Points closer to the lens than this do not project sensibly (m).
_NEAR_M = 0.01
# Each segment is drawn through this many projected points, so lens distortion bends it right.
_SAMPLES = 16
PATH_COLOUR = (255, 0, 255)  # BGR magenta: unlike the target (green/red) and features (yellow)
_HALO = (0, 0, 0)


def planned_finger_path(
    state: PathState,
    finger_m: np.ndarray,
    finger_axis: np.ndarray,
    target: TargetEstimate,
    standoff_m: float,
) -> np.ndarray:
    """Camera-frame polyline (N, 3) of the finger tip's planned path, starting at the tip.

    Approaching: tip → the standoff point in front of the button → the button (the press
    stroke along the panel normal). Pressing: the stroke along the finger axis to the panel.
    ``finger_m`` and ``finger_axis`` are the tip and its pressing axis in the camera frame.
    """
    tip = np.asarray(finger_m, dtype=float)
    button = np.asarray(target.position_cam_m, dtype=float)
    normal = np.asarray(target.normal_cam, dtype=float)
    normal = normal / max(float(np.linalg.norm(normal)), 1e-12)
    if float(normal @ button) > 0:
        normal = -normal  # towards the camera, whatever sign the plane fit gave
    if state == "approaching":
        return np.array([tip, button + standoff_m * normal, button])
    axis = np.asarray(finger_axis, dtype=float)
    along = float(normal @ axis)
    if along > -1e-3:
        return np.array([tip, button])  # the axis does not face the panel: aim at the button
    travel_m = float(normal @ (button - tip)) / along
    return np.array([tip, tip + travel_m * axis])


def draw_finger_path(image: np.ndarray, path_cam: np.ndarray, camera: CameraModelConfig) -> bool:
    """Draw the path (camera frame, metres) on ``image``; False when none of it is in front."""
    pieces: list[np.ndarray] = []
    for start, end in itertools.pairwise(path_cam):
        t = np.linspace(0.0, 1.0, _SAMPLES)[:, None]
        points = start + t * (end - start)
        points = points[points[:, 2] > _NEAR_M]
        if len(points) >= 2:
            pieces.append(np.round(project_points(points, camera)).astype(np.int32))
    if not pieces:
        return False
    for colour, width in ((_HALO, 5), (PATH_COLOUR, 3)):
        cv2.polylines(image, pieces, False, colour, width, cv2.LINE_AA)
    tip = pieces[0][0]
    cv2.circle(image, (int(tip[0]), int(tip[1])), 6, _HALO, -1, cv2.LINE_AA)
    cv2.circle(image, (int(tip[0]), int(tip[1])), 4, PATH_COLOUR, -1, cv2.LINE_AA)
    return True
