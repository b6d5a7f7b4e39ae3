"""Corners around a spot of the image, tracked by LK and triangulated from every posed view."""

from __future__ import annotations

import math
import threading

import cv2
import numpy as np

from wheelarm.config import CameraModelConfig
from wheelarm.vision.triangulation import KeypointTriangulator

# LK forward-backward disagreement above which a tracked corner is dropped (px).
_FB_MAX_PX = 0.5
# Frame-to-frame motion LK is given room for around the corners (px); its 2-level pyramid
# reaches about this far anyway (the window's half-side times 1 + 2 + 4).
_LK_MARGIN_PX = 32
_LK_WINDOW_PX = 11


class TrackedCorners:
    """Corners around a spot of the image, tracked by LK and triangulated from every view
    with a pose.

    The panel's layers (wall, plate, caps) are a few millimetres apart and the map is too sparse
    and too noisy to tell them apart at a given spot: at the sonar footprint (which layer the
    echo came from) or on the target itself. Corners passing that spot during the exploratory
    motion are mapped here, precisely, for that one purpose.
    """

    def __init__(
        self,
        camera_model: CameraModelConfig,
        max_tracks: int = 40,
        min_distance_px: float = 5.0,
        min_interval_s: float = 0.0,
    ) -> None:
        self._camera = camera_model
        self._max_tracks = max_tracks
        self._min_distance = min_distance_px
        self._min_interval_s = min_interval_s
        self._triangulator = KeypointTriangulator(camera_model)
        self._lock = threading.Lock()
        self.reset()

    def reset(self) -> None:
        with self._lock:
            self._reset()

    def _reset(self) -> None:
        self._triangulator.reset()
        self._prev: np.ndarray | None = None
        self._prev_stamp_s = -math.inf
        self._pts = np.empty((0, 2), dtype=np.float32)
        self._ids = np.empty(0, dtype=int)
        self._next_id = 0

    @property
    def tracks(self) -> int:
        return len(self._ids)

    @property
    def observations(self) -> int:
        """Corner views recorded so far."""
        return self._triangulator.observations

    def update(
        self,
        gray: np.ndarray,
        pose_cw: np.ndarray | None,
        foot_px: tuple[float, float] | None,
        half_window_px: float = 40.0,
        stamp_s: float | None = None,
    ) -> None:
        """Follow the corners into ``gray``, top them up within ``half_window_px`` of
        ``foot_px`` and record the views; a frame stamped ``stamp_s`` that is not `due` is
        skipped."""
        with self._lock:
            if stamp_s is not None:
                if not self._due(stamp_s):
                    return
                self._prev_stamp_s = stamp_s
            self._update(gray, pose_cw, foot_px, half_window_px)

    def due(self, stamp_s: float) -> bool:
        """Whether a frame stamped ``stamp_s`` is followed: at least ``min_interval_s`` after
        the last one (LK bridges the gap; the triangulation needs no more views), or earlier
        than it (a new time base)."""
        with self._lock:
            return self._due(stamp_s)

    def _due(self, stamp_s: float) -> bool:
        gap = stamp_s - self._prev_stamp_s
        return gap >= self._min_interval_s or gap < 0

    def _update(
        self,
        gray: np.ndarray,
        pose_cw: np.ndarray | None,
        foot_px: tuple[float, float] | None,
        half_window_px: float,
    ) -> None:
        height, width = gray.shape
        if self._prev is not None and len(self._pts):
            self._follow(gray)
        if foot_px is not None:
            self._detect(gray, foot_px, half_window_px)
        if pose_cw is not None and len(self._pts):
            inside = (self._pts[:, 0] >= 0) & (self._pts[:, 0] < width)
            inside &= (self._pts[:, 1] >= 0) & (self._pts[:, 1] < height)
            self._triangulator.add(self._ids[inside], self._pts[inside], pose_cw)
        self._prev = gray

    def _follow(self, gray: np.ndarray) -> None:
        assert self._prev is not None
        # LK only needs the neighbourhood of the corners: crop both images to it, so the
        # pyramids are built for a patch rather than the whole frame.
        height, width = gray.shape
        lo = np.maximum(np.floor(self._pts.min(axis=0)) - _LK_MARGIN_PX, 0).astype(int)
        hi = np.minimum(np.ceil(self._pts.max(axis=0)) + _LK_MARGIN_PX, [width, height])
        hi = hi.astype(int)
        prev = self._prev[lo[1] : hi[1], lo[0] : hi[0]]
        cur = gray[lo[1] : hi[1], lo[0] : hi[0]]
        offset = lo.astype(np.float32)
        prev_pts = (self._pts - offset).reshape(-1, 1, 2)
        win = (_LK_WINDOW_PX, _LK_WINDOW_PX)
        nxt, ok, _ = cv2.calcOpticalFlowPyrLK(prev, cur, prev_pts, None, winSize=win, maxLevel=2)
        back, ok_back, _ = cv2.calcOpticalFlowPyrLK(cur, prev, nxt, None, winSize=win, maxLevel=2)
        fb = np.linalg.norm((back - prev_pts).reshape(-1, 2), axis=1)
        keep = ok.ravel().astype(bool) & ok_back.ravel().astype(bool) & (fb < _FB_MAX_PX)
        self._pts = (nxt.reshape(-1, 2)[keep] + offset).astype(np.float32)
        self._ids = self._ids[keep]

    def _detect(self, gray: np.ndarray, spot_px: tuple[float, float], half_px: float) -> None:
        height, width = gray.shape
        h = max(8, int(half_px))
        x0, y0 = max(0, int(spot_px[0]) - h), max(0, int(spot_px[1]) - h)
        x1, y1 = min(width, int(spot_px[0]) + h), min(height, int(spot_px[1]) + h)
        if x1 - x0 < 16 or y1 - y0 < 16:
            return
        # Corners that drifted far from the spot will not come back under it: stop following.
        far = np.max(np.abs(self._pts - np.array(spot_px, np.float32)), axis=1) > 4 * h
        self._pts, self._ids = self._pts[~far], self._ids[~far]
        pts = self._pts
        near = (pts[:, 0] >= x0) & (pts[:, 0] < x1) & (pts[:, 1] >= y0) & (pts[:, 1] < y1)
        wanted = self._max_tracks - int(near.sum())
        if wanted < self._max_tracks // 3:
            return
        mask = np.full((y1 - y0, x1 - x0), 255, np.uint8)
        for u, v in pts[near]:
            cv2.circle(mask, (int(u) - x0, int(v) - y0), int(self._min_distance), 0, -1)
        found = cv2.goodFeaturesToTrack(
            gray[y0:y1, x0:x1], wanted, 0.01, self._min_distance, mask=mask
        )
        if found is None:
            return
        new = found.reshape(-1, 2).astype(np.float32) + np.array([x0, y0], np.float32)
        ids = np.arange(self._next_id, self._next_id + len(new))
        self._next_id += len(new)
        self._pts = np.vstack([self._pts, new])
        self._ids = np.concatenate([self._ids, ids])
        if len(self._ids) > 2 * self._max_tracks:  # drop the oldest tracks
            self._pts = self._pts[-2 * self._max_tracks :]
            self._ids = self._ids[-2 * self._max_tracks :]

    def points(self) -> np.ndarray:
        """(M, 3) triangulated corners (map frame)."""
        with self._lock:
            return self._triangulator.points()[0]
