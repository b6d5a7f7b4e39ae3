"""SE(3) logarithm, rotation angles and vectorised projection Jacobians for pose optimisation."""

from __future__ import annotations

import numpy as np

from wheelarm.geometry import skew, so3_log


def so3_log_fast(rot: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation matrix; cheap away from π, exact fallback near it."""
    cos = (float(np.trace(rot)) - 1.0) / 2.0
    if cos < -0.99:
        return so3_log(rot)
    theta = float(np.arccos(min(1.0, cos)))
    axis = np.array([rot[2, 1] - rot[1, 2], rot[0, 2] - rot[2, 0], rot[1, 0] - rot[0, 1]])
    if theta < 1e-9:
        return axis / 2.0
    return axis * (theta / (2.0 * np.sin(theta)))


def se3_log(pose: np.ndarray) -> np.ndarray:
    """Twist (v, ω) whose ``se3_exp`` is ``pose`` (inverse of wheelarm.geometry.se3_exp)."""
    omega = so3_log_fast(pose[:3, :3])
    theta = float(np.linalg.norm(omega))
    t = pose[:3, 3]
    if theta < 1e-9:
        return np.concatenate((t, omega))
    k = skew(omega)
    half = theta / 2.0
    coef = (1.0 - half * np.cos(half) / np.sin(half)) / (theta * theta)
    v_inv = np.eye(3) - 0.5 * k + coef * (k @ k)
    return np.concatenate((v_inv @ t, omega))


def rotation_angle(rot: np.ndarray) -> float:
    """Angle (rad) of a rotation matrix."""
    return float(np.arccos(np.clip((np.trace(rot) - 1.0) / 2.0, -1.0, 1.0)))


def camera_centre(pose_cw: np.ndarray) -> np.ndarray:
    """Camera centre in the map frame of a camera-from-map pose."""
    return -pose_cw[:3, :3].T @ pose_cw[:3, 3]


def projection_jacobians(
    points_cam: np.ndarray, fx: float, fy: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per point: d(ideal pixel)/d(camera point) (N, 2, 3) and d(pixel)/d(left twist) (N, 2, 6)."""
    x, y, z = points_cam[:, 0], points_cam[:, 1], points_cam[:, 2]
    inv_z = 1.0 / z
    inv_z2 = inv_z * inv_z
    n = points_cam.shape[0]
    j_pi = np.zeros((n, 2, 3))
    j_pi[:, 0, 0] = fx * inv_z
    j_pi[:, 0, 2] = -fx * x * inv_z2
    j_pi[:, 1, 1] = fy * inv_z
    j_pi[:, 1, 2] = -fy * y * inv_z2
    # d(X_c)/d(v, ω) for X_c <- exp(ξ) X_c is [I | -[X_c]x].
    j_pose = np.empty((n, 2, 6))
    j_pose[:, :, :3] = j_pi
    j_pose[:, 0, 3] = j_pi[:, 0, 2] * y
    j_pose[:, 0, 4] = j_pi[:, 0, 0] * z - j_pi[:, 0, 2] * x
    j_pose[:, 0, 5] = -j_pi[:, 0, 0] * y
    j_pose[:, 1, 3] = -j_pi[:, 1, 1] * z + j_pi[:, 1, 2] * y
    j_pose[:, 1, 4] = -j_pi[:, 1, 2] * x
    j_pose[:, 1, 5] = j_pi[:, 1, 1] * x
    return j_pi, j_pose
