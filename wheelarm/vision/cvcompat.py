"""OpenCV calls whose API or results differ between 4.x (the Pi's, with numpy 1.x) and 5.x."""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

# OpenCV 4's findHomography returns the inliers of the best RANSAC sample's model; OpenCV 5's,
# those of the refined homography it returns (the same matrix): more of them, and the ones the
# returned model explains.
_RANSAC_MASK_OF_SAMPLE = int(cv2.__version__.split(".")[0]) < 5


def undistort_points(
    src: np.ndarray,
    camera_matrix: np.ndarray,
    dist_coeffs: np.ndarray,
    r: np.ndarray | None = None,
    p: np.ndarray | None = None,
    criteria: tuple[int, int, float] | None = None,
) -> np.ndarray:
    """``cv2.undistortPoints``; with ``criteria`` iterated to them (OpenCV 4 takes criteria
    only in ``cv2.undistortPointsIter``, OpenCV 5 only in ``cv2.undistortPoints``)."""
    # Looked up by name: each OpenCV's type stubs know only its own signature.
    undistort: Callable[..., np.ndarray] = cv2.undistortPoints
    if criteria is None:
        return undistort(src, camera_matrix, dist_coeffs, R=r, P=p)
    iterate: Callable[..., np.ndarray] | None = getattr(cv2, "undistortPointsIter", None)
    if iterate is not None:
        return iterate(src, camera_matrix, dist_coeffs, r, p, criteria)
    return undistort(src, camera_matrix, dist_coeffs, R=r, P=p, criteria=criteria)


def find_homography(
    src: np.ndarray,
    dst: np.ndarray,
    method: int = 0,
    reproj_threshold_px: float = 3.0,
    max_iters: int = 2000,
    confidence: float = 0.995,
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """``cv2.findHomography`` (points (N, 1, 2)) with OpenCV 5's RANSAC inlier mask on either:
    the points whose squared reprojection error under the returned homography is at most the
    threshold's square, computed as OpenCV does (float32 points, float32 errors)."""
    homography, mask = cv2.findHomography(
        src, dst, method, reproj_threshold_px, maxIters=max_iters, confidence=confidence
    )
    if not _RANSAC_MASK_OF_SAMPLE or method != cv2.RANSAC or homography is None or mask is None:
        return homography, mask
    s = np.asarray(src, dtype=np.float32).reshape(-1, 2).astype(np.float64)
    d = np.asarray(dst, dtype=np.float32).reshape(-1, 2).astype(np.float64)
    h = homography / homography[2, 2]
    w = h[2, 0] * s[:, 0] + h[2, 1] * s[:, 1] + 1.0
    inv_w = np.divide(1.0, w, out=np.zeros_like(w), where=np.abs(w) > np.finfo(float).eps)
    dx = (h[0, 0] * s[:, 0] + h[0, 1] * s[:, 1] + h[0, 2]) * inv_w - d[:, 0]
    dy = (h[1, 0] * s[:, 0] + h[1, 1] * s[:, 1] + h[1, 2]) * inv_w - d[:, 1]
    err = (dx * dx + dy * dy).astype(np.float32)
    limit = np.float32(reproj_threshold_px * reproj_threshold_px)
    return homography, (err <= limit).astype(np.uint8).reshape(-1, 1)
