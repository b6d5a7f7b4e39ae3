"""The 3D target: robust plane fit to map points (eq. 5), ray–plane intersection (eq. 6–7)."""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, replace

import cv2
import numpy as np

from wheelarm.config import CameraModelConfig, VisionConfig
from wheelarm.geometry import cyclic_next
from wheelarm.vision import cvcompat

# ROI growth steps (relative side) when too few map points fall inside the tracked ROI: the
# button is flat on a panel, so points around it lie on the same plane.
_ROI_GROWTH = (1.0, 1.5, 2.0, 3.0, 4.5)
_RANSAC_ITERATIONS = 64
# The surface right under the target counts when it holds this many points; it replaces the
# ROI plane's offset when it differs by more than this many standard deviations.
_LAYER_MIN_POINTS = 3
_LAYER_SIGNIFICANCE = 3.0
# LK forward-backward disagreement above which a tracked corner is dropped (px).
_FB_MAX_PX = 0.5
# Frame-to-frame motion LK is given room for around the corners (px); its 2-level pyramid
# reaches about this far anyway (the window's half-side times 1 + 2 + 4).
_LK_MARGIN_PX = 32
_LK_WINDOW_PX = 11


@dataclass(frozen=True)
class Plane:
    """A plane n·X + d = 0 with n a unit normal pointing towards the origin side (d > 0).

    ``rms`` is the inlier residual, ``inliers`` a mask over the fitted points; the centroid and
    scatter give the fit's own uncertainty.
    """

    normal: np.ndarray
    offset: float
    inliers: np.ndarray
    rms: float
    centroid: np.ndarray
    scatter: np.ndarray

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distances of (N, 3) points (positive on the origin's side)."""
        return np.asarray(points, dtype=float) @ self.normal + self.offset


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


def camera_matrix(model: CameraModelConfig) -> np.ndarray:
    return np.array([[model.fx, 0.0, model.cx], [0.0, model.fy, model.cy], [0.0, 0.0, 1.0]])


def undistort_pixels(pixels: np.ndarray, model: CameraModelConfig) -> np.ndarray:
    """Normalised image coordinates (N, 2) of distorted pixels under the nominal model."""
    pts = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
    if not any(model.dist):
        k = camera_matrix(model)
        flat = pts.reshape(-1, 2)
        return np.column_stack(((flat[:, 0] - k[0, 2]) / k[0, 0], (flat[:, 1] - k[1, 2]) / k[1, 1]))
    und = cvcompat.undistort_points(
        pts,
        camera_matrix(model),
        np.asarray(model.dist, dtype=np.float64),
        criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10),
    )
    return np.asarray(und, dtype=float).reshape(-1, 2)


def project_points(points_cam: np.ndarray, model: CameraModelConfig) -> np.ndarray:
    """Pixels (N, 2) of camera-frame points under the nominal model (eq. 1 plus distortion)."""
    pts = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
    if pts.shape[0] == 0:
        return np.empty((0, 2))
    z = pts[:, 2:3]
    xy = pts[:, :2] / np.where(np.abs(z) < 1e-12, 1e-12, z)
    k1, k2, p1, p2, k3 = model.dist
    if any(model.dist):
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        xy = np.column_stack((xd, yd))
    return np.column_stack((model.fx * xy[:, 0] + model.cx, model.fy * xy[:, 1] + model.cy))


def fit_plane_lsq(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Total least-squares plane through (N ≥ 3, 3) points via SVD: (unit normal, d)."""
    pts = np.asarray(points, dtype=float)
    centroid = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - centroid, full_matrices=False)
    normal = vt[-1]
    return normal, -float(normal @ centroid)


def fit_plane(
    points: np.ndarray,
    threshold: float,
    iterations: int = _RANSAC_ITERATIONS,
    rng: np.random.Generator | None = None,
) -> Plane | None:
    """Robust plane (eq. 5): RANSAC on point triples, then SVD least squares on the inliers.

    ``threshold`` is the inlier distance in the points' units. Returns None for fewer than three
    points or a degenerate (collinear) set. The normal is oriented towards the origin.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    n = pts.shape[0]
    if n < 3:
        return None
    rng = rng if rng is not None else np.random.default_rng(0)
    # All hypotheses at once: (K, 3) triples, their normals, and a (K, N) residual matrix.
    # Triples with a repeated index have a zero normal and drop out with the degenerate ones.
    triples = rng.integers(0, n, size=(iterations, 3))
    a, b, c = pts[triples[:, 0]], pts[triples[:, 1]], pts[triples[:, 2]]
    normals = np.cross(b - a, c - a)
    norms = np.linalg.norm(normals, axis=1)
    good = norms > 1e-12 * max(1.0, float(np.abs(pts).max()) ** 2)
    if not np.any(good):
        return None
    normals = normals[good] / norms[good, None]
    offsets = -np.einsum("ij,ij->i", normals, a[good])
    residuals = np.abs(pts @ normals.T + offsets)  # (N, K)
    inlier_sets = residuals <= threshold
    counts = inlier_sets.sum(axis=0)
    # Ties broken by the smaller summed truncated residual (MSAC-like).
    cost = np.minimum(residuals, threshold).sum(axis=0)
    best = int(np.lexsort((cost, -counts))[0])
    mask = inlier_sets[:, best]
    for _ in range(3):
        if mask.sum() < 3:
            return None
        normal, offset = fit_plane_lsq(pts[mask])
        new_mask = np.abs(pts @ normal + offset) <= threshold
        if np.array_equal(new_mask, mask):
            break
        mask = new_mask
    else:  # the last refit changed the inliers: fit those
        if mask.sum() < 3:
            return None
        normal, offset = fit_plane_lsq(pts[mask])
    if offset < 0:
        normal, offset = -normal, -offset
    inl = pts[mask]
    centroid = inl.mean(axis=0)
    res = inl @ normal + offset
    dev = inl - centroid
    return Plane(
        normal=normal,
        offset=offset,
        inliers=mask,
        rms=float(np.sqrt(np.mean(res * res))),
        centroid=centroid,
        scatter=dev.T @ dev,
    )


def intersect_ray(plane: Plane, normalised_xy: tuple[float, float]) -> np.ndarray | None:
    """Point where the ray through normalised image coordinates meets the plane (eq. 6–7).

    Z = −d / (a·x' + b·y' + c), X = x'·Z, Y = y'·Z. None when the ray misses (parallel or
    behind the camera).
    """
    ray = np.array([normalised_xy[0], normalised_xy[1], 1.0])
    denom = float(plane.normal @ ray)
    if abs(denom) < 1e-9:
        return None
    z = -plane.offset / denom
    if z <= 0:
        return None
    return ray * z


def plane_point_sigma(plane: Plane, point: np.ndarray) -> float:
    """1-σ error of the plane's offset at ``point`` (points' units), from the fit's covariance.

    For a total-least-squares plane with residual σ, the error along the normal at p is
    σ²·(1/n + (p − c)ᵀ S⁺ (p − c)) with c the centroid and S the in-plane scatter.
    """
    n_in = int(plane.inliers.sum())
    sigma = plane.rms * math.sqrt(n_in / max(n_in - 3, 1))
    lever = np.asarray(point, dtype=float) - plane.centroid
    lever -= (lever @ plane.normal) * plane.normal
    w, v = np.linalg.eigh(plane.scatter)
    proj = v[:, 1:].T @ lever  # the two largest eigenvalues span the plane
    tilt = float(np.sum(proj * proj / np.maximum(w[1:], 1e-300)))
    return sigma * math.sqrt(1.0 / n_in + tilt)


@dataclass(frozen=True)
class Layer:
    """A surface parallel to a fitted plane, n·X + offset = 0, from the points near a spot."""

    offset: float
    sigma: float
    n_points: int


def surface_layer(
    points: np.ndarray, normal: np.ndarray, anchor: np.ndarray, radius: float, tol: float
) -> Layer | None:
    """The surface layer at ``anchor``: a panel has steps (wall, plate, button caps) parallel
    to its plane, and the layer that matters is the one right there.

    Among the points within ``radius`` (measured in the plane) of ``anchor``, each point's
    offset along ``normal`` votes for the layers within ``tol`` of it, weighted by closeness;
    the best-supported layer is averaged. None when no point is near.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    n = np.asarray(normal, dtype=float)
    rel = pts - np.asarray(anchor, dtype=float)
    inplane = rel - np.outer(rel @ n, n)
    dist = np.linalg.norm(inplane, axis=1)
    near = dist <= radius
    if not near.any():
        return None
    offsets = -(pts[near] @ n)
    weights = np.exp(-((dist[near] / radius) ** 2))
    same = np.abs(offsets[:, None] - offsets[None, :]) <= tol
    support = same.astype(float) @ weights
    members = same[int(np.argmax(support))]
    w = weights[members]
    offset = float(np.sum(w * offsets[members]) / np.sum(w))
    count = int(members.sum())
    spread = float(np.sqrt(np.sum(w * (offsets[members] - offset) ** 2) / np.sum(w)))
    # A single point says nothing about its own noise: assume it is as large as the tolerance.
    sigma = (spread if count > 1 else tol) / math.sqrt(count)
    return Layer(offset=offset, sigma=sigma, n_points=count)


@dataclass(frozen=True)
class PanelLayers:
    """Parallel surfaces of a panel (wall, plate, caps) sharing the dominant plane's normal.

    Layer k is n·X + offsets[k] = 0; ``labels`` assigns every point to a layer (−1: none).
    """

    normal: np.ndarray
    offsets: np.ndarray
    sigmas: np.ndarray
    counts: np.ndarray
    labels: np.ndarray


def panel_layers(points: np.ndarray, tol: float, min_points: int = 5) -> PanelLayers | None:
    """Split points into parallel layers: the dominant plane's normal, then 1-D clustering of
    the distances along it (gaps wider than ``tol`` separate layers).

    Each layer's offset comes from all its points, so a sparse spot on the panel still gets a
    precise surface once its layer is known. Layers closer than the noise merge into one.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    plane = fit_plane(pts, tol)
    if plane is None:
        return None
    resid = plane.distance(pts)
    order = np.argsort(resid)
    gaps = np.diff(resid[order]) > tol
    cluster_sorted = np.concatenate([[0], np.cumsum(gaps)])
    cluster = np.empty(len(pts), dtype=int)
    cluster[order] = cluster_sorted
    counts_all = np.bincount(cluster)
    big = np.flatnonzero(counts_all >= min_points)
    labels = np.full(len(pts), -1)
    offsets, sigmas, counts = [], [], []
    for k, c in enumerate(big):
        members = cluster == c
        labels[members] = k
        r = resid[members]
        offsets.append(plane.offset - float(r.mean()))
        sigmas.append(float(r.std(ddof=1)) / math.sqrt(len(r)) if len(r) > 1 else tol)
        counts.append(int(members.sum()))
    if not offsets:
        return None
    return PanelLayers(
        normal=plane.normal,
        offsets=np.array(offsets),
        sigmas=np.array(sigmas),
        counts=np.array(counts),
        labels=labels,
    )


def layer_at(
    layers: PanelLayers, points: np.ndarray, anchor: np.ndarray, radius: float
) -> int | None:
    """The layer most points near ``anchor`` (in-plane distance, closeness-weighted) lie on."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    n = layers.normal
    rel = pts - np.asarray(anchor, dtype=float)
    dist = np.linalg.norm(rel - np.outer(rel @ n, n), axis=1)
    near = (dist <= radius) & (layers.labels >= 0)
    if not near.any():
        return None
    weights = np.exp(-((dist[near] / radius) ** 2))
    votes = np.bincount(layers.labels[near], weights=weights, minlength=len(layers.offsets))
    return int(np.argmax(votes))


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
