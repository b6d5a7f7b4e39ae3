"""The sonar footprint: where the echo comes from on the panel, and which of its layers."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from wheelarm.config import CameraModelConfig, VisionConfig
from wheelarm.geometry import invert
from wheelarm.kinematics import ArmModel
from wheelarm.vision.camera import project_points
from wheelarm.vision.lk_corners import TrackedCorners
from wheelarm.vision.panel_layers import PanelLayers, layer_at, panel_layers, surface_layer

# The sonar footprint whose map points define the surface the echo came from (m), grown in
# these steps until it holds enough points (a sparse map has few right at the foot).
_FOOT_RADIUS_M = 0.012
_FOOT_GROWTH = (1.0, 1.5, 2.0, 3.0, 4.0)
# Footprint corners are precise: layers this far apart (fraction of the depth) are told apart.
_FOOTPRINT_TOL_REL = 0.004
_FOOTPRINT_MIN_POINTS = 3
# Corners are wanted within this many footprint radii of where the echo comes from.
_FOOTPRINT_WINDOW = 2.5


def beam_foot(
    normal: np.ndarray, offset: float, origin: np.ndarray, axis: np.ndarray, half_cone_rad: float
) -> np.ndarray | None:
    """Where the echo comes from: the nearest point of the plane n·X + offset = 0 (n towards
    the camera) inside the beam cone."""
    n_away = -normal
    cos_inc = float(np.clip(n_away @ axis, -1.0, 1.0))
    if cos_inc <= 0:
        return None
    incidence = math.acos(cos_inc)
    if incidence <= half_cone_rad:
        direction = n_away
    else:
        toward = n_away - axis * cos_inc
        toward /= max(float(np.linalg.norm(toward)), 1e-12)
        direction = axis * math.cos(half_cone_rad) + toward * math.sin(half_cone_rad)
    denom = float(normal @ direction)
    if abs(denom) < 1e-9:
        return None
    t = -(float(normal @ origin) + offset) / denom
    return origin + t * direction if t > 0 else None


@dataclass(frozen=True, eq=False)
class FootSurface:
    """The map points and panel layers in the camera frame (normal towards the camera), and
    the sonar footprint on the dominant layer, all in map units."""

    points_cam: np.ndarray
    layers: PanelLayers
    foot: np.ndarray


class SonarFootprint:
    """Where on the map's panel the sonar's echo comes from, for a camera pose in map units.

    The panel's layers are split once per map snapshot (the snapshot's points array is the
    key); ``units`` is the map's scale (map units per metre) the sonar mount is carried into.
    """

    def __init__(
        self, camera_model: CameraModelConfig, vision: VisionConfig, sonar_in_camera: np.ndarray
    ) -> None:
        self._camera = camera_model
        self._vision = vision
        self._sonar_in_camera = sonar_in_camera
        self._layer_cache: tuple[np.ndarray | None, PanelLayers | None] = (None, None)

    @classmethod
    def for_arm(
        cls, camera_model: CameraModelConfig, vision: VisionConfig, arm: ArmModel
    ) -> SonarFootprint:
        """The footprint of the arm's nominal sonar mount relative to its camera."""
        return cls(camera_model, vision, invert(arm.mounts["camera"]) @ arm.mounts["sonar"])

    def _layers(self, points_map: np.ndarray, points_cam: np.ndarray) -> PanelLayers | None:
        """The panel's layers in the map frame, computed once per map snapshot."""
        cached_points, cached = self._layer_cache
        if cached_points is points_map:
            return cached
        tol = self._vision.plane_inlier_rel * float(np.median(points_cam[:, 2]))
        layers = None
        if len(points_map) >= self._vision.min_plane_points:
            layers = panel_layers(points_map, tol)
        self._layer_cache = (points_map, layers)
        return layers

    def surface(
        self, points_map: np.ndarray, pose_cw: np.ndarray, units: float
    ) -> FootSurface | None:
        """The panel and the footprint on it for a camera at ``pose_cw``, or None (no map, no
        layers, or a beam that misses the panel)."""
        pts = points_map @ pose_cw[:3, :3].T + pose_cw[:3, 3]
        if len(pts) == 0:
            return None
        layers_map = self._layers(points_map, pts)
        if layers_map is None:
            return None
        normal = pose_cw[:3, :3] @ layers_map.normal
        offsets = layers_map.offsets - float(normal @ pose_cw[:3, 3])
        dominant = int(np.argmax(layers_map.counts))
        if offsets[dominant] < 0:
            normal, offsets = -normal, -offsets
        layers = replace(layers_map, normal=normal, offsets=offsets)
        origin = self._sonar_in_camera[:3, 3] * units
        axis = self._sonar_in_camera[:3, 2]
        half_cone = math.radians(self._vision.sonar_cone_deg) / 2
        foot = beam_foot(normal, float(offsets[dominant]), origin, axis, half_cone)
        return None if foot is None else FootSurface(pts, layers, foot)

    def corner_window(
        self, points_map: np.ndarray, pose_cw: np.ndarray, units: float
    ) -> tuple[tuple[float, float], float] | None:
        """The footprint's pixel and the half-side (px) of the square its corners are looked
        for in, or None without a footprint."""
        surface = self.surface(points_map, pose_cw, units)
        if surface is None:
            return None
        foot = surface.foot
        pix = project_points(foot[None], self._camera)[0]
        half_px = _FOOTPRINT_WINDOW * _FOOT_RADIUS_M * units * self._camera.fx
        half_px /= float(foot[2])
        return (float(pix[0]), float(pix[1])), half_px

    def echo(
        self, points_map: np.ndarray, pose_cw: np.ndarray, units: float, corners: TrackedCorners
    ) -> tuple[np.ndarray, float] | None:
        """(normal, camera-to-surface distance in map units) of the surface the echo came from.

        The panel has steps (wall, plate, caps) a few millimetres apart: the ``corners`` mapped
        around the footprint say which surface the echo came from; without them, the layer
        most nearby map points lie on.
        """
        surface = self.surface(points_map, pose_cw, units)
        if surface is None:
            return None
        pts, layers, foot = surface.points_cam, surface.layers, surface.foot
        local = corners.points()
        if len(local):
            local_cam = local @ pose_cw[:3, :3].T + pose_cw[:3, 3]
            tol = _FOOTPRINT_TOL_REL * float(foot[2])
            for growth in _FOOT_GROWTH[:3]:
                radius = _FOOT_RADIUS_M * growth * units
                layer = surface_layer(local_cam, layers.normal, foot, radius, tol)
                if layer is not None and layer.n_points >= _FOOTPRINT_MIN_POINTS:
                    return layers.normal, layer.offset
        for growth in _FOOT_GROWTH:
            k = layer_at(layers, pts, foot, _FOOT_RADIUS_M * growth * units)
            if k is not None:
                return layers.normal, float(layers.offsets[k])
        return None
