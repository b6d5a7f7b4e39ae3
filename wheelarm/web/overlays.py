"""Stream overlays that need the app's task state (the vision draws its own in the pipeline)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from wheelarm.control.pbvs import finger_geometry
from wheelarm.drivers import Frame
from wheelarm.vision.finger_path import draw_finger_path, planned_finger_path

if TYPE_CHECKING:
    from wheelarm.app import App


class FingerPathOverlay:
    """The planned finger line while a press task approaches or presses the button."""

    def __init__(self, app: App) -> None:
        self.app = app

    def __call__(self, image: np.ndarray, frame: Frame) -> None:
        state = self.app.state
        if state != "approaching" and state != "pressing":
            return
        target = self.app.vision.target_cam.latest()
        if target is None:
            return
        finger_m, finger_axis = finger_geometry(self.app.model)
        standoff_m = self.app.config.task.standoff_m
        path = planned_finger_path(state, finger_m, finger_axis, target, standoff_m)
        draw_finger_path(image, path, self.app.config.camera_model)
