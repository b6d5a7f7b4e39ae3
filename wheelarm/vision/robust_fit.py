"""Point-pair models (similarity, affine, homography) picked by AIC, with wrong matches trimmed."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from wheelarm.vision.fast_median import fast_median

# Floor of the residual scale when trimming (px): sub-pixel keypoint noise is about this.
_MIN_RESIDUAL_SIGMA_PX = 0.3
# Leave-one-out residuals below this are never trimmed (perspective within the ROI) (px).
_LOO_MIN_PX = 1.5
# AIC penalty per parameter beyond a similarity when the touched point lies outside the
# inliers (extrapolating a shear or a perspective term fitted to noise is how it goes wrong).
_EXTRAPOLATION_PENALTY = 5.0


@dataclass(frozen=True)
class PairMoments:
    """Sums over point pairs (x, y) → (u, v) that the small fits below are solved from: one
    matrix product instead of a general solver per fit (they run several times a frame)."""

    n: int
    mean_src: tuple[float, float]
    mean_dst: tuple[float, float]
    sxx: float  # centred Σx², Σxy, Σy² of the sources
    sxy: float
    syy: float
    sxu: float  # centred Σxu, Σxv, Σyu, Σyv
    sxv: float
    syu: float
    syv: float

    @classmethod
    def of(cls, src: np.ndarray, dst: np.ndarray) -> PairMoments:
        n = len(src)
        both = np.column_stack((src, dst))
        mean = both.sum(axis=0) / n
        centred = both - mean
        m = centred.T @ centred
        return cls(
            n,
            (float(mean[0]), float(mean[1])),
            (float(mean[2]), float(mean[3])),
            float(m[0, 0]),
            float(m[0, 1]),
            float(m[1, 1]),
            float(m[0, 2]),
            float(m[0, 3]),
            float(m[1, 2]),
            float(m[1, 3]),
        )

    def inverse_scatter(self) -> tuple[float, float, float] | None:
        """(a, b, c) of the inverse source scatter [[a, b], [b, c]]; None when about collinear."""
        det = self.sxx * self.syy - self.sxy * self.sxy
        if det <= 1e-9 * max(self.sxx * self.syy, 1e-12):
            return None
        return self.syy / det, -self.sxy / det, self.sxx / det

    def affine_linear(self) -> np.ndarray | None:
        """The least-squares affine map's 2×2 part (None for about collinear sources)."""
        inverse = self.inverse_scatter()
        if inverse is None:
            return None
        a, b, c = inverse
        # (dstᵀ·src)·scatter⁻¹ with dstᵀ·src = [[Σxu, Σyu], [Σxv, Σyv]].
        return np.array(
            [
                [self.sxu * a + self.syu * b, self.sxu * b + self.syu * c],
                [self.sxv * a + self.syv * b, self.sxv * b + self.syv * c],
            ]
        )


def fit_similarity(src: np.ndarray, dst: np.ndarray, m: PairMoments | None = None) -> np.ndarray:
    """Least-squares rotation, uniform scale and translation as a 3×3 matrix."""
    m = PairMoments.of(src, dst) if m is None else m
    spread = m.sxx + m.syy
    a = b = 0.0
    if spread > 1e-12:
        a = (m.sxu + m.syv) / spread
        b = (m.sxv - m.syu) / spread
    (xs, ys), (xd, yd) = m.mean_src, m.mean_dst
    tx = xd - (a * xs - b * ys)
    ty = yd - (b * xs + a * ys)
    return np.array([[a, -b, tx], [b, a, ty], [0.0, 0.0, 1.0]])


def fit_affine(src: np.ndarray, dst: np.ndarray, m: PairMoments | None = None) -> np.ndarray:
    m = PairMoments.of(src, dst) if m is None else m
    linear = m.affine_linear()
    if linear is None:
        design = np.column_stack([src, np.ones(len(src))])
        coeffs, *_ = np.linalg.lstsq(design, dst, rcond=None)
        return np.vstack([coeffs.T, [0.0, 0.0, 1.0]])
    shift = np.asarray(m.mean_dst) - linear @ np.asarray(m.mean_src)
    return np.array([[*linear[0], shift[0]], [*linear[1], shift[1]], [0.0, 0.0, 1.0]])


def _select_model(
    src: np.ndarray, dst: np.ndarray, homography: np.ndarray, anchor: np.ndarray
) -> np.ndarray:
    """The simplest of similarity / affine / homography that explains the inliers.

    A few clustered inliers leave the extra parameters fitted to noise and the ROI corners swing
    by tens of pixels. An information criterion (AIC on the residuals) keeps parameters only
    when the data need them; when ``anchor`` (the touched point, in template coordinates)
    lies outside the inliers' spread, the richer models extrapolate and must earn more.
    """
    n = len(src)
    if n < 3:
        return homography
    if n >= 4:
        refit, _ = cv2.findHomography(src.reshape(-1, 1, 2), dst.reshape(-1, 1, 2), 0)
        if refit is not None:
            homography = refit
    moments = PairMoments.of(src, dst)
    candidates = [(fit_similarity(src, dst, moments), 4)]
    if n >= 6:
        candidates += [(fit_affine(src, dst, moments), 6), (homography, 8)]
    extra = _EXTRAPOLATION_PENALTY if _outside(moments, anchor) else 0.0
    floor = 1e-6 * n  # exact data: do not reward fitting nothing
    best, best_aic = homography, math.inf
    for model, k in candidates:
        proj = cv2.perspectiveTransform(src.reshape(-1, 1, 2), model).reshape(-1, 2)
        rss = float(np.sum((proj - dst) ** 2))
        aic = 2 * n * math.log(max(rss, floor) / (2 * n)) + 2 * k + extra * (k - 4)
        if aic < best_aic:
            best, best_aic = model, aic
    return best


def _outside(m: PairMoments, anchor: np.ndarray) -> bool:
    """Whether ``anchor`` lies beyond two standard deviations of the sources' spread."""
    dof = max(m.n - 1, 1)
    sxx, sxy, syy = m.sxx / dof + 1e-6, m.sxy / dof, m.syy / dof + 1e-6
    rx, ry = float(anchor[0]) - m.mean_src[0], float(anchor[1]) - m.mean_src[1]
    det = sxx * syy - sxy * sxy
    return (syy * rx * rx - 2 * sxy * rx * ry + sxx * ry * ry) / det > 4.0


def loo_residuals(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Leave-one-out residuals of an affine fit: each point against the fit of the others.

    A wrong match far from the rest pulls the fit towards itself and hides its own residual;
    left out, it shows (r / (1 − h) with h the point's leverage, 1/n + its Mahalanobis term).
    """
    m = PairMoments.of(src, dst)
    linear, inverse = m.affine_linear(), m.inverse_scatter()
    if linear is None or inverse is None:
        design = np.column_stack([src, np.ones(len(src))])
        coeffs, *_ = np.linalg.lstsq(design, dst, rcond=None)
        resid = np.linalg.norm(design @ coeffs - dst, axis=1)
        gram_inv = np.linalg.pinv(design.T @ design)
        leverage = np.einsum("ij,jk,ik->i", design, gram_inv, design)
        return resid / np.maximum(1.0 - leverage, 1e-3)
    sc = src - np.asarray(m.mean_src)
    dc = dst - np.asarray(m.mean_dst)
    gap = sc @ linear.T - dc
    resid = np.sqrt(np.einsum("ij,ij->i", gap, gap))
    a, b, c = inverse
    x, y = sc[:, 0], sc[:, 1]
    leverage = 1.0 / m.n + (a * x * x + 2 * b * x * y + c * y * y)
    return resid / np.maximum(1.0 - leverage, 1e-3)


def fit_robust(
    src: np.ndarray, dst: np.ndarray, homography: np.ndarray, tol_px: float, anchor: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Model and inlier mask after trimming matches the RANSAC tolerance let through.

    A wrong match a few pixels off, far from the others, still passes a 3 px RANSAC gate and
    tilts the fit; the residual scale (MAD) of the rest exposes it, leave-one-out residuals
    expose the ones with leverage enough to hide.
    """
    mask = np.ones(len(src), dtype=bool)
    if len(src) >= 8:
        loo = loo_residuals(src, dst)
        sigma = max(_MIN_RESIDUAL_SIGMA_PX, 1.4826 * fast_median(loo))
        trimmed = loo <= max(3.0 * sigma, _LOO_MIN_PX)
        if trimmed.sum() >= 6:
            mask = trimmed
    model = homography
    for _ in range(4):
        model = _select_model(src[mask], dst[mask], homography, anchor)
        proj = cv2.perspectiveTransform(src.reshape(-1, 1, 2), model).reshape(-1, 2)
        res = np.linalg.norm(proj - dst, axis=1)
        sigma = max(_MIN_RESIDUAL_SIGMA_PX, 1.4826 * fast_median(res[mask]))
        new_mask = mask & (res <= min(tol_px, 3.0 * sigma))
        if new_mask.sum() < 4 or np.array_equal(new_mask, mask):
            break
        mask = new_mask
    return model, mask
