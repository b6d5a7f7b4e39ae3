"""Tracked keypoints triangulated from every view with a pose (midpoint least squares)."""

from __future__ import annotations

import math
import threading

import numpy as np

from wheelarm.config import CameraModelConfig
from wheelarm.vision.camera import undistort_pixels


class KeypointTriangulator:
    """Map-frame 3D points of the tracked template's keypoints, from every view with a pose.

    The map is sparse right at a button, but the SIFT keypoints of its label and ring are seen
    in every frame; with the camera poses of the exploratory motion they triangulate (midpoint
    least squares over all rays) onto the button's own surface. Only per-keypoint sums are
    kept, so adding a frame and reading the points cost the same after a minute as at first;
    a read solves again only the keypoints seen since the last one.
    """

    def __init__(
        self,
        camera_model: CameraModelConfig,
        min_views: int = 4,
        min_spread_deg: float = 0.75,
        max_error_px: float = 1.5,
    ) -> None:
        self._camera = camera_model
        self._min_views = min_views
        self._min_spread = math.radians(min_spread_deg)
        self._max_error = max_error_px / camera_model.fx
        # A new touch resets the sums from the event loop while a vision stage may be adding
        # or reading them in its thread: a read must never see half of a reset.
        self._lock = threading.Lock()
        self.reset()

    def reset(self) -> None:
        with self._lock:
            self._reset()

    def _reset(self) -> None:
        # Per keypoint: Σ P, Σ P·C, Σ Cᵀ·P·C, Σ C and the view count, with P = I − d·dᵀ the
        # projector perpendicular to a ray of direction d from centre C.
        self._a = np.zeros((0, 3, 3))
        self._b = np.zeros((0, 3))
        self._c = np.zeros(0)
        self._centre_sum = np.zeros((0, 3))
        self._views = np.zeros(0, dtype=int)
        self._count = 0
        # Each keypoint's point depends on its own sums only: solved ones are kept until seen.
        self._solved = np.zeros((0, 3))
        self._good = np.zeros(0, dtype=bool)
        self._stale = np.zeros(0, dtype=bool)

    @property
    def observations(self) -> int:
        return self._count

    def _grow(self, size: int) -> None:
        extra = size - len(self._views)
        if extra > 0:
            self._a = np.concatenate([self._a, np.zeros((extra, 3, 3))])
            self._b = np.concatenate([self._b, np.zeros((extra, 3))])
            self._c = np.concatenate([self._c, np.zeros(extra)])
            self._centre_sum = np.concatenate([self._centre_sum, np.zeros((extra, 3))])
            self._views = np.concatenate([self._views, np.zeros(extra, dtype=int)])
            self._solved = np.concatenate([self._solved, np.zeros((extra, 3))])
            self._good = np.concatenate([self._good, np.zeros(extra, dtype=bool)])
            self._stale = np.concatenate([self._stale, np.zeros(extra, dtype=bool)])

    def add(self, keypoint_idx: np.ndarray, pixels: np.ndarray, pose_cw: np.ndarray) -> None:
        """Observations of keypoints ``keypoint_idx`` at raw ``pixels`` by camera ``pose_cw``."""
        idx = np.asarray(keypoint_idx, dtype=int).ravel()
        if idx.size == 0:
            return
        xy = undistort_pixels(np.asarray(pixels, dtype=float).reshape(-1, 2), self._camera)
        rot = np.asarray(pose_cw[:3, :3], dtype=float)
        dirs = np.column_stack([xy, np.ones(len(xy))]) @ rot  # Rᵀ·r for every row
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        centre = -rot.T @ np.asarray(pose_cw[:3, 3], dtype=float)
        proj = np.eye(3)[None] - dirs[:, :, None] * dirs[:, None, :]
        pc = proj @ centre
        with self._lock:
            self._accumulate(idx, proj, pc, centre)

    def _accumulate(
        self, idx: np.ndarray, proj: np.ndarray, pc: np.ndarray, centre: np.ndarray
    ) -> None:
        self._grow(int(idx.max()) + 1)
        np.add.at(self._a, idx, proj)
        np.add.at(self._b, idx, pc)
        np.add.at(self._c, idx, pc @ centre)
        np.add.at(self._centre_sum, idx, np.broadcast_to(centre, (len(idx), 3)))
        np.add.at(self._views, idx, 1)
        self._stale[idx] = True
        self._count += len(idx)

    def points(self) -> tuple[np.ndarray, np.ndarray]:
        """(M, 3) triangulated map points and their keypoint indices (well-conditioned only)."""
        with self._lock:
            return self._points()

    def _points(self) -> tuple[np.ndarray, np.ndarray]:
        stale = np.flatnonzero(self._stale)
        if stale.size:
            self._stale[stale] = False
            self._good[stale] = False
            self._solve(stale)
        good = np.flatnonzero(self._good)
        return self._solved[good], good

    def _solve(self, idx: np.ndarray) -> None:
        """Solve keypoints ``idx`` from their sums; the well-conditioned ones become good."""
        cand = idx[self._views[idx] >= self._min_views]
        if cand.size == 0:
            return
        a, b, n = self._a[cand], self._b[cand], self._views[cand].astype(float)
        # √(λmin/n) is the RMS angle of the rays about their mean: the parallax available.
        spread = np.sqrt(np.maximum(np.linalg.eigvalsh(a)[:, 0], 0.0) / n)
        cond = spread >= self._min_spread
        cand, a, b, n = cand[cond], a[cond], b[cond], n[cond]
        if cand.size == 0:
            return
        pts = np.linalg.solve(a, b[..., None])[..., 0]
        # Σ|P(X − C)|² = XᵀAX − 2Xᵀb + Σ CᵀPC: the rays' miss distances from the sums alone.
        miss_sq = np.einsum("ki,kij,kj->k", pts, a, pts) - 2 * np.einsum("ki,ki->k", pts, b)
        miss_sq += self._c[cand]
        depth = np.linalg.norm(pts - self._centre_sum[cand] / n[:, None], axis=1)
        angle = np.sqrt(np.maximum(miss_sq, 0.0) / n) / np.maximum(depth, 1e-12)
        good = angle <= self._max_error
        self._solved[cand[good]] = pts[good]
        self._good[cand[good]] = True
