"""Tap snapping: a touch near a round, button-like blob moves to the blob's centre."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from wheelarm.vision.sift_tracker import to_gray

# Buttons are 20–30 mm across; at 15–60 cm with f ≈ 500 px their radius is about 8–50 px.
MIN_RADIUS_PX = 6.0
MAX_RADIUS_PX = 90.0
# An ellipse counts as round enough when seen up to ~50° off-axis.
_MIN_AXIS_RATIO = 0.6
# Contour points may deviate this much (relative radial distance) from the fitted ellipse.
_MAX_FIT_RESIDUAL = 0.06
# A closed ring covers most angular sectors around its centre.
_ANGLE_BINS = 24
_MIN_COVERAGE = 0.8
_CANNY_LOW, _CANNY_HIGH = 30, 90

# A tap snaps to a button at most this many of its radii from the button's centre.
SNAP_REACH_RADII = 1.75


@dataclass(frozen=True)
class ButtonBlob:
    """A round outline (or several concentric ones: face, ring, bezel) in the image."""

    center_px: tuple[float, float]
    radius_px: float
    axes_px: tuple[float, float]
    angle_deg: float
    support: int

    def contains(self, pixel: tuple[float, float]) -> bool:
        """Whether ``pixel`` lies inside the outermost outline."""
        a, b = self.axes_px
        t = math.radians(self.angle_deg)
        dx, dy = pixel[0] - self.center_px[0], pixel[1] - self.center_px[1]
        u = dx * math.cos(t) + dy * math.sin(t)
        v = -dx * math.sin(t) + dy * math.cos(t)
        return (u / a) ** 2 + (v / b) ** 2 <= 1.0


@dataclass
class _Ellipse:
    cx: float
    cy: float
    a: float
    b: float
    angle_deg: float


def _fit_outline(contour: np.ndarray) -> _Ellipse | None:
    pts = contour.reshape(-1, 2).astype(np.float64)
    if len(pts) < 12:
        return None
    (cx, cy), (w, h), angle = cv2.fitEllipse(pts.astype(np.float32))
    a, b = w / 2.0, h / 2.0
    if not (a > 0 and b > 0) or min(a, b) / max(a, b) < _MIN_AXIS_RATIO:
        return None
    if not (MIN_RADIUS_PX <= 0.5 * (a + b) <= MAX_RADIUS_PX):
        return None
    t = math.radians(angle)
    d = pts - (cx, cy)
    u = d[:, 0] * math.cos(t) + d[:, 1] * math.sin(t)
    v = -d[:, 0] * math.sin(t) + d[:, 1] * math.cos(t)
    rho = np.sqrt((u / a) ** 2 + (v / b) ** 2)
    if float(np.mean(np.abs(rho - 1.0))) > _MAX_FIT_RESIDUAL:
        return None
    sectors = np.floor((np.arctan2(v / b, u / a) + math.pi) / (2 * math.pi) * _ANGLE_BINS)
    if len(np.unique(sectors)) < _MIN_COVERAGE * _ANGLE_BINS:
        return None
    return _Ellipse(float(cx), float(cy), a, b, float(angle))


def _group(ellipses: list[_Ellipse]) -> list[ButtonBlob]:
    """Merge concentric outlines into one blob each (largest outline gives the extent)."""
    blobs: list[list[_Ellipse]] = []
    for e in sorted(ellipses, key=lambda e: -(e.a + e.b)):
        for group in blobs:
            outer = group[0]
            tol = max(2.0, 0.15 * 0.5 * (outer.a + outer.b))
            if math.hypot(e.cx - outer.cx, e.cy - outer.cy) <= tol:
                group.append(e)
                break
        else:
            blobs.append([e])
    result = []
    for group in blobs:
        outer = group[0]
        # Inner outlines are the least affected by the surroundings: average all centres.
        cx = float(np.mean([e.cx for e in group]))
        cy = float(np.mean([e.cy for e in group]))
        result.append(
            ButtonBlob(
                center_px=(cx, cy),
                radius_px=0.5 * (outer.a + outer.b),
                axes_px=(outer.a, outer.b),
                angle_deg=outer.angle_deg,
                support=len(group),
            )
        )
    return result


def find_buttons(
    image: np.ndarray, region: tuple[int, int, int, int] | None = None
) -> list[ButtonBlob]:
    """Round outlines in ``image`` (or in ``region`` = x0, y0, x1, y1), in image pixels."""
    gray = to_gray(image)
    height, width = gray.shape
    x0, y0, x1, y1 = region if region is not None else (0, 0, width, height)
    x0, y0 = max(0, x0), max(0, y0)
    x1, y1 = min(width, x1), min(height, y1)
    if x1 - x0 < 8 or y1 - y0 < 8:
        return []
    crop = cv2.GaussianBlur(gray[y0:y1, x0:x1], (0, 0), 1.2)
    edges = cv2.Canny(crop, _CANNY_LOW, _CANNY_HIGH)
    # Thin edges keep close concentric outlines apart; dilated ones close the one-pixel gaps
    # noise leaves in a ring. Outlines from both merge in the grouping.
    ellipses = []
    for edge_map in (edges, cv2.dilate(edges, np.ones((3, 3), np.uint8))):
        contours, _ = cv2.findContours(edge_map, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
        ellipses += [e for e in (_fit_outline(c) for c in contours) if e is not None]
    for e in ellipses:
        e.cx += x0
        e.cy += y0
    return _group(ellipses)


def nearest_button(
    image: np.ndarray, pixel: tuple[float, float], radius_px: float
) -> ButtonBlob | None:
    """The button-like blob a tap at ``pixel`` was meant for, or None.

    A blob qualifies when its centre lies within ``radius_px`` of the tap or the tap falls
    inside it; the nearest centre wins (concentric outlines count as one blob).
    """
    x, y = float(pixel[0]), float(pixel[1])
    if radius_px <= 0:
        return None
    half = radius_px + MAX_RADIUS_PX + 4.0
    region = (
        math.floor(x - half),
        math.floor(y - half),
        math.ceil(x + half),
        math.ceil(y + half),
    )
    best: tuple[float, int, ButtonBlob] | None = None
    for blob in find_buttons(image, region):
        dist = math.hypot(blob.center_px[0] - x, blob.center_px[1] - y)
        if dist > radius_px and not blob.contains((x, y)):
            continue
        key = (dist, -blob.support)
        if best is None or key < best[:2]:
            best = (dist, -blob.support, blob)
    return best[2] if best is not None else None


def snap_to_button(
    image: np.ndarray, pixel: tuple[float, float], radius_px: float
) -> tuple[float, float]:
    """The centre of the blob ``nearest_button`` finds, else the tap unchanged.

    A blob more than ``SNAP_REACH_RADII`` of its own radii from the tap keeps the tap where it
    is: on a dense panel the tap more likely fell on a button the outline search missed than
    beside the neighbour it did find.
    """
    tap = (float(pixel[0]), float(pixel[1]))
    blob = nearest_button(image, tap, radius_px)
    if blob is None:
        return tap
    if math.hypot(blob.center_px[0] - tap[0], blob.center_px[1] - tap[1]) > (
        SNAP_REACH_RADII * blob.radius_px
    ) and not blob.contains(tap):
        return tap
    return blob.center_px


def reading_order(blobs: list[ButtonBlob]) -> list[ButtonBlob]:
    """Rows from the top, each from the left: the order a scanning user expects.

    A blob starts a new row when its centre lies lower than the row's first one by more than
    that blob's radius, so a panel seen a little tilted still reads row by row.
    """
    rows: list[list[ButtonBlob]] = []
    for blob in sorted(blobs, key=lambda b: b.center_px[1]):
        if rows and blob.center_px[1] - rows[-1][0].center_px[1] <= blob.radius_px:
            rows[-1].append(blob)
        else:
            rows.append([blob])
    return [blob for row in rows for blob in sorted(row, key=lambda b: b.center_px[0])]
