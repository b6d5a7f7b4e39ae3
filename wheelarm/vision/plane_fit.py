"""A robust plane through 3D points (eq. 5), a ray's hit on it (eq. 6–7) and its error there."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_RANSAC_ITERATIONS = 64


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
