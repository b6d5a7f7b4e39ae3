"""A panel's parallel surfaces (wall, plate, button caps) from the points around a plane."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wheelarm.vision.plane_fit import fit_plane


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
