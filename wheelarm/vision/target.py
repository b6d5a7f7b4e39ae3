"""The metric target: the map points in the tracked ROI, their plane and the surface at the
touched pixel, scaled by λ."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from wheelarm.config import CameraModelConfig, VisionConfig
from wheelarm.geometry import cyclic_next
from wheelarm.vision.camera import project_points, undistort_pixels
from wheelarm.vision.panel_layers import Layer, surface_layer
from wheelarm.vision.plane_fit import Plane, fit_plane, intersect_ray, plane_point_sigma

# ROI growth steps (relative side) when too few map points fall inside the tracked ROI: the
# button is flat on a panel, so points around it lie on the same plane.
_ROI_GROWTH = (1.0, 1.5, 2.0, 3.0, 4.5)
# The surface right under the target counts when it holds this many points; it replaces the
# ROI plane's offset when it differs by more than this many standard deviations.
_LAYER_MIN_POINTS = 3
_LAYER_SIGNIFICANCE = 3.0


@dataclass(frozen=True)
class TargetEstimate:
    """The target in the camera frame (metres) with the panel normal towards the camera."""

    position_cam_m: np.ndarray
    normal_cam: np.ndarray
    uncertainty_m: float
    n_points: int
    stamp_s: float
    pixel: tuple[float, float] = (math.nan, math.nan)
    plane_distance_m: float = math.nan  # perpendicular camera-to-panel distance
    layer_points: int = 0  # map points on the surface right at the target (0: none near)


def points_in_polygon(pixels: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Mask of (N, 2) pixels inside a convex polygon (M, 2), either winding."""
    poly = np.asarray(polygon, dtype=float).reshape(-1, 2)
    edges = cyclic_next(poly) - poly
    rel = pixels[:, None, :] - poly[None, :, :]
    cross = edges[None, :, 0] * rel[:, :, 1] - edges[None, :, 1] * rel[:, :, 0]
    return np.all(cross >= 0, axis=1) | np.all(cross <= 0, axis=1)


def _combine(
    plane_offset: float, plane_sigma: float, layer: Layer, tol: float
) -> tuple[float, float]:
    """Offset of the surface at the target from the ROI plane and the layer right there.

    A layer that differs significantly is a step (a cap proud of its plate) and wins; else both
    measure the same surface and are averaged by their precision.
    """
    floor = 1e-9 * max(tol, 1e-12)
    s_plane, s_layer = max(plane_sigma, floor), max(layer.sigma, floor)
    if abs(layer.offset - plane_offset) > _LAYER_SIGNIFICANCE * math.hypot(s_plane, s_layer):
        return layer.offset, math.hypot(s_layer, plane_sigma)
    w_plane, w_layer = s_plane**-2, s_layer**-2
    offset = (w_plane * plane_offset + w_layer * layer.offset) / (w_plane + w_layer)
    return offset, (w_plane + w_layer) ** -0.5


class TargetEstimator:
    """Metric target from map points (camera frame, map units), tracked pixel, ROI and λ."""

    def __init__(self, camera_model: CameraModelConfig, vision: VisionConfig) -> None:
        self._camera = camera_model
        self._vision = vision
        self._rng = np.random.default_rng(0)

    def select_points(
        self, points_cam: np.ndarray, roi_corners_px: np.ndarray
    ) -> tuple[np.ndarray, float]:
        """Mask of the points used for the plane: inside the ROI, grown until there are enough.

        Returns the mask and the ROI growth factor that was needed.
        """
        pts = np.asarray(points_cam, dtype=float).reshape(-1, 3)
        ahead = pts[:, 2] > 1e-6
        pix = project_points(pts, self._camera)
        corners = np.asarray(roi_corners_px, dtype=float).reshape(-1, 2)
        centre = corners.mean(axis=0)
        mask = np.zeros(len(pts), dtype=bool)
        growth = _ROI_GROWTH[0]
        for growth in _ROI_GROWTH:
            mask[:] = False
            polygon = centre + (corners - centre) * growth
            # Only points in the polygon's bounding box can be inside it (most of the map is not).
            lo, hi = polygon.min(axis=0), polygon.max(axis=0)
            boxed = np.flatnonzero(ahead & np.all((pix >= lo) & (pix <= hi), axis=1))
            mask[boxed[points_in_polygon(pix[boxed], polygon)]] = True
            if mask.sum() >= self._vision.min_plane_points:
                break
        return mask, growth

    def estimate(
        self,
        points_cam: np.ndarray,
        pixel: tuple[float, float],
        roi_corners_px: np.ndarray,
        scale: float,
        stamp_s: float,
        scale_sigma: float | None = None,
        local_points_cam: np.ndarray | None = None,
    ) -> TargetEstimate | None:
        """The target (metric, camera frame) or None when the plane cannot be fitted.

        ``points_cam`` are map points in the camera frame in map units, ``scale`` is λ (map units
        per metre), ``pixel`` the tracked target in the distorted image. ``local_points_cam``
        (e.g. triangulated target keypoints, same frame and units) join the map points in
        finding the surface right under the target.
        """
        if not (math.isfinite(scale) and scale > 0):
            return None
        pts = np.asarray(points_cam, dtype=float).reshape(-1, 3)
        mask, _ = self.select_points(pts, roi_corners_px)
        if mask.sum() < self._vision.min_plane_points:
            return None
        chosen = pts[mask]
        threshold = self._vision.plane_inlier_rel * float(np.median(chosen[:, 2]))
        plane = fit_plane(chosen, threshold, rng=self._rng)
        if plane is None or plane.inliers.sum() < max(3, self._vision.min_plane_points // 2):
            return None
        xy = undistort_pixels(np.array([pixel]), self._camera)[0]
        hit = intersect_ray(plane, (float(xy[0]), float(xy[1])))
        if hit is None:
            return None
        offset_sigma = plane_point_sigma(plane, hit)
        surface_pts = pts
        if local_points_cam is not None and len(local_points_cam):
            surface_pts = np.vstack([pts, np.asarray(local_points_cam, dtype=float).reshape(-1, 3)])
        layer = self._layer(surface_pts, plane, hit, threshold)
        if layer is not None:
            offset, offset_sigma = _combine(plane.offset, offset_sigma, layer, threshold)
            surface = intersect_ray(replace(plane, offset=offset), (float(xy[0]), float(xy[1])))
            if surface is not None:
                hit = surface
        ray = hit / np.linalg.norm(hit)
        # Offset error along the normal becomes error along the ray divided by the cosine.
        along_ray = offset_sigma / max(abs(float(plane.normal @ ray)), 1e-3)
        rel_scale = (scale_sigma / scale) if scale_sigma is not None else 0.0
        position_m = hit / scale
        uncertainty_m = math.hypot(along_ray / scale, rel_scale * float(np.linalg.norm(position_m)))
        return TargetEstimate(
            position_cam_m=position_m,
            normal_cam=plane.normal.copy(),
            uncertainty_m=uncertainty_m,
            n_points=int(plane.inliers.sum()),
            stamp_s=stamp_s,
            pixel=(float(pixel[0]), float(pixel[1])),
            plane_distance_m=plane.offset / scale,
            layer_points=0 if layer is None else layer.n_points,
        )

    def _layer(self, pts: np.ndarray, plane: Plane, hit: np.ndarray, tol: float) -> Layer | None:
        if self._vision.layer_radius_px <= 0:
            return None
        radius = self._vision.layer_radius_px * float(hit[2]) / self._camera.fx
        layer = surface_layer(pts[pts[:, 2] > 0], plane.normal, hit, radius, tol)
        if layer is None or layer.n_points < _LAYER_MIN_POINTS:
            return None
        return layer
