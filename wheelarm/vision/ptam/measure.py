"""Measuring map points in an image: keyframes warped through the map plane, then pyramidal LK.

Like PTAM's warped patches, the reference keyframe is brought into the predicted view first
(one `cv2.warpPerspective` per reference, exact for points on the dominant plane), so the
translation-only LK only has to absorb the prediction error, not scale or perspective.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from wheelarm.geometry import invert
from wheelarm.vision.camera import PinholeCamera
from wheelarm.vision.ptam.lie import camera_centre
from wheelarm.vision.ptam.map import MapSnapshot


@dataclass(frozen=True)
class Measurements:
    """Of the requested points, which were attempted (visible in a reference) and where found."""

    index: np.ndarray  # (n,) indices into the snapshot's points that were attempted
    raw_px: np.ndarray  # (n, 2) measured raw pixels (meaningless where not ``ok``)
    ok: np.ndarray  # (n,) bool, LK converged with a small patch error


def plane_homography(
    camera: PinholeCamera,
    src_cw: np.ndarray,
    dst_cw: np.ndarray,
    plane_n: np.ndarray,
    plane_d: float,
) -> np.ndarray:
    """Pixel homography src → dst induced by the map plane n·X = d (ideal pixels)."""
    rel = dst_cw @ invert(src_cw)
    n_src = src_cw[:3, :3] @ plane_n
    d_src = plane_d + float(n_src @ src_cw[:3, 3])
    if abs(d_src) < 1e-9:
        d_src = 1e-9
    h = rel[:3, :3] + np.outer(rel[:3, 3], n_src) / d_src
    k = camera.k_matrix
    return k @ h @ np.linalg.inv(k)


def apply_homography(h: np.ndarray, px: np.ndarray) -> np.ndarray:
    q = px @ h[:, :2].T + h[:, 2]
    w = np.where(np.abs(q[:, 2]) > 1e-12, q[:, 2], 1e-12)
    return q[:, :2] / w[:, None]


def reference_order(snap: MapSnapshot, pose_cw: np.ndarray) -> np.ndarray:
    """Keyframe indices, most similar viewpoint first (baseline over depth plus view angle)."""
    centres = snap.keyframe_centres()
    c = camera_centre(pose_cw)
    depth = max(abs(float(snap.plane_n @ c) - snap.plane_d), 1e-6)
    dist = np.linalg.norm(centres - c, axis=1) / depth
    rots = np.array([kf.pose_cw[:3, :3] for kf in snap.keyframes])
    cos = (np.einsum("kij,ij->k", rots, pose_cw[:3, :3]) - 1.0) / 2.0
    angle = np.arccos(np.clip(cos, -1.0, 1.0))
    return np.argsort(dist + angle, kind="stable")


def distortion(h: np.ndarray, width: int, height: int) -> float:
    """How far ``h`` is from a translation locally: the largest entry of J − I, J its Jacobian,
    over the image's corners (a homography's Jacobian is most extreme at the border)."""
    h = h / h[2, 2]
    corners = np.array([[0.0, 0.0], [width, 0.0], [0.0, height], [width, height]])
    w = corners @ h[2, :2] + 1.0
    mapped = (corners @ h[:2, :2].T + h[:2, 2]) / w[:, None]
    # J = (A − f(p)·gᵀ) / (g·p + 1) for h = [[A, t], [gᵀ, 1]].
    jac = (h[None, :2, :2] - mapped[:, :, None] * h[None, None, 2, :2]) / w[:, None, None]
    return float(np.max(np.abs(jac - np.eye(2))))


@dataclass(frozen=True)
class _Warp:
    """A reference keyframe warped into some view."""

    image: np.ndarray  # the keyframe's image it came from
    homography: np.ndarray  # keyframe raw pixels → warped pixels
    warped: np.ndarray


class PointMeasurer:
    """Finds projected map points in a new image around their predicted positions.

    A reference keyframe that would cover fewer than ``min_ref_points`` of the points is
    skipped: warping a whole keyframe and building both LK pyramids for a handful of points
    costs as much as a full pass (those points are then not attempted).

    With ``reuse_distortion`` > 0 a reference's warp is kept and used again while the warp the
    new view needs differs from it by about a translation: LK finds the translation, and a
    patch distorted by less than this (J − I, per axis) looks the same.
    """

    def __init__(
        self,
        camera: PinholeCamera,
        window_px: int,
        levels: int,
        max_error: float,
        max_refs: int = 2,
        min_ref_points: int = 1,
        reuse_distortion: float = 0.0,
    ) -> None:
        self.camera = camera
        self.window = (window_px, window_px)
        self.levels = levels
        self.max_error = max_error
        self.max_refs = max_refs
        self.min_ref_points = min_ref_points
        self.criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 0.03)
        self.reuse_distortion = reuse_distortion
        self._warps: dict[int, _Warp] = {}

    def measure(
        self,
        snap: MapSnapshot,
        target: np.ndarray,
        pose_cw: np.ndarray,
        index: np.ndarray,
        levels: int | None = None,
        exclude_kf: int | None = None,
    ) -> Measurements:
        """Measure ``snap.points[index]`` in the grey image ``target`` predicted at ``pose_cw``."""
        cam = self.camera
        levels = self.levels if levels is None else levels
        pts = snap.points[index]
        pred_ideal, z = cam.project_ideal(pts @ pose_cw[:3, :3].T + pose_cw[:3, 3])
        pred_raw = cam.raw_from_ideal(pred_ideal)
        margin = self.window[0] / 2.0
        remaining = np.flatnonzero((z > 1e-6) & cam.in_image(pred_raw, margin))
        out_idx: list[np.ndarray] = []
        out_px: list[np.ndarray] = []
        out_ok: list[np.ndarray] = []
        refs = [int(r) for r in reference_order(snap, pose_cw) if r != exclude_kf]
        for r in refs[: self.max_refs]:
            if remaining.size == 0:
                break
            kf = snap.keyframes[r]
            pk = pts[remaining] @ kf.pose_cw[:3, :3].T + kf.pose_cw[:3, 3]
            ref_ideal, zk = cam.project_ideal(pk)
            ref_raw = cam.raw_from_ideal(ref_ideal)
            covered = (zk > 1e-6) & cam.in_image(ref_raw, margin)
            sel = remaining[covered]
            if sel.size < max(self.min_ref_points, 1):
                continue  # a later reference may still cover them
            remaining = remaining[~covered]
            h = plane_homography(cam, kf.pose_cw, pose_cw, snap.plane_n, snap.plane_d)
            warp = self._warp(kf.id, kf.image, h)
            src = apply_homography(warp.homography, ref_raw[covered]).astype(np.float32)
            guess = pred_raw[sel].astype(np.float32)
            found, status, err = cv2.calcOpticalFlowPyrLK(
                warp.warped,
                target,
                src.reshape(-1, 1, 2),
                guess.reshape(-1, 1, 2).copy(),
                winSize=self.window,
                maxLevel=levels,
                criteria=self.criteria,
                flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
            )
            found = found.reshape(-1, 2).astype(np.float64)
            ok = (status.reshape(-1) == 1) & (err.reshape(-1) < self.max_error)
            ok &= cam.in_image(found, 0.0)
            out_idx.append(index[sel])
            out_px.append(found)
            out_ok.append(ok)
        if not out_idx:
            return Measurements(np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros(0, bool))
        return Measurements(np.concatenate(out_idx), np.vstack(out_px), np.concatenate(out_ok))

    def _warp(self, keyframe_id: int, image: np.ndarray, h: np.ndarray) -> _Warp:
        """Keyframe ``image`` warped by about ``h``: the kept warp when it is close enough."""
        kept = self._warps.get(keyframe_id)
        if kept is not None and kept.image is image:
            change = h @ np.linalg.inv(kept.homography)
            if distortion(change, self.camera.width, self.camera.height) <= self.reuse_distortion:
                return kept
        warped = cv2.warpPerspective(
            image, h, (self.camera.width, self.camera.height), flags=cv2.INTER_LINEAR
        )
        warp = _Warp(image, h, warped)
        if self.reuse_distortion > 0:
            self._warps.pop(keyframe_id, None)  # re-inserted last: the oldest go first
            self._warps[keyframe_id] = warp
            while len(self._warps) > self.max_refs:
                del self._warps[next(iter(self._warps))]
        return warp
