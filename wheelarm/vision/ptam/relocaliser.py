"""Relocalisation after tracking loss: keyframe thumbnails, then ORB matching and planar PnP.

Every keyframe keeps a small blurred zero-mean thumbnail (PTAM) and upright ORB descriptors of
the map points it observes. A lost frame is compared with all thumbnails; for the best few
keyframes its corners are matched against their points and a pose found by RANSAC PnP, refined
with IPPE (planar scenes), the two-fold planar ambiguity settled by the arm's prior when given.
"""

from __future__ import annotations

import cv2
import numpy as np

from wheelarm.vision.camera import PinholeCamera
from wheelarm.vision.ptam.corners import detect_corners
from wheelarm.vision.ptam.lie import camera_centre, rotation_angle
from wheelarm.vision.ptam.map import MapSnapshot

THUMB_SIZE = (80, 60)
_ORB_BORDER_PX = 32
_ORB_SIZE = 31.0


def thumbnail(gray: np.ndarray) -> np.ndarray:
    """Small, blurred, zero-mean, unit-variance version of a frame (float32)."""
    resized = cv2.resize(gray, THUMB_SIZE, interpolation=cv2.INTER_AREA).astype(np.float32)
    small = np.asarray(cv2.GaussianBlur(resized, (0, 0), 1.5), dtype=np.float32)
    return (small - float(small.mean())) / (float(small.std()) + 1e-3)


def upright_orb(
    orb: cv2.ORB, gray: np.ndarray, raw_px: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Upright ORB descriptors at given pixels: (indices of the pixels kept, descriptors).

    Orientation is left out on purpose: an arm-held camera barely rolls, and fixed orientation
    keeps keyframe and live descriptors comparable at the exact map-point locations.
    """
    h, w = gray.shape[:2]
    inside = np.flatnonzero(
        (raw_px[:, 0] >= _ORB_BORDER_PX)
        & (raw_px[:, 1] >= _ORB_BORDER_PX)
        & (raw_px[:, 0] < w - _ORB_BORDER_PX)
        & (raw_px[:, 1] < h - _ORB_BORDER_PX)
    )
    if inside.size == 0:
        return inside, np.zeros((0, 32), np.uint8)
    kps = cv2.KeyPoint.convert(raw_px[inside].astype(np.float32).tolist(), _ORB_SIZE)
    kept, desc = orb.compute(gray, kps)
    if desc is None or len(kept) == 0:
        return np.zeros(0, np.int64), np.zeros((0, 32), np.uint8)
    if len(kept) != inside.size:
        # ORB dropped some; find which by their (exactly preserved) coordinates.
        pos = np.asarray(cv2.KeyPoint.convert(kept), dtype=np.float64)
        key_in = np.round(raw_px[inside] * 64).astype(np.int64) @ np.array([1 << 20, 1])
        key_out = np.round(pos * 64).astype(np.int64) @ np.array([1 << 20, 1])
        order = np.argsort(key_in)
        at = np.clip(np.searchsorted(key_in[order], key_out), 0, inside.size - 1)
        inside = inside[order[at]]
    return inside, desc


class Relocaliser:
    """Finds a pose for a frame from the map alone (optionally guided by a pose prior)."""

    def __init__(
        self,
        camera: PinholeCamera,
        candidates: int = 3,
        max_corners: int = 800,
        ratio: float = 0.8,
        ransac_px: float = 4.0,
        min_inliers: int = 15,
        corner_quality: float = 0.05,
    ) -> None:
        self.camera = camera
        self.candidates = candidates
        self.max_corners = max_corners
        self.ratio = ratio
        self.ransac_px = ransac_px
        self.min_inliers = min_inliers
        self.corner_quality = corner_quality
        self.orb = cv2.ORB.create(nfeatures=max_corners)

    def rank_keyframes(self, snap: MapSnapshot, gray: np.ndarray) -> np.ndarray:
        """Keyframe indices by thumbnail zero-mean SSD, best first."""
        small = thumbnail(gray)
        stack = np.array([kf.small for kf in snap.keyframes])
        ssd = np.sum((stack - small) ** 2, axis=(1, 2))
        return np.argsort(ssd, kind="stable")

    def estimate(
        self, snap: MapSnapshot, gray: np.ndarray, prior_cw: np.ndarray | None = None
    ) -> np.ndarray | None:
        """A camera-from-map pose for ``gray``, or None when nothing matches well enough."""
        corners = detect_corners(gray, self.max_corners, self.corner_quality, 5.0)
        kept, desc = upright_orb(self.orb, gray, corners)
        if kept.size < self.min_inliers:
            return None
        live_ideal = self.camera.ideal_from_raw(corners[kept])
        best: tuple[int, np.ndarray] | None = None
        for k in self.rank_keyframes(snap, gray)[: self.candidates]:
            found = self._from_keyframe(snap, int(k), desc, live_ideal, prior_cw)
            if found is not None and (best is None or found[0] > best[0]):
                best = found
        return None if best is None else best[1]

    def _from_keyframe(
        self,
        snap: MapSnapshot,
        k: int,
        desc: np.ndarray,
        live_ideal: np.ndarray,
        prior_cw: np.ndarray | None,
    ) -> tuple[int, np.ndarray] | None:
        kf = snap.keyframes[k]
        if kf.reloc_desc.shape[0] < self.min_inliers:
            return None
        dist, nidx = cv2.batchDistance(
            desc, kf.reloc_desc, cv2.CV_32S, normType=cv2.NORM_HAMMING, K=2
        )
        good = dist[:, 0] < self.ratio * np.maximum(dist[:, 1], 1.0)
        good &= dist[:, 0] < 64
        if int(good.sum()) < self.min_inliers:
            return None
        ids = kf.reloc_ids[nidx[good, 0].astype(np.intp)]
        where = np.searchsorted(snap.point_ids, ids)
        where = np.clip(where, 0, max(snap.n_points - 1, 0))
        alive = snap.point_ids[where] == ids
        obj = snap.points[where[alive]]
        img = live_ideal[good][alive]
        if obj.shape[0] < self.min_inliers:
            return None
        k_mat = self.camera.k_matrix
        ok, rvec, tvec, inliers = cv2.solvePnPRansac(
            obj,
            img,
            k_mat,
            None,
            iterationsCount=300,
            reprojectionError=self.ransac_px,
            confidence=0.995,
            flags=cv2.SOLVEPNP_AP3P,
        )
        if not ok or inliers is None or len(inliers) < self.min_inliers:
            return None
        inl = inliers.reshape(-1)
        pose = self._refine(obj[inl], img[inl], rvec, tvec, prior_cw)
        return len(inl), pose

    def _refine(
        self,
        obj: np.ndarray,
        img: np.ndarray,
        rvec: np.ndarray,
        tvec: np.ndarray,
        prior_cw: np.ndarray | None,
    ) -> np.ndarray:
        k_mat = self.camera.k_matrix
        poses = [_pose(rvec, tvec)]
        try:
            n, rvecs, tvecs, errs = cv2.solvePnPGeneric(
                obj, img, k_mat, None, flags=cv2.SOLVEPNP_IPPE
            )
            errors = [float(e) for e in np.asarray(errs).reshape(-1)] if n else []
            poses = [_pose(r, t) for r, t in zip(rvecs, tvecs, strict=True)] or poses
        except cv2.error:
            errors = []
        if prior_cw is None or len(poses) == 1:
            if errors:
                return poses[int(np.argmin(errors))]
            return poses[0]
        depth = max(float(np.median(obj @ prior_cw[2, :3] + prior_cw[2, 3])), 1e-6)

        def distance(p: np.ndarray) -> float:
            move = float(np.linalg.norm(camera_centre(p) - camera_centre(prior_cw))) / depth
            return move + rotation_angle(p[:3, :3] @ prior_cw[:3, :3].T)

        return min(poses, key=distance)


def _pose(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3))[0]
    pose[:3, 3] = np.asarray(tvec, dtype=np.float64).reshape(3)
    return pose
