"""Two-view linear triangulation with the checks every new map point must pass."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from wheelarm.vision.camera import PinholeCamera
from wheelarm.vision.ptam.lie import camera_centre


@dataclass(frozen=True)
class Triangulated:
    """Points in the map frame with their errors in both views and parallax angles."""

    points: np.ndarray  # (N, 3)
    error_a_px: np.ndarray
    error_b_px: np.ndarray
    parallax_deg: np.ndarray
    in_front: np.ndarray  # (N,) bool: positive depth in both views

    def good(self, max_error_px: float, min_parallax_deg: float = 0.0) -> np.ndarray:
        return (
            self.in_front
            & (self.error_a_px < max_error_px)
            & (self.error_b_px < max_error_px)
            & (self.parallax_deg >= min_parallax_deg)
        )


def triangulate(
    camera: PinholeCamera,
    pose_a_cw: np.ndarray,
    pose_b_cw: np.ndarray,
    ideal_a: np.ndarray,
    ideal_b: np.ndarray,
) -> Triangulated:
    """DLT triangulation of matched ideal pixels seen from two camera-from-map poses."""
    ra = camera.rays(ideal_a)
    rb = camera.rays(ideal_b)
    hom = cv2.triangulatePoints(
        pose_a_cw[:3, :].astype(np.float64),
        pose_b_cw[:3, :].astype(np.float64),
        ra[:, :2].T.copy(),
        rb[:, :2].T.copy(),
    )
    w = np.where(np.abs(hom[3]) > 1e-12, hom[3], 1e-12)
    pts = (hom[:3] / w).T
    pa = pts @ pose_a_cw[:3, :3].T + pose_a_cw[:3, 3]
    pb = pts @ pose_b_cw[:3, :3].T + pose_b_cw[:3, 3]
    ea = np.linalg.norm(camera.project_ideal(pa)[0] - ideal_a, axis=1)
    eb = np.linalg.norm(camera.project_ideal(pb)[0] - ideal_b, axis=1)
    da = pts - camera_centre(pose_a_cw)
    db = pts - camera_centre(pose_b_cw)
    cos = np.sum(da * db, axis=1) / (
        np.linalg.norm(da, axis=1) * np.linalg.norm(db, axis=1) + 1e-300
    )
    parallax = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    front = (pa[:, 2] > 0) & (pb[:, 2] > 0)
    return Triangulated(pts, ea, eb, parallax, front)
