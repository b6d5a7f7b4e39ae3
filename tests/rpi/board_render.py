"""Renders calibration boards through a pinhole camera with OpenCV distortion (test fixture)."""

from __future__ import annotations

import cv2
import numpy as np

from wheelarm.calibration import CharucoSpec, Chessboard
from wheelarm.vision import cvcompat

PX_PER_SQUARE = 48


class BoardRenderer:
    """Exact views of a flat board: every image pixel's ray, undistorted once, meets the board.

    The board texture is sampled with bilinear interpolation from a slightly blurred high-
    resolution image, so corners are smooth and their sub-pixel position is unbiased.
    """

    def __init__(
        self,
        K: np.ndarray,
        dist: np.ndarray,
        size: tuple[int, int],
        board: Chessboard | CharucoSpec,
    ) -> None:
        self.K, self.dist, self.size = K, dist, size
        w, h = size
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pixels = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
        normal = cvcompat.undistort_points(pixels, K, dist, criteria=criteria).reshape(-1, 2)
        # Rays (x, y, 1) kept as two flat float32 arrays: elementwise work, no BLAS threads.
        self.ray_x = np.ascontiguousarray(normal[:, 0], np.float32)
        self.ray_y = np.ascontiguousarray(normal[:, 1], np.float32)
        self.texture, self.px_per_m, self.origin_px = self._texture(board)

    @staticmethod
    def _texture(board: Chessboard | CharucoSpec) -> tuple[np.ndarray, float, np.ndarray]:
        px_per_m = PX_PER_SQUARE / board.square_m
        if isinstance(board, Chessboard):
            margin = 1  # white squares around, which the detector needs
            nx, ny = board.cols + 1 + 2 * margin, board.rows + 1 + 2 * margin
            j, i = np.mgrid[0:ny, 0:nx]
            dark = ((i - margin) + (j - margin)) % 2 == 0
            dark &= (i >= margin) & (i < nx - margin) & (j >= margin) & (j < ny - margin)
            cells = np.where(dark, 20, 235).astype(np.uint8)
            image = np.kron(cells, np.ones((PX_PER_SQUARE, PX_PER_SQUARE), np.uint8))
            origin = np.array([(1 + margin) * PX_PER_SQUARE, (1 + margin) * PX_PER_SQUARE])
        else:
            margin_px = PX_PER_SQUARE
            size = (
                board.squares_x * PX_PER_SQUARE + 2 * margin_px,
                board.squares_y * PX_PER_SQUARE + 2 * margin_px,
            )
            image = board.board().generateImage(size, marginSize=margin_px, borderBits=1)
            origin = np.array([margin_px, margin_px])
        image = cv2.GaussianBlur(image, (0, 0), 1.2)
        return image.astype(np.float32), px_per_m, origin.astype(np.float64)

    def render(
        self, rvec: np.ndarray, tvec: np.ndarray, rng: np.random.Generator, noise: float = 1.5
    ) -> np.ndarray:
        R, _ = cv2.Rodrigues(np.asarray(rvec, np.float64))
        t = np.asarray(tvec, np.float64).reshape(3)
        # Board point p (z = 0) seen along ray d: R p + t = s d, so p = s R^T d - R^T t.
        rt = R.T @ t
        x, y = self.ray_x, self.ray_y
        d0 = R[0, 0] * x + R[1, 0] * y + R[2, 0]
        d1 = R[0, 1] * x + R[1, 1] * y + R[2, 1]
        d2 = R[0, 2] * x + R[1, 2] * y + R[2, 2]
        s = np.float32(rt[2]) / d2
        k = np.float32(self.px_per_m)
        w, h = self.size
        map_x = ((s * d0 - rt[0]) * k + (self.origin_px[0] - 0.5)).astype(np.float32)
        map_y = ((s * d1 - rt[1]) * k + (self.origin_px[1] - 0.5)).astype(np.float32)
        map_x, map_y = map_x.reshape(h, w), map_y.reshape(h, w)
        gray = cv2.remap(
            self.texture,
            map_x,
            map_y,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=110.0,
        )
        behind = (s <= 0).reshape(h, w)
        gray[behind] = 110.0
        gray += rng.normal(0.0, noise, gray.shape).astype(np.float32)
        image = np.clip(gray, 0, 255).astype(np.uint8)
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)


def board_poses(board_w_m: float, board_h_m: float, n: int, seed: int = 3) -> list[tuple]:
    """Varied poses (distance, tilt, place in the image), as a person would hold the board."""
    rng = np.random.default_rng(seed)
    poses = []
    for k in range(n):
        distance = rng.uniform(0.38, 0.6)
        tilt = rng.uniform(-0.45, 0.45, size=2)
        roll = rng.uniform(-0.3, 0.3)
        R = cv2.Rodrigues(np.array([tilt[0], tilt[1], roll]))[0]
        centre = np.array([board_w_m / 2, board_h_m / 2, 0.0])
        shift = np.array([((k % 3) - 1) * 0.09, ((k // 3) % 3 - 1) * 0.065, distance])
        t = shift - R @ centre
        poses.append((cv2.Rodrigues(R)[0].ravel(), t))
    return poses
