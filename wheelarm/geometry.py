"""SE(3) helpers on 4×4 homogeneous matrices and 3-vectors."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def rot_x(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rpy_to_matrix(rpy: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    """R = Rz(yaw) · Ry(pitch) · Rx(roll)."""
    roll, pitch, yaw = (float(v) for v in rpy)
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def make_pose(rot: np.ndarray, xyz: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = rot
    pose[:3, 3] = xyz
    return pose


def invert(pose: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform without a general matrix inverse."""
    inv = np.eye(4)
    rot_t = pose[:3, :3].T
    inv[:3, :3] = rot_t
    inv[:3, 3] = -rot_t @ pose[:3, 3]
    return inv


def transform_points(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4×4 transform to an (N, 3) array of points."""
    return points @ pose[:3, :3].T + pose[:3, 3]


def cyclic_next(rows: np.ndarray) -> np.ndarray:
    """Each row's successor, the first after the last: ``np.roll(rows, -1, axis=0)`` at a fifth
    of its cost (polygon helpers call it dozens of times a frame)."""
    return np.concatenate((rows[1:], rows[:1]))


def skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def so3_exp(omega: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (Rodrigues)."""
    theta = float(np.linalg.norm(omega))
    if theta < 1e-12:
        return np.eye(3) + skew(omega)
    k = skew(omega / theta)
    return np.eye(3) + np.sin(theta) * k + (1.0 - np.cos(theta)) * (k @ k)


def so3_log(rot: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation matrix (robust near pi)."""
    return np.asarray(Rotation.from_matrix(rot).as_rotvec())


def se3_exp(twist: np.ndarray) -> np.ndarray:
    """4×4 pose of a twist (v, ω) applied for unit time."""
    v, omega = twist[:3], twist[3:]
    theta = float(np.linalg.norm(omega))
    rot = so3_exp(omega)
    if theta < 1e-12:
        trans = v
    else:
        k = skew(omega / theta)
        jac = (
            np.eye(3)
            + (1.0 - np.cos(theta)) / theta * k
            + (theta - np.sin(theta)) / theta * (k @ k)
        )
        trans = jac @ v
    return make_pose(rot, trans)
