"""The finger as the eye-in-hand camera sees it: a dark rod ending in a white marker ball."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import cv2
import numpy as np

from wheelarm_sim.render import Lens, distort

BALL_RADIUS_M = 0.005  # marker ball on the finger tip, centred on the contact point
ROD_RADIUS_M = 0.002
BALL_GREY = 235
RING_GREY = 25
ROD_GREY = 70
_SHIFT = 4  # sub-pixel drawing: coordinates in 1/16 px
_ROD_SAMPLES = 24
_MIN_DEPTH_M = 0.01  # rod points closer to the lens than this are off the image anyway


@dataclass(frozen=True)
class FingerOverlay:
    """Per-pixel coverage (0..1) and grey level of the finger in the image."""

    alpha: np.ndarray  # (H, W, 1) float32
    grey: np.ndarray  # (H, W, 1) float32

    def composite(self, image: np.ndarray) -> None:
        """Draw the finger over ``image`` (BGR uint8) in place."""
        blended = image * (1.0 - self.alpha) + self.grey * self.alpha
        np.copyto(image, blended.astype(np.uint8))


def _pixel(lens: Lens, p_cam: np.ndarray) -> np.ndarray:
    uv = distort(lens, np.array(p_cam[0] / p_cam[2]), np.array(p_cam[1] / p_cam[2]))
    return np.asarray(uv, dtype=float).reshape(2)


def _fixed(points: np.ndarray | float) -> np.ndarray:
    return np.round(np.asarray(points) * (1 << _SHIFT)).astype(np.int32)


def finger_overlay(lens: Lens, finger_in_camera: np.ndarray) -> FingerOverlay:
    """The finger drawn for the true finger pose in the true camera frame (it is rigid)."""
    h, w = lens.height, lens.width
    tip = finger_in_camera[:3, 3]
    axis = finger_in_camera[:3, 2]
    fx = float(lens.K[0, 0])
    alpha = np.zeros((h, w), np.float32)
    grey = np.zeros((h, w), np.float32)
    # The rod runs back from the ball towards the flange, out of the bottom of the image.
    lengths = np.linspace(0.0, float(tip[2]) - _MIN_DEPTH_M, _ROD_SAMPLES)
    rod = [tip - s * axis for s in lengths]
    rod = [p for p in rod if p[2] >= _MIN_DEPTH_M]
    for a, b in itertools.pairwise(rod):
        pa, pb = _pixel(lens, a), _pixel(lens, b)
        direction = pb - pa
        norm = float(np.linalg.norm(direction))
        if norm < 1e-6:
            continue
        side = np.array([-direction[1], direction[0]]) / norm
        ra, rb = fx * ROD_RADIUS_M / a[2], fx * ROD_RADIUS_M / b[2]
        quad = np.array([pa + ra * side, pb + rb * side, pb - rb * side, pa - ra * side])
        for layer, value in ((alpha, 1.0), (grey, ROD_GREY)):
            cv2.fillConvexPoly(layer, _fixed(quad), value, cv2.LINE_AA, _SHIFT)
    centre = _pixel(lens, tip)
    radius = fx * BALL_RADIUS_M / float(tip[2])
    c, r = tuple(int(v) for v in _fixed(centre)), int(_fixed(radius))
    cv2.circle(alpha, c, r, 1.0, -1, cv2.LINE_AA, _SHIFT)
    cv2.circle(grey, c, r, RING_GREY, -1, cv2.LINE_AA, _SHIFT)
    inner = int(_fixed(radius * 0.8))
    cv2.circle(grey, c, inner, BALL_GREY, -1, cv2.LINE_AA, _SHIFT)
    return FingerOverlay(alpha[:, :, None], grey[:, :, None])
