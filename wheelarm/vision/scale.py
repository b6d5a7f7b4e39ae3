"""Map scale from sonar: the maximum-likelihood λ of eq. 4, a gated estimator, map rescaling."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Literal

import numpy as np

from wheelarm.config import Config, VisionConfig
from wheelarm.drivers import RangeReading
from wheelarm.geometry import invert
from wheelarm.kinematics import ArmModel

Verdict = Literal["accepted", "status", "invalid", "incidence", "jump", "outlier"]

# Single-pair estimates need a few neighbours before "far from the median" means anything.
_MEDIAN_MIN_SAMPLES = 3
_HISTORY = 400


def estimate_scale(
    visual: np.ndarray | list[float],
    metric: np.ndarray | list[float],
    sigma_visual: float,
    sigma_metric: float,
) -> float:
    """Maximum-likelihood λ with visual ≈ λ·metric, both noisy (eq. 4; docs/design.md §10).

    ``visual`` and ``metric`` are paired samples (any shape, e.g. (n,) distances or (n, 3)
    displacements); ``sigma_visual`` is in map units, ``sigma_metric`` in metres.
    """
    x = np.asarray(visual, dtype=float).ravel()
    y = np.asarray(metric, dtype=float).ravel()
    if x.shape != y.shape or x.size == 0:
        raise ValueError(f"need equally many visual and metric samples (got {x.size}, {y.size})")
    if sigma_visual <= 0 or sigma_metric <= 0:
        raise ValueError("sigmas must be positive")
    s_xx = sigma_metric**2 * float(x @ x)
    s_yy = sigma_visual**2 * float(y @ y)
    s_xy = sigma_visual * sigma_metric * float(x @ y)
    if s_xy == 0.0:
        raise ValueError("visual and metric samples are uncorrelated; λ is undefined")
    # The original contract wrote sign(s_xy)·√…; the likelihood's maximum when s_xy < 0 needs
    # the root added too, so it always is (docs/design.md §10). The two algebraically equal
    # forms avoid cancellation on either side.
    diff = s_xx - s_yy
    root = math.sqrt(diff * diff + 4.0 * s_xy * s_xy)
    k = sigma_metric / sigma_visual
    if diff >= 0:
        return (diff + root) / (2.0 * k * s_xy)
    return 2.0 * s_xy / (k * (root - diff))


def scale_sigma(
    metric: np.ndarray, scale: float, sigma_visual: float, sigma_metric: float
) -> float:
    """Standard deviation of λ from the curvature of the profiled eq. 4 at its minimum."""
    y = np.asarray(metric, dtype=float).ravel()
    return math.sqrt((sigma_visual**2 + scale**2 * sigma_metric**2) / max(float(y @ y), 1e-300))


def rescale_points(points: np.ndarray, factor: float, fixpoint: np.ndarray) -> np.ndarray:
    """Scale (N, 3) map points by ``factor`` about ``fixpoint`` (map frame)."""
    fix = np.asarray(fixpoint, dtype=float)
    return (np.asarray(points, dtype=float) - fix) * factor + fix


def rescale_pose_cw(pose_cw: np.ndarray, factor: float, fixpoint: np.ndarray) -> np.ndarray:
    """Camera-from-map pose after the map was scaled by ``factor`` about ``fixpoint``.

    The camera centre moves with the map, so with the fixpoint at the current camera centre the
    pose does not change at all and tracking sees no jump.
    """
    pose_wc = invert(np.asarray(pose_cw, dtype=float))
    pose_wc[:3, 3] = rescale_points(pose_wc[:3, 3][None], factor, fixpoint)[0]
    return invert(pose_wc)


@dataclass(frozen=True)
class ScaleStatus:
    """What ``/api/status`` shows and the target estimator needs: λ (map units per metre)."""

    value: float | None
    samples: int
    sigma: float | None
    converged: bool

    @property
    def relative_sigma(self) -> float | None:
        if self.value is None or self.sigma is None:
            return None
        return self.sigma / abs(self.value)


@dataclass(frozen=True)
class _Pair:
    visual: float
    metric_m: float
    stamp_s: float


class ScaleEstimator:
    """λ from pairs of map-plane distance (map units) and sonar range (m), with gating.

    Each pair is the perpendicular distance from the camera centre to the map plane in map units
    (``x``) and the same distance in metres derived from the sonar reading (``y``), so
    ``x = λ·y``. The sonar sits at ``s`` (camera frame, metric, from ``robot.mounts``) and its echo
    comes from the nearest point of the plane inside its beam: the perpendicular foot when the
    plane normal lies inside the cone, else along the cone edge. For a plane the camera-to-plane
    distance is the sonar-to-plane distance plus ``n·s`` (n from camera towards the plane), so the
    metric mount offset never leaks into λ.

    Gates, in order: sensor status; geometry (plane behind, non-finite); oblique incidence above
    ``vision.max_incidence_deg``; range jumps (the sonar change disagrees with the map's change
    by more than ``vision.max_range_jump_m``); single-pair estimates farther than
    ``vision.scale_gate_rel`` from the median of recent ones (re-evaluated on every update, so an
    early outlier is dropped once the median is known).
    """

    def __init__(self, vision: VisionConfig, sonar_in_camera: np.ndarray) -> None:
        self._vision = vision
        pose = np.asarray(sonar_in_camera, dtype=float)
        self._sonar_pos_m = pose[:3, 3].copy()
        self._sonar_axis = pose[:3, 2] / np.linalg.norm(pose[:3, 2])
        self._half_cone_rad = math.radians(vision.sonar_cone_deg) / 2.0
        self._max_incidence_rad = math.radians(vision.max_incidence_deg)
        self._pairs: deque[_Pair] = deque(maxlen=_HISTORY)
        self._last: tuple[float, float] | None = None
        self._status = ScaleStatus(value=None, samples=0, sigma=None, converged=False)

    @classmethod
    def from_config(cls, config: Config) -> ScaleEstimator:
        """Estimator with the nominal sonar mount relative to the camera."""
        arm = ArmModel.from_config(config.robot)
        return cls(config.vision, invert(arm.mounts["camera"]) @ arm.mounts["sonar"])

    @property
    def status(self) -> ScaleStatus:
        return self._status

    @property
    def value(self) -> float | None:
        return self._status.value

    @property
    def samples(self) -> int:
        return self._status.samples

    @property
    def converged(self) -> bool:
        return self._status.converged

    def reset(self) -> None:
        """Forget everything (a new map was started)."""
        self._pairs.clear()
        self._last = None
        self._status = ScaleStatus(value=None, samples=0, sigma=None, converged=False)

    def map_rescaled(self, factor: float) -> None:
        """The map was multiplied by ``factor``: keep the stored visual distances consistent."""
        if not (math.isfinite(factor) and factor > 0):
            raise ValueError(f"rescale factor must be positive (got {factor})")
        self._pairs = deque(
            (_Pair(p.visual * factor, p.metric_m, p.stamp_s) for p in self._pairs),
            maxlen=_HISTORY,
        )
        if self._last is not None:
            self._last = (self._last[0] * factor, self._last[1])
        self._update()

    def metric_distance(self, range_m: float, normal_cam: np.ndarray) -> float | None:
        """Camera-centre-to-plane distance (m) implied by a sonar range, or None if oblique.

        ``normal_cam`` is the plane normal in the camera frame, either orientation.
        """
        n = self._towards_plane(np.asarray(normal_cam, dtype=float))
        if n is None:
            return None
        incidence = math.acos(float(np.clip(n @ self._sonar_axis, -1.0, 1.0)))
        if incidence > self._max_incidence_rad:
            return None
        sonar_to_plane_m = range_m * math.cos(max(0.0, incidence - self._half_cone_rad))
        return sonar_to_plane_m + float(n @ self._sonar_pos_m)

    def add(self, reading: RangeReading, normal_cam: np.ndarray, visual_distance: float) -> Verdict:
        """Offer one sonar reading with the map plane seen from the camera at that time.

        ``visual_distance`` is the perpendicular camera-centre-to-plane distance in map units.
        Returns why the pair was dropped, or ``"accepted"`` (it may still fall to the median
        gate later).
        """
        if reading.status != "ok" or reading.distance_m is None:
            return "status"
        n = self._towards_plane(np.asarray(normal_cam, dtype=float))
        if n is None or not (
            math.isfinite(visual_distance)
            and visual_distance > 0
            and math.isfinite(reading.distance_m)
        ):
            return "invalid"
        metric_m = self.metric_distance(reading.distance_m, n)
        if metric_m is None:
            return "incidence"
        if metric_m <= 0:
            return "invalid"
        last, self._last = self._last, (visual_distance, metric_m)
        if last is not None:
            ratio = self._status.value if self._status.value is not None else last[0] / last[1]
            predicted_change_m = (visual_distance - last[0]) / ratio
            if abs((metric_m - last[1]) - predicted_change_m) > self._vision.max_range_jump_m:
                return "jump"
        self._pairs.append(_Pair(visual_distance, metric_m, reading.stamp_s))
        self._update()
        return "accepted"

    def inliers(self) -> tuple[np.ndarray, np.ndarray]:
        """The (visual, metric) pairs the current λ is computed from."""
        if not self._pairs:
            return np.empty(0), np.empty(0)
        x = np.fromiter((p.visual for p in self._pairs), float, len(self._pairs))
        y = np.fromiter((p.metric_m for p in self._pairs), float, len(self._pairs))
        if x.size >= _MEDIAN_MIN_SAMPLES:
            single = x / y
            median = float(np.median(single))
            keep = np.abs(single / median - 1.0) <= self._vision.scale_gate_rel
            x, y = x[keep], y[keep]
        return x, y

    def _update(self) -> None:
        x, y = self.inliers()
        if x.size == 0:
            self._status = ScaleStatus(value=None, samples=0, sigma=None, converged=False)
            return
        sig_x, sig_y = self._vision.visual_sigma, self._vision.sonar_sigma_m
        value = estimate_scale(x, y, sig_x, sig_y)
        self._status = ScaleStatus(
            value=value,
            samples=int(x.size),
            sigma=scale_sigma(y, value, sig_x, sig_y),
            converged=x.size >= self._vision.scale_min_samples,
        )

    @staticmethod
    def _towards_plane(normal: np.ndarray) -> np.ndarray | None:
        norm = float(np.linalg.norm(normal))
        if normal.shape != (3,) or not math.isfinite(norm) or norm < 1e-12:
            return None
        n = normal / norm
        # The plane lies ahead of the camera, so the normal towards it has a positive z.
        return n if n[2] > 0 else -n
