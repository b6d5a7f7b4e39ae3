"""Two-view map initialisation from a small exploratory motion over a planar scene.

Corners of the first frame are followed by pyramidal LK (with a forward–backward check); once
the rotation-compensated disparity is large enough, a MAGSAC homography is decomposed, the
solution is chosen by visibility, agreement with the arm's known motion and reprojection error,
the points are triangulated and the two keyframes bundle-adjusted. Every gate is in config.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from wheelarm.config import PtamConfig
from wheelarm.geometry import invert, make_pose
from wheelarm.vision.camera import PinholeCamera
from wheelarm.vision.ptam.bundle import BundleProblem, bundle_adjust
from wheelarm.vision.ptam.corners import detect_corners
from wheelarm.vision.ptam.lie import rotation_angle
from wheelarm.vision.ptam.triangulation import triangulate


@dataclass(frozen=True)
class TwoViews:
    """The reference frame and the frame an initialisation attempt pairs it with."""

    image0: np.ndarray
    image1: np.ndarray
    stamp0_s: float
    stamp1_s: float
    prior0: np.ndarray | None  # camera-to-base poses from the arm (metric), if known
    prior1: np.ndarray | None


@dataclass(frozen=True)
class InitialMap:
    """Two keyframes (the first at the map origin) and the points seen in both."""

    pose1_cw: np.ndarray
    points: np.ndarray  # (N, 3) map frame = first camera frame
    px0: np.ndarray  # (N, 2) ideal pixels in the first frame
    px1: np.ndarray  # (N, 2) ideal pixels in the second frame
    views: TwoViews
    units_per_m: float | None
    rms_px: float
    parallax_deg: float


@dataclass(frozen=True)
class InitAttempt:
    """Everything one initialisation attempt needs, copied out of the per-frame state."""

    px0: np.ndarray  # (N, 2) ideal pixels of the tracked corners in the reference frame
    px1: np.ndarray  # (N, 2) and in this frame
    rel: np.ndarray | None  # reference camera → this camera from the arm (metric), if known
    views: TwoViews
    tracked: int
    started: int
    disparity_px: float


@dataclass(frozen=True)
class InitStatus:
    """Progress of the initialisation, for logs and the GUI."""

    tracked: int
    started: int
    disparity_px: float
    message: str


@dataclass(frozen=True)
class _Candidate:
    rot: np.ndarray
    trans: np.ndarray  # for a plane at unit distance
    normal: np.ndarray
    error_px: float
    prior_cost: float


class Initializer:
    """Feeds frames until two views give an acceptable map.

    ``feed`` is the per-frame part (corner tracking, a few ms): it returns an `InitAttempt`
    once the motion is large enough; ``attempt`` (homography, decomposition, triangulation,
    two-view bundle adjustment) turns it into a map or None and may run in another thread.
    """

    def __init__(self, camera: PinholeCamera, cfg: PtamConfig) -> None:
        self.camera = camera
        self.cfg = cfg
        self.window = (cfg.lk_window_px, cfg.lk_window_px)
        self.criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01)
        self.status = InitStatus(0, 0, 0.0, "waiting for the first frame")
        self._ref: np.ndarray | None = None
        self.reset()

    def reset(self) -> None:
        self._ref = None
        self._ref_px = np.zeros((0, 2), np.float32)
        self._cur_px = np.zeros((0, 2), np.float32)
        self._prev: np.ndarray | None = None
        self._ref_stamp = 0.0
        self._ref_prior: np.ndarray | None = None
        self.status = InitStatus(0, 0, 0.0, "waiting for the first frame")

    def _start(self, gray: np.ndarray, stamp_s: float, prior: np.ndarray | None) -> None:
        cfg = self.cfg
        pts = detect_corners(gray, cfg.init_corners, cfg.corner_quality, cfg.init_corner_spacing_px)
        self._ref = gray.copy()
        self._prev = self._ref
        self._ref_px = pts.astype(np.float32)
        self._cur_px = self._ref_px.copy()
        self._ref_stamp = stamp_s
        self._ref_prior = None if prior is None else prior.copy()
        self.status = InitStatus(len(pts), len(pts), 0.0, "reference frame taken; move the camera")

    def feed(
        self, gray: np.ndarray, stamp_s: float, prior: np.ndarray | None = None
    ) -> InitAttempt | None:
        """Track the reference corners into ``gray``; an attempt once the motion is enough.

        ``prior`` is the camera-to-base pose from forward kinematics (metric) at ``stamp_s``.
        """
        # A reference without the arm's pose could never give the map its metric units: the
        # first frame that has one (the arm's first report can come after the first frame)
        # becomes the reference instead.
        no_prior_yet = self._ref_prior is None and prior is not None
        if self._ref is None or self._prev is None or self._ref_px.shape[0] == 0 or no_prior_yet:
            self._start(gray, stamp_s, prior)
            return None
        fwd, st1, _ = cv2.calcOpticalFlowPyrLK(
            self._prev,
            gray,
            self._cur_px,
            None,
            winSize=self.window,
            maxLevel=3,
            criteria=self.criteria,
        )
        back, st2, _ = cv2.calcOpticalFlowPyrLK(
            gray, self._prev, fwd, None, winSize=self.window, maxLevel=3, criteria=self.criteria
        )
        fb = np.linalg.norm(back.reshape(-1, 2) - self._cur_px.reshape(-1, 2), axis=1)
        fwd = fwd.reshape(-1, 2)
        keep = (st1.reshape(-1) == 1) & (st2.reshape(-1) == 1) & (fb < self.cfg.init_fb_max_px)
        keep &= self.camera.in_image(fwd, 2.0)
        self._ref_px = self._ref_px[keep]
        self._cur_px = fwd[keep].astype(np.float32)
        self._prev = gray.copy()
        started = self.status.started
        if self._cur_px.shape[0] < max(self.cfg.init_min_inliers, started // 3):
            # Too much of the view is gone: begin again from this frame.
            self._start(gray, stamp_s, prior)
            return None
        px0 = self.camera.ideal_from_raw(self._ref_px)
        px1 = self.camera.ideal_from_raw(self._cur_px)
        rel = None
        if prior is not None and self._ref_prior is not None:
            rel = invert(prior) @ self._ref_prior  # maps first-camera points into this camera
        disparity = self._disparity(px0, px1, None if rel is None else rel[:3, :3])
        self.status = InitStatus(len(px1), started, disparity, "tracking; move the camera")
        if disparity < self.cfg.init_min_disparity_px:
            return None
        return InitAttempt(
            px0=px0,
            px1=px1,
            rel=rel,
            views=TwoViews(
                image0=self._ref,
                image1=self._prev,
                stamp0_s=self._ref_stamp,
                stamp1_s=stamp_s,
                prior0=self._ref_prior,
                prior1=None if prior is None else prior.copy(),
            ),
            tracked=len(px1),
            started=started,
            disparity_px=disparity,
        )

    def attempt(self, pending: InitAttempt) -> InitialMap | None:
        """The first map from ``pending`` once every gate passes (the reason in ``status``)."""
        result, message = self._attempt(pending.px0, pending.px1, pending.rel)
        self.status = InitStatus(pending.tracked, pending.started, pending.disparity_px, message)
        if result is None:
            return None
        return InitialMap(
            pose1_cw=result[0],
            points=result[1],
            px0=result[2],
            px1=result[3],
            views=pending.views,
            units_per_m=result[4],
            rms_px=result[5],
            parallax_deg=result[6],
        )

    def _disparity(self, px0: np.ndarray, px1: np.ndarray, rot: np.ndarray | None) -> float:
        if rot is None:
            return float(np.median(np.linalg.norm(px1 - px0, axis=1)))
        k = self.camera.k_matrix
        h = k @ rot @ np.linalg.inv(k)
        q = np.column_stack((px0, np.ones(len(px0)))) @ h.T
        return float(np.median(np.linalg.norm(px1 - q[:, :2] / q[:, 2:3], axis=1)))

    def _attempt(
        self, px0: np.ndarray, px1: np.ndarray, rel: np.ndarray | None
    ) -> tuple[
        tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float | None, float, float] | None,
        str,
    ]:
        cfg = self.cfg
        h, mask = cv2.findHomography(
            px0, px1, cv2.USAC_MAGSAC, cfg.init_ransac_px, maxIters=1000, confidence=0.999
        )
        if h is None or mask is None:
            return None, "no homography"
        inl = mask.reshape(-1).astype(bool)
        n_in = int(inl.sum())
        if n_in < cfg.init_min_inliers or n_in < cfg.init_min_inlier_ratio * len(inl):
            return None, f"too few homography inliers ({n_in}/{len(inl)})"
        px0, px1 = px0[inl], px1[inl]
        candidates = self._candidates(h, px0, px1, rel)
        if not candidates:
            return None, "no decomposition puts the points in front of both views"
        if rel is not None:
            best = min(candidates, key=lambda c: c.prior_cost)
            rot_err = math.degrees(rotation_angle(best.rot @ rel[:3, :3].T))
            dir_err = _direction_error_deg(best.trans, rel[:3, 3])
            if rot_err > cfg.init_max_prior_rotation_deg or (
                dir_err is not None and dir_err > cfg.init_max_prior_direction_deg
            ):
                return None, f"motion disagrees with the arm (rot {rot_err:.1f}°, dir {dir_err}°)"
        else:
            ordered = sorted(candidates, key=lambda c: c.error_px)
            best = ordered[0]
            if len(ordered) > 1 and ordered[1].error_px < 1.2 * best.error_px + 0.05:
                # Planar two-fold ambiguity: prefer the wall facing the camera.
                best = max(ordered[:2], key=lambda c: c.normal[2])
        rays0 = self.camera.rays(px0)
        dist = cfg.init_depth / float(np.mean(1.0 / (rays0 @ best.normal)))
        pose1 = make_pose(best.rot, best.trans * dist)
        points, good, parallax = self._triangulate(pose1, px0, px1)
        if int(good.sum()) < cfg.init_min_inliers:
            return None, f"too few triangulated points ({int(good.sum())})"
        if parallax < cfg.init_min_parallax_deg:
            return None, f"parallax too small ({parallax:.2f}°)"
        points, px0, px1 = points[good], px0[good], px1[good]
        n = points.shape[0]
        problem = BundleProblem(
            poses_cw=np.array([np.eye(4), pose1]),
            points=points,
            obs_cam=np.concatenate((np.zeros(n, int), np.ones(n, int))),
            obs_pt=np.concatenate((np.arange(n), np.arange(n))),
            obs_px=np.vstack((px0, px1)),
            fixed=np.array([True, False]),
        )
        cam = self.camera
        ba = bundle_adjust(
            problem, (cam.fx, cam.fy, cam.cx, cam.cy), cfg.ba_iterations, cfg.ba_huber_px
        )
        keep = (ba.residual_px[:n] < cfg.inlier_px) & (ba.residual_px[n:] < cfg.inlier_px)
        if int(keep.sum()) < cfg.init_min_inliers:
            return None, "too few points survive bundle adjustment"
        rms = float(
            np.sqrt(
                np.mean(np.concatenate((ba.residual_px[:n][keep], ba.residual_px[n:][keep])) ** 2)
            )
        )
        if rms > cfg.init_max_rms_px:
            return None, f"reprojection error too large ({rms:.2f} px)"
        pts = ba.points[keep]
        pose1 = ba.poses_cw[1].copy()
        # Bundle adjustment leaves the scale free; restore the configured mean depth.
        s = cfg.init_depth / float(np.mean(pts[:, 2]))
        pts = pts * s
        pose1[:3, 3] *= s
        units = None
        if rel is not None and float(np.linalg.norm(rel[:3, 3])) > 1e-4:
            units = float(np.linalg.norm(pose1[:3, 3]) / np.linalg.norm(rel[:3, 3]))
        return (pose1, pts, px0[keep], px1[keep], units, rms, parallax), "initialised"

    def _candidates(
        self, h: np.ndarray, px0: np.ndarray, px1: np.ndarray, rel: np.ndarray | None
    ) -> list[_Candidate]:
        k = self.camera.k_matrix
        _, rots, trans, normals = cv2.decomposeHomographyMat(h, k)
        rays0 = self.camera.rays(px0)
        out = []
        for rot, t, n in zip(rots, trans, normals, strict=True):
            t = t.reshape(3)
            n = n.reshape(3)
            along = rays0 @ n
            if np.mean(along > 0) < 0.9:
                continue
            x0 = rays0 / np.where(along > 1e-9, along, 1e-9)[:, None]
            x1 = x0 @ rot.T + t
            if np.mean(x1[:, 2] > 0) < 0.9:
                continue
            proj, _ = self.camera.project_ideal(x1)
            err = float(np.median(np.linalg.norm(proj - px1, axis=1)))
            cost = 0.0
            if rel is not None:
                cost = rotation_angle(rot @ rel[:3, :3].T)
                dir_err = _direction_error_deg(t, rel[:3, 3])
                cost += 0.0 if dir_err is None else math.radians(dir_err)
            out.append(_Candidate(rot, t, n, err, cost))
        return out

    def _triangulate(
        self, pose1: np.ndarray, px0: np.ndarray, px1: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, float]:
        tri = triangulate(self.camera, np.eye(4), pose1, px0, px1)
        good = tri.good(self.cfg.inlier_px)
        parallax = float(np.median(tri.parallax_deg[good])) if good.any() else 0.0
        return tri.points, good, parallax


def _direction_error_deg(t: np.ndarray, t_prior: np.ndarray) -> float | None:
    """Angle between translation directions, None when the prior barely moved."""
    norm_p = float(np.linalg.norm(t_prior))
    norm_t = float(np.linalg.norm(t))
    if norm_p < 2e-3 or norm_t < 1e-12:
        return None
    cos = float(t @ t_prior) / (norm_p * norm_t)
    return math.degrees(math.acos(max(-1.0, min(1.0, cos))))
