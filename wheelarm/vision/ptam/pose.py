"""Robust Gauss–Newton camera pose on SE(3) with Tukey weights, started from a prior."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wheelarm.geometry import se3_exp
from wheelarm.vision.camera import PinholeCamera
from wheelarm.vision.fast_median import fast_median
from wheelarm.vision.ptam.lie import projection_jacobians

_TUKEY_C = 4.685
_MAD_TO_SIGMA = 1.4826
# A Gauss–Newton step this small (rad, map units) has converged: the next is ~100× smaller
# again, and at arm's length 1e-5 moves a point by less than 0.01 px.
_CONVERGED_STEP = 1e-5


@dataclass(frozen=True)
class PoseFit:
    """A refined pose with the final reprojection error of every measurement (ideal px)."""

    pose_cw: np.ndarray
    error_px: np.ndarray  # (N,) norms; inf where the point fell behind the camera
    sigma_px: float
    iterations: int


def refine_pose(
    camera: PinholeCamera,
    pose_cw: np.ndarray,
    points: np.ndarray,
    measured_px: np.ndarray,
    iterations: int = 10,
    sigma_min_px: float = 1.0,
) -> PoseFit:
    """Minimise Tukey-weighted reprojection error of map ``points`` against ideal pixels.

    The robust scale comes from the median error of the current iterate (never below
    ``sigma_min_px``), so a rough prior first locks onto the consistent majority.
    """
    pose = pose_cw.copy()
    sigma = sigma_min_px
    done = 0
    n = points.shape[0]
    err = np.full(n, np.inf)
    if n < 3:
        return PoseFit(pose, err, sigma, 0)
    fx, fy = camera.fx, camera.fy
    for _ in range(iterations):
        pc = points @ pose[:3, :3].T + pose[:3, 3]
        front = pc[:, 2] > 1e-6
        if not front.all():
            pc = np.where(front[:, None], pc, 1.0)
        inv_z = 1.0 / pc[:, 2]
        xz, yz = pc[:, 0] * inv_z, pc[:, 1] * inv_z
        res = np.concatenate(
            (fx * xz + camera.cx - measured_px[:, 0], fy * yz + camera.cy - measured_px[:, 1])
        )
        err = np.where(front, np.hypot(res[:n], res[n:]), np.inf)
        finite = err[np.isfinite(err)]
        if finite.size < 3:
            break
        sigma = max(_MAD_TO_SIGMA * fast_median(finite), sigma_min_px)
        ratio = err / (_TUKEY_C * sigma)
        w = np.where(ratio < 1.0, (1.0 - ratio * ratio) ** 2, 0.0)
        if np.count_nonzero(w) < 3:
            break
        _, jac = projection_jacobians(pc, fx, fy)
        # Stacked rows (2N, 6), u rows then v rows as the residuals: one product each.
        rows = np.concatenate((jac[:, 0], jac[:, 1]))
        wjac = rows * np.concatenate((w, w))[:, None]
        hess = wjac.T @ rows
        grad = wjac.T @ res
        try:
            step = -np.linalg.solve(hess + 1e-9 * np.eye(6), grad)
        except np.linalg.LinAlgError:
            break
        pose = se3_exp(step) @ pose
        done += 1
        if float(np.linalg.norm(step)) < _CONVERGED_STEP:
            break
    pc = points @ pose[:3, :3].T + pose[:3, 3]
    px, z = camera.project_ideal(pc)
    err = np.where(z > 1e-6, np.linalg.norm(px - measured_px, axis=1), np.inf)
    return PoseFit(pose, err, sigma, done)
