"""The nominal pinhole camera with OpenCV distortion: vectorised projection and undistortion."""

from __future__ import annotations

import cv2
import numpy as np

from wheelarm.config import CameraModelConfig
from wheelarm.vision import cvcompat


def distort(
    x: np.ndarray, y: np.ndarray, dist: np.ndarray | tuple[float, ...]
) -> tuple[np.ndarray, np.ndarray]:
    """Distorted normalised coordinates of undistorted ones (Brown model, k1 k2 p1 p2 k3)."""
    k1, k2, p1, p2, k3 = (list(dist) + [0.0] * 5)[:5]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return xd, yd


def camera_matrix(model: CameraModelConfig) -> np.ndarray:
    return np.array([[model.fx, 0.0, model.cx], [0.0, model.fy, model.cy], [0.0, 0.0, 1.0]])


def project_points(points_cam: np.ndarray, model: CameraModelConfig) -> np.ndarray:
    """Pixels (N, 2) of camera-frame points under the nominal model (eq. 1 plus distortion)."""
    pts = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
    if pts.shape[0] == 0:
        return np.empty((0, 2))
    z = pts[:, 2:3]
    xy = pts[:, :2] / np.where(np.abs(z) < 1e-12, 1e-12, z)
    if any(model.dist):
        xy = np.column_stack(distort(xy[:, 0], xy[:, 1], model.dist))
    return np.column_stack((model.fx * xy[:, 0] + model.cx, model.fy * xy[:, 1] + model.cy))


def undistort_pixels(pixels: np.ndarray, model: CameraModelConfig) -> np.ndarray:
    """Normalised image coordinates (N, 2) of distorted pixels under the nominal model."""
    pts = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
    if not any(model.dist):
        k = camera_matrix(model)
        flat = pts.reshape(-1, 2)
        return np.column_stack(((flat[:, 0] - k[0, 2]) / k[0, 0], (flat[:, 1] - k[1, 2]) / k[1, 1]))
    und = cvcompat.undistort_points(
        pts,
        camera_matrix(model),
        np.asarray(model.dist, dtype=np.float64),
        criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10),
    )
    return np.asarray(und, dtype=float).reshape(-1, 2)


class PinholeCamera:
    """Nominal intrinsics; "raw" pixels are as imaged, "ideal" pixels are undistorted (same K).

    All geometry (pose estimation, bundle adjustment, triangulation) works on ideal pixels so
    residuals stay in pixel units; image lookups (LK, warps) work on raw pixels.
    """

    def __init__(
        self,
        fx: float,
        fy: float,
        cx: float,
        cy: float,
        width: int,
        height: int,
        dist: np.ndarray | tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0),
    ) -> None:
        self.fx, self.fy, self.cx, self.cy = float(fx), float(fy), float(cx), float(cy)
        self.width, self.height = int(width), int(height)
        self.dist = np.asarray(dist, dtype=float).reshape(-1)
        self.k_matrix = np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0, 0, 1.0]])
        self.has_distortion = bool(np.any(self.dist != 0.0))

    @classmethod
    def from_config(cls, model: CameraModelConfig) -> PinholeCamera:
        return cls(model.fx, model.fy, model.cx, model.cy, model.width, model.height, model.dist)

    def ideal_from_raw(self, raw_px: np.ndarray) -> np.ndarray:
        """Undistort (N, 2) raw pixels into ideal pixels."""
        raw_px = np.asarray(raw_px, dtype=np.float64).reshape(-1, 2)
        if not self.has_distortion or raw_px.shape[0] == 0:
            return raw_px.copy()
        norm = cv2.undistortPoints(raw_px.reshape(-1, 1, 2), self.k_matrix, self.dist)
        norm = norm.reshape(-1, 2)
        return np.column_stack((norm[:, 0] * self.fx + self.cx, norm[:, 1] * self.fy + self.cy))

    def raw_from_ideal(self, ideal_px: np.ndarray) -> np.ndarray:
        """Distort (N, 2) ideal pixels into raw pixels (Brown model, k1 k2 p1 p2 k3)."""
        ideal_px = np.asarray(ideal_px, dtype=np.float64).reshape(-1, 2)
        if not self.has_distortion:
            return ideal_px.copy()
        x = (ideal_px[:, 0] - self.cx) / self.fx
        y = (ideal_px[:, 1] - self.cy) / self.fy
        xd, yd = distort(x, y, self.dist)
        return np.column_stack((xd * self.fx + self.cx, yd * self.fy + self.cy))

    def project_ideal(self, points_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ideal pixels (N, 2) and depths (N,) of camera-frame points (N, 3)."""
        z = points_cam[:, 2]
        safe = np.where(np.abs(z) > 1e-12, z, 1e-12)
        u = self.fx * points_cam[:, 0] / safe + self.cx
        v = self.fy * points_cam[:, 1] / safe + self.cy
        return np.column_stack((u, v)), z

    def in_image(self, raw_px: np.ndarray, margin_px: float) -> np.ndarray:
        """Mask of (N, 2) raw pixels at least ``margin_px`` inside the image."""
        return (
            (raw_px[:, 0] >= margin_px)
            & (raw_px[:, 1] >= margin_px)
            & (raw_px[:, 0] <= self.width - 1 - margin_px)
            & (raw_px[:, 1] <= self.height - 1 - margin_px)
        )

    def rays(self, ideal_px: np.ndarray) -> np.ndarray:
        """Camera-frame rays (N, 3) with z = 1 through ideal pixels."""
        x = (ideal_px[:, 0] - self.cx) / self.fx
        y = (ideal_px[:, 1] - self.cy) / self.fy
        return np.column_stack((x, y, np.ones_like(x)))
