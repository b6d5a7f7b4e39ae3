"""Which surface the sonar hears at a press: a button's cap, or the plate around the buttons."""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from wheelarm.config import CameraModelConfig
from wheelarm.vision.camera import project_points
from wheelarm.vision.snap import find_buttons

EchoSurface = Literal["cap", "plate", "unknown"]

# The sonar's spot this far inside a button's outline (a fraction of its radius) is on its cap,
# and this far outside every outline on the plate; in between it may be either.
_CAP_INSET = 0.7
_PLATE_CLEARANCE = 1.3
# Buttons are looked for in a square this many pixels around the spot (a whole frame would
# cost several frames' worth of the vision's core).
_SEARCH_HALF_PX = 120


def sonar_spot_cam(
    sonar_in_camera: np.ndarray, position_cam_m: np.ndarray, normal_cam: np.ndarray
) -> np.ndarray | None:
    """Where the sonar's axis meets the plane through the target (camera frame, m), or None
    when it points away from it."""
    origin, axis = sonar_in_camera[:3, 3], sonar_in_camera[:3, 2]
    normal = np.asarray(normal_cam, dtype=float)
    denom = float(normal @ axis)
    if abs(denom) < 1e-9:
        return None
    t = float(normal @ (np.asarray(position_cam_m, dtype=float) - origin)) / denom
    return origin + t * axis if t > 0 else None


def echo_surface(
    gray: np.ndarray, camera: CameraModelConfig, spot_cam_m: np.ndarray | None
) -> EchoSurface:
    """``cap`` when the sonar's spot lies well inside a button the image shows, ``plate`` when
    it lies well clear of every button, else ``unknown`` (out of the picture, on a rim)."""
    if spot_cam_m is None or spot_cam_m[2] <= 0:
        return "unknown"
    u, v = (float(c) for c in project_points(spot_cam_m[None], camera)[0])
    height, width = gray.shape[:2]
    if not (0 <= u < width and 0 <= v < height):
        return "unknown"
    region = (
        int(u) - _SEARCH_HALF_PX,
        int(v) - _SEARCH_HALF_PX,
        int(u) + _SEARCH_HALF_PX,
        int(v) + _SEARCH_HALF_PX,
    )
    nearest = math.inf
    for blob in find_buttons(gray, region):
        distance = math.dist((u, v), blob.center_px) / max(blob.radius_px, 1e-9)
        nearest = min(nearest, distance)
    if nearest <= _CAP_INSET:
        return "cap"
    return "plate" if nearest >= _PLATE_CLEARANCE else "unknown"
