"""SIFT target tracker: a template around the touch, windowed matching, RANSAC homography."""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from wheelarm.config import VisionConfig
from wheelarm.geometry import cyclic_next
from wheelarm.vision import cvcompat
from wheelarm.vision.robust_fit import fit_robust

# The template grows from the ROI in these steps (relative side) until it holds enough
# keypoints: a touch on a plain button centre still gets its ring, label and the plate around.
_TEMPLATE_GROWTH = (1.0, 1.5, 2.0, 2.5)
_TEMPLATE_MIN_FEATURES = 40
# SIFT needs context around a keypoint for its descriptor; crops carry this margin and no more,
# as SIFT's cost goes with the crop's area. The box searched around predicted keypoints carries
# less: a frame's edge descriptors are only matched once, a template's are matched in every
# frame after, so a template cut too thin loses the target.
_CROP_MARGIN_PX = 12
_BOX_MARGIN_PX = 8
# Lower than OpenCV's 0.04 so the low-contrast brushed plate still yields keypoints; lower
# still on a resampled image, whose finest details lose contrast, so that it keeps about the
# keypoints the full-size image gives.
_CONTRAST_THRESHOLD = 0.02
_CONTRAST_THRESHOLD_RESAMPLED = 0.015
# The search window also covers the predicted ROI footprint with this margin, up to this many
# times its configured side, so a target that grows while the arm approaches stays inside.
_WINDOW_FOOTPRINT_MARGIN = 1.5
_WINDOW_MAX_FACTOR = 2.0
# A window only a little larger than the SIFT budget is not resampled (below this ratio it is).
_MIN_SHRINK = 0.97
# Guided matching looks this many RANSAC tolerances around each predicted keypoint and accepts
# SIFT descriptor distances below the cap (unit-free; L2 of OpenCV's 512-normalised descriptors).
_GUIDED_RADIUS_FACTOR = 2.0
_GUIDED_MAX_DIST = 300.0
# The template is taken anew when the ROI's area has grown or shrunk by this factor.
_REFRESH_AREA_RATIO = 1.5
_REFRESH_INLIER_FRACTION = 0.4
# With the arm's motion predicting where each template keypoint will be, descriptors are only
# computed for window keypoints near one: the others cannot be its match. The radius follows
# how far off the last prediction was (this factor of its worst inlier plus a pixel), within
# these bounds (px); when a prediction off by more loses the target, the whole window is searched.
_PREDICTED_RADIUS_MIN_PX = 4.0
_PREDICTED_RADIUS_MAX_PX = 8.0
_PREDICTED_RADIUS_FACTOR = 1.5
_PREDICTED_RADIUS_DECAY = 0.8
# A frame whose ROI, extrapolated from the last two good frames, comes within this factor of
# the refresh size keeps all its descriptors; its keypoints become the new template when
# their resolution is within the tolerance of the template's (relative).
_REFRESH_NEAR = 1.01
_REUSE_SCALE_TOLERANCE = 0.1
# Each frame is first searched at half resolution: SIFT's first octave is then the image itself
# rather than OpenCV's doubled copy, three quarters of its cost. When that pass finds fewer
# inliers than this many times ``min_inliers`` (fine detail the half size loses), the frame is
# searched again at full resolution, and the next few frames go straight to full resolution.
# The half-resolution template is the smallest square (of the template's growth steps, up to
# this one) with this many keypoints, or the last with the template's minimum: more than the
# full-resolution template needs, as fewer of them survive at half size and a pass that falls
# short costs a second one at full resolution. It takes one SIFT pass over the largest square,
# on the frame after each new template; a smaller largest square is cheaper to build but leaves
# more frames to full resolution.
_HALF_SCALE = 0.5
_HALF_MIN_INLIERS_FACTOR = 2
_HALF_MAX_GROWTH = 2.5
_HALF_PAUSE_FRAMES = 3
_HALF_MIN_FEATURES = 60
# A homography that shrinks or grows the ROI area by more than this is a false lock.
_MAX_AREA_RATIO = 25.0


@dataclass(frozen=True)
class TrackQuality:
    """How well the template was found in a frame."""

    tracked: bool
    inliers: int = 0
    matches: int = 0
    reproj_error_px: float = math.inf


@dataclass(frozen=True)
class TrackResult:
    """The target in one frame: pixel, ROI corners and the evidence, or ``quality.tracked`` off.

    ``matched_px`` / ``template_px`` are the inlier keypoints in the frame and in the template
    (for the GUI overlay); ``template_idx`` indexes the points of template
    ``template_version`` (the same keypoint across frames until the template is refreshed;
    -1 after a full-frame re-detection, which matches a coarser copy of the template);
    with ``half_resolution`` they index the template's half-resolution copy instead (other
    keypoints); ``window`` is the searched rectangle (x0, y0, x1, y1).
    """

    quality: TrackQuality
    pixel: tuple[float, float] | None = None
    corners_px: np.ndarray | None = None
    homography: np.ndarray | None = None
    matched_px: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))
    template_px: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))
    template_idx: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=int))
    window: tuple[int, int, int, int] = (0, 0, 0, 0)
    full_frame: bool = False
    template_version: int = 0
    half_resolution: bool = False

    @property
    def tracked(self) -> bool:
        return self.quality.tracked


@dataclass(frozen=True)
class Template:
    """Keypoints and descriptors of the target region, in the coordinates of the frame they
    were taken from (the touch frame, or the frame of the last refresh).

    ``scale`` is the resolution SIFT saw: the frame resampled to the scale the search window
    will be resampled to, so template and window keypoints come from the same octaves.
    """

    pixel: tuple[float, float]
    roi_corners_px: np.ndarray
    points_px: np.ndarray
    descriptors: np.ndarray
    side_px: float
    image_size: tuple[int, int]
    version: int = 0
    scale: float = 1.0  # resolution the keypoints were detected at (frame pixels → SIFT pixels)


@dataclass(eq=False)
class _Model:
    """A template with its matcher, and the same region at the re-detection's resolution
    (the whole frame is searched resampled, and keypoints match best at the scale they were
    taken at), swapped as one.

    The coarse copy is only built when a re-detection needs it (off the per-frame path), from
    ``source``, the grey frame the template was taken from.
    """

    template: Template
    track_matcher: cv2.FlannBasedMatcher
    source: np.ndarray
    coarse: tuple[Template, cv2.FlannBasedMatcher] | None = None
    # The per-frame first pass's copy at half resolution (built on first use; None when the
    # region has too few keypoints at that resolution), and how many frames go without that
    # pass after it fell short.
    half: tuple[Template, cv2.FlannBasedMatcher] | None = None
    half_built: bool = False
    half_pause: int = 0


@dataclass(frozen=True)
class _Detections:
    """Every SIFT keypoint (frame pixels) and descriptor of one searched box, at ``scale``."""

    points_px: np.ndarray
    descriptors: np.ndarray
    box: tuple[int, int, int, int]
    scale: float


@dataclass
class _State:
    epoch: int
    last: TrackResult | None
    last_good: TrackResult | None
    # inliers of the first fix against the current template, at full and half resolution
    reference_inliers: dict[bool, int] = field(default_factory=dict)
    previous_good: TrackResult | None = None  # the good result before ``last_good``
    predicted_radius_px: float = _PREDICTED_RADIUS_MAX_PX


@dataclass(frozen=True, eq=False)
class _SearchPlan:
    """One search of a frame for the template: where, against which copy, what is kept.

    ``full_frame``: the re-detection, the whole frame against the coarse copy; ``half``: the
    half-resolution copy (else the template at its own resolution). With ``predicted_px``
    (where the template's keypoints should be, frame pixels) SIFT runs over the box they span
    and keeps only keypoints within ``radius_px`` of one; ``cover`` is a rectangle searched as
    well, every keypoint there kept for a new template.
    """

    window: tuple[int, int, int, int]
    full_frame: bool = False
    half: tuple[Template, cv2.FlannBasedMatcher] | None = None
    predicted_px: np.ndarray | None = None
    radius_px: float = _PREDICTED_RADIUS_MAX_PX
    cover: tuple[int, int, int, int] | None = None


def to_gray(image: np.ndarray) -> np.ndarray:
    """Single-channel uint8 view of a BGR or grey image."""
    if image.ndim == 2:
        return image
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def _square(center: tuple[float, float], side: float) -> np.ndarray:
    h = side / 2.0
    x, y = center
    return np.array([[x - h, y - h], [x + h, y - h], [x + h, y + h], [x - h, y + h]])


def _corner_extent(corners: np.ndarray) -> float:
    return float(np.max(corners.max(axis=0) - corners.min(axis=0)))


@dataclass(frozen=True)
class _Sift:
    """The SIFT detectors of one search path: for images as they are and resampled ones."""

    native: cv2.SIFT = field(
        default_factory=lambda: cv2.SIFT.create(contrastThreshold=_CONTRAST_THRESHOLD)
    )
    resampled: cv2.SIFT = field(
        default_factory=lambda: cv2.SIFT.create(contrastThreshold=_CONTRAST_THRESHOLD_RESAMPLED)
    )


def _detect(
    sift: _Sift,
    crop: np.ndarray,
    scale: float,
    near_px: np.ndarray | None = None,
    radius_px: float = _PREDICTED_RADIUS_MAX_PX,
) -> tuple[Sequence[cv2.KeyPoint], np.ndarray | None, np.ndarray]:
    """SIFT keypoints, descriptors and keypoint pixels (in ``crop``) of ``crop`` resampled by
    ``scale`` (1 = as is); with ``near_px`` (crop pixels) only keypoints within ``radius_px``
    of one of them (the pyramid is the same, the descriptors fewer)."""
    scale_xy = np.ones(2)
    detector = sift.native
    if scale < 1.0:
        size = (max(1, round(crop.shape[1] * scale)), max(1, round(crop.shape[0] * scale)))
        scale_xy = np.array([size[0] / crop.shape[1], size[1] / crop.shape[0]])
        crop = cv2.resize(crop, size, interpolation=cv2.INTER_AREA)
        detector = sift.resampled
    mask = None
    if near_px is not None:
        mask = np.zeros(crop.shape[:2], np.uint8)
        radius = max(1, round(radius_px * float(scale_xy.min())))
        for u, v in np.rint((near_px + 0.5) * scale_xy - 0.5).astype(int):
            cv2.circle(mask, (int(u), int(v)), radius, 255, -1)
    keypoints, descriptors = detector.detectAndCompute(crop, mask)
    pts = np.array([kp.pt for kp in keypoints], dtype=float).reshape(-1, 2)
    # cv2.resize maps pixel centres: (x + 0.5)·s − 0.5, inverted here.
    return keypoints, descriptors, (pts + 0.5) / scale_xy - 0.5


def _predicted_box(
    predicted_px: np.ndarray, window: tuple[int, int, int, int], radius_px: float
) -> tuple[int, int, int, int]:
    """The part of ``window`` within the match radius plus SIFT's descriptor margin of the
    predicted keypoints' bounding box."""
    pad = radius_px + _BOX_MARGIN_PX
    lo = predicted_px.min(axis=0) - pad
    hi = predicted_px.max(axis=0) + pad
    wx0, wy0, wx1, wy1 = window
    return (
        max(wx0, math.floor(lo[0])),
        max(wy0, math.floor(lo[1])),
        min(wx1, math.ceil(hi[0])),
        min(wy1, math.ceil(hi[1])),
    )


def _holds(
    box: tuple[int, int, int, int],
    center: tuple[float, float],
    half: float,
    image_size: tuple[int, int],
) -> bool:
    """Whether ``box`` contains the square of half-side ``half`` around ``center`` (the part
    of it inside the image)."""
    x, y = center
    sx0, sy0, sx1, sy1 = _clip_rect(x - half, y - half, x + half, y + half, *image_size)
    x0, y0, x1, y1 = box
    return x0 <= sx0 and y0 <= sy0 and sx1 <= x1 and sy1 <= y1


def _clip_rect(
    x0: float, y0: float, x1: float, y1: float, width: int, height: int
) -> tuple[int, int, int, int]:
    return (
        max(0, math.floor(x0)),
        max(0, math.floor(y0)),
        min(width, math.ceil(x1)),
        min(height, math.ceil(y1)),
    )


def _convex(poly: np.ndarray) -> bool:
    edges = cyclic_next(poly) - poly
    nxt = cyclic_next(edges)
    cross = edges[:, 0] * nxt[:, 1] - edges[:, 1] * nxt[:, 0]
    return bool(np.all(cross > 0) or np.all(cross < 0))


def _area(poly: np.ndarray) -> float:
    nxt = cyclic_next(poly)
    return 0.5 * abs(float(poly[:, 0] @ nxt[:, 1] - poly[:, 1] @ nxt[:, 0]))


class SiftTracker:
    """Follows one touched target from frame to frame.

    ``select(image, pixel)`` builds the template; ``track(image, motion_hint_px)`` searches a
    window around the prediction (the last position plus the hint) every frame;
    ``redetect(image)`` searches the whole frame after a loss and is meant to run in the
    background while ``track`` keeps the frame rate. All calls are synchronous and may run in
    different threads: each path has its own SIFT/FLANN objects and the shared state is locked.
    """

    def __init__(self, vision: VisionConfig) -> None:
        self._vision = vision
        self._sift_side = vision.sift_max_side_px
        # The state lock guards the results every call reads and writes, held only briefly. The
        # path locks keep the calls that share a path's SIFT and FLANN objects apart (select
        # and track; concurrent re-detections) without making a slow re-detection hold up
        # the per-frame tracking.
        self._state_lock = threading.Lock()
        self._track_lock = threading.Lock()
        self._redetect_lock = threading.Lock()
        self._state = _State(epoch=0, last=None, last_good=None)
        self._model: _Model | None = None
        self._track_sift = _Sift()
        self._redetect_sift = _Sift()

    @staticmethod
    def _make_matcher(descriptors: np.ndarray) -> cv2.FlannBasedMatcher:
        matcher = cv2.FlannBasedMatcher({"algorithm": 1, "trees": 2}, {"checks": 32})
        matcher.add([descriptors])
        matcher.train()
        return matcher

    @property
    def template(self) -> Template | None:
        model = self._model
        return None if model is None else model.template

    @property
    def last(self) -> TrackResult | None:
        """The newest result, tracked or not (None before the first frame after a touch)."""
        with self._state_lock:
            return self._state.last

    @property
    def has_target(self) -> bool:
        return self._model is not None

    def clear(self) -> None:
        """Forget the target."""
        with self._state_lock:
            self._state = _State(epoch=self._state.epoch + 1, last=None, last_good=None)
            self._model = None

    def select(self, image: np.ndarray, pixel: tuple[float, float]) -> Template:
        """Build the template around ``pixel`` in ``image``; raises ValueError if it cannot."""
        gray = to_gray(image)
        height, width = gray.shape
        x, y = float(pixel[0]), float(pixel[1])
        if not (0 <= x < width and 0 <= y < height):
            raise ValueError(f"pixel ({x:.1f}, {y:.1f}) lies outside the {width}×{height} image")
        roi = float(self._vision.roi_size_px)
        with self._track_lock:
            model = self._build(gray, (x, y), _square((x, y), roi), roi, version=0)
        if model is None:
            raise ValueError("too few features around the touch to track it")
        start = self._start(model.template)
        with self._state_lock:
            self._model = model
            self._state = _State(epoch=self._state.epoch + 1, last=start, last_good=start)
        return model.template

    def _build(
        self,
        gray: np.ndarray,
        pixel: tuple[float, float],
        roi_corners: np.ndarray,
        roi_side: float,
        version: int,
        found: _Detections | None = None,
    ) -> _Model | None:
        """A template around ``pixel``, grown until it holds enough keypoints (or None).

        ``found``: this frame's keypoints of a searched box, taken instead of a new SIFT pass
        for the squares the box holds whole, when they were detected at about the template's
        resolution.
        """
        height, width = gray.shape
        points = np.empty((0, 2))
        descriptors = np.empty((0, 128), dtype=np.float32)
        side = roi_side
        scale = self._sift_scale(self._window_side(_corner_extent(roi_corners)))
        if found is not None and abs(found.scale / scale - 1.0) <= _REUSE_SCALE_TOLERANCE:
            scale = found.scale
        else:
            found = None
        for growth in _TEMPLATE_GROWTH:
            side = roi_side * growth
            half = side / 2.0 + _CROP_MARGIN_PX
            if found is not None and not _holds(found.box, pixel, half, (width, height)):
                found = None  # beyond what the search saw: a square of its own from here on
            if found is not None:
                inside = np.all(np.abs(found.points_px - pixel) <= side / 2.0, axis=1)
                points, descriptors = found.points_px[inside], found.descriptors[inside]
            else:
                points, descriptors = self._detect_in_square(gray, pixel, side, scale)
            if len(points) >= _TEMPLATE_MIN_FEATURES:
                break
        if len(points) < max(4, self._vision.min_inliers):
            return None
        template = Template(
            pixel=pixel,
            roi_corners_px=np.asarray(roi_corners, dtype=float).copy(),
            points_px=points,
            descriptors=descriptors,
            side_px=side,
            image_size=(width, height),
            version=version,
            scale=scale,
        )
        # A copy: the caller's frame buffer may be reused before a re-detection needs it.
        return _Model(template, self._make_matcher(descriptors), gray.copy())

    def _half(self, model: _Model) -> tuple[Template, cv2.FlannBasedMatcher] | None:
        """The template's region at half resolution with its matcher (track lock held),
        grown as the template is; None when it holds too few keypoints."""
        if not model.half_built:
            model.half_built = True
            template = model.template
            scale = template.scale * _HALF_SCALE
            base = max(float(self._vision.roi_size_px), _corner_extent(template.roi_corners_px))
            # One pass over the largest square; the smallest square holding enough is kept.
            widest = base * _HALF_MAX_GROWTH
            pts, desc = self._detect_in_square(model.source, template.pixel, widest, scale)
            for growth in (g for g in _TEMPLATE_GROWTH if g <= _HALF_MAX_GROWTH):
                inside = np.all(np.abs(pts - template.pixel) <= base * growth / 2.0, axis=1)
                wanted = _HALF_MIN_FEATURES if growth < _HALF_MAX_GROWTH else _TEMPLATE_MIN_FEATURES
                if inside.sum() >= wanted:
                    copy = replace(
                        template,
                        points_px=pts[inside],
                        descriptors=desc[inside],
                        side_px=base * growth,
                        scale=scale,
                    )
                    model.half = (copy, self._make_matcher(copy.descriptors))
                    break
        return model.half

    def _coarse(self, model: _Model) -> tuple[Template, cv2.FlannBasedMatcher]:
        """The re-detection's template and matcher, built on first use (redetect lock held)."""
        if model.coarse is None:
            template = model.template
            coarse = template
            redetect_scale = self._redetect_scale(template)
            if redetect_scale < template.scale:
                pts, desc = self._detect_in_square(
                    model.source,
                    template.pixel,
                    template.side_px,
                    redetect_scale,
                    self._redetect_sift,
                )
                if len(pts) >= max(4, self._vision.min_inliers):
                    coarse = replace(
                        template, points_px=pts, descriptors=desc, scale=redetect_scale
                    )
            # Its own matcher even for the same keypoints: paths never share FLANN objects.
            model.coarse = (coarse, self._make_matcher(coarse.descriptors))
        return model.coarse

    @staticmethod
    def _start(template: Template) -> TrackResult:
        """The result a fresh template stands for: the target exactly where it was taken."""
        n = len(template.points_px)
        return TrackResult(
            quality=TrackQuality(tracked=True, inliers=n, matches=n, reproj_error_px=0.0),
            pixel=template.pixel,
            corners_px=template.roi_corners_px.copy(),
            homography=np.eye(3),
            matched_px=template.points_px.copy(),
            template_px=template.points_px.copy(),
            template_idx=np.arange(n),
            template_version=template.version,
        )

    def _sift_scale(self, window_side_px: float) -> float:
        """Resampling of a search window of this side for SIFT (1 = none): bounds its cost."""
        shrink = self._sift_side / max(window_side_px, 1.0)
        return 1.0 if shrink >= _MIN_SHRINK else shrink

    def _redetect_scale(self, template: Template) -> float:
        """Resampling of the whole frame for re-detection: ``vision.redetect_scale`` of the
        template's resolution (SIFT cost goes with the square; ``track`` refines after)."""
        scale = template.scale * self._vision.redetect_scale
        return 1.0 if scale >= _MIN_SHRINK else scale

    def _window_side(self, extent_px: float) -> float:
        """Side of the search window around a target whose ROI spans ``extent_px``."""
        base = self._vision.search_window_px
        return min(max(base, _WINDOW_FOOTPRINT_MARGIN * extent_px), _WINDOW_MAX_FACTOR * base)

    def _detect_in_square(
        self,
        gray: np.ndarray,
        center: tuple[float, float],
        side: float,
        scale: float,
        sift: _Sift | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        height, width = gray.shape
        h = side / 2.0
        x0, y0, x1, y1 = _clip_rect(
            center[0] - h - _CROP_MARGIN_PX,
            center[1] - h - _CROP_MARGIN_PX,
            center[0] + h + _CROP_MARGIN_PX,
            center[1] + h + _CROP_MARGIN_PX,
            width,
            height,
        )
        detector = self._track_sift if sift is None else sift
        keypoints, descriptors, pts = _detect(detector, gray[y0:y1, x0:x1], scale)
        if descriptors is None or not keypoints:
            return np.empty((0, 2)), np.empty((0, 128), dtype=np.float32)
        pts += np.array([x0, y0])
        inside = np.all(np.abs(pts - center) <= h, axis=1)
        return pts[inside], np.asarray(descriptors, dtype=np.float32)[inside]

    def predicted_window(
        self, image_size: tuple[int, int], motion_hint_px: tuple[float, float] | None = None
    ) -> tuple[int, int, int, int] | None:
        """The rectangle ``track`` would search next, or None without a known position.

        While lost it stays around the last good position, where a brief occlusion leaves it.
        """
        model = self._model
        with self._state_lock:
            last = self._state.last_good
        if model is None or last is None or last.pixel is None or last.homography is None:
            return None
        template = model.template
        dx, dy = motion_hint_px if motion_hint_px is not None else (0.0, 0.0)
        cx, cy = last.pixel[0] + dx, last.pixel[1] + dy
        footprint = cv2.perspectiveTransform(
            template.roi_corners_px.reshape(-1, 1, 2), last.homography
        ).reshape(-1, 2)
        h = self._window_side(_corner_extent(footprint)) / 2.0
        return _clip_rect(cx - h, cy - h, cx + h, cy + h, *image_size)

    def _predicted_keypoints(
        self, template: Template, motion_hint_px: tuple[float, float] | None
    ) -> np.ndarray | None:
        """Where ``template``'s keypoints will be, when the arm's motion predicts it and the
        last frame was tracked (None: every keypoint of the window is a candidate)."""
        if motion_hint_px is None:
            return None
        with self._state_lock:
            last, good = self._state.last, self._state.last_good
        if last is None or not last.tracked or good is None or good.homography is None:
            return None
        shift = np.array([[1.0, 0.0, motion_hint_px[0]], [0.0, 1.0, motion_hint_px[1]], [0, 0, 1]])
        pts = template.points_px.reshape(-1, 1, 2).astype(float)
        predicted = cv2.perspectiveTransform(pts, shift @ good.homography).reshape(-1, 2)
        return predicted if np.all(np.isfinite(predicted)) else None

    def track(
        self, image: np.ndarray, motion_hint_px: tuple[float, float] | None = None
    ) -> TrackResult:
        """Find the target in a window around the prediction; a failure marks it lost."""
        gray = to_gray(image)
        height, width = gray.shape
        with self._state_lock:
            epoch = self._state.epoch
            model = self._model
        window = self.predicted_window((width, height), motion_hint_px)
        if window is None or model is None:
            return TrackResult(quality=TrackQuality(tracked=False))
        predicted = self._predicted_keypoints(model.template, motion_hint_px)
        # A frame that will likely refresh the template keeps every descriptor of its box:
        # the new template comes from them instead of another SIFT pass.
        cover = None
        if predicted is not None:
            cover = self._refresh_cover(model, motion_hint_px, (width, height))
        with self._state_lock:
            radius = self._state.predicted_radius_px
        with self._track_lock:
            quick = (
                None
                if predicted is None or cover is not None
                else self._half_pass(gray, window, model, motion_hint_px, radius)
            )
            if quick is not None:
                result, found, predicted = quick[0], None, quick[1]
            else:
                plan = _SearchPlan(window, predicted_px=predicted, radius_px=radius, cover=cover)
                result, found = self._match(gray, model, self._track_sift, plan)
            if predicted is not None and not result.tracked:
                # The prediction can be off (a jolt, a bad motion hint): the whole window
                # before calling the target lost.
                result, found = self._match(gray, model, self._track_sift, _SearchPlan(window))
            refreshed = self._refresh(gray, model, result, found) if result.tracked else None
        self._store(epoch, result, only_if_lost=False, model=model)
        if predicted is not None and result.tracked:
            self._follow_prediction_error(epoch, predicted, result)
        if refreshed is not None:
            with self._state_lock:
                if self._state.epoch == epoch and self._model is model:
                    self._model = refreshed
                    self._state.last_good = self._start(refreshed.template)
                    self._state.reference_inliers = {}
        return result

    def _half_pass(
        self,
        gray: np.ndarray,
        window: tuple[int, int, int, int],
        model: _Model,
        motion_hint_px: tuple[float, float] | None,
        radius_px: float,
    ) -> tuple[TrackResult, np.ndarray] | None:
        """The target found at half resolution with the keypoint prediction it used, or None
        when that pass finds too few inliers (the frame then needs full resolution)."""
        if model.half_pause > 0:
            model.half_pause -= 1
            return None
        half = self._half(model)
        if half is None:
            return None
        predicted = self._predicted_keypoints(half[0], motion_hint_px)
        if predicted is None:
            return None
        plan = _SearchPlan(window, half=half, predicted_px=predicted, radius_px=radius_px)
        result, _ = self._match(gray, model, self._track_sift, plan)
        enough = _HALF_MIN_INLIERS_FACTOR * self._vision.min_inliers
        if not result.tracked or result.quality.inliers < enough:
            # Fine detail this target needs: full resolution for a while before trying again.
            model.half_pause = _HALF_PAUSE_FRAMES
            return None
        return replace(result, half_resolution=True), predicted

    def _follow_prediction_error(
        self, epoch: int, predicted: np.ndarray, result: TrackResult
    ) -> None:
        """Fit the next frame's match radius to how far off this prediction was: widened at
        once, narrowed gradually."""
        if result.template_idx.size == 0 or result.template_idx.min() < 0:
            return
        error = np.linalg.norm(predicted[result.template_idx] - result.matched_px, axis=1)
        wanted = _PREDICTED_RADIUS_FACTOR * float(error.max()) + 1.0
        with self._state_lock:
            if self._state.epoch != epoch:
                return
            radius = max(wanted, _PREDICTED_RADIUS_DECAY * self._state.predicted_radius_px)
            self._state.predicted_radius_px = min(
                max(radius, _PREDICTED_RADIUS_MIN_PX), _PREDICTED_RADIUS_MAX_PX
            )

    def _refresh_cover(
        self,
        model: _Model,
        motion_hint_px: tuple[float, float] | None,
        image_size: tuple[int, int],
    ) -> tuple[int, int, int, int] | None:
        """When the ROI, growing or shrinking as over the last two good frames, will reach the
        size change that refreshes the template in this frame: the rectangle the new
        template's square needs searched (else None)."""
        with self._state_lock:
            good, before = self._state.last_good, self._state.previous_good
        if motion_hint_px is None or good is None or good.corners_px is None:
            return None
        if before is None or before.corners_px is None or good.pixel is None:
            return None
        area = _area(good.corners_px)
        trend = min(max(area / max(_area(before.corners_px), 1e-9), 0.5), 2.0)
        ratio = area * trend / max(_area(model.template.roi_corners_px), 1e-9)
        near = _REFRESH_AREA_RATIO / _REFRESH_NEAR
        if 1.0 / near < ratio < near:
            return None
        side = max(_corner_extent(good.corners_px) * math.sqrt(trend), self._vision.roi_size_px)
        half = side / 2.0 + _CROP_MARGIN_PX + _PREDICTED_RADIUS_MAX_PX
        x = good.pixel[0] + motion_hint_px[0]
        y = good.pixel[1] + motion_hint_px[1]
        return _clip_rect(x - half, y - half, x + half, y + half, *image_size)

    def _refresh(
        self,
        gray: np.ndarray,
        model: _Model,
        result: TrackResult,
        found: _Detections | None = None,
    ) -> _Model | None:
        """A new template from this frame when the target's look has drifted from it.

        SIFT is scale-invariant only so far: approaching the panel the button grows 2–3× and
        the touch-time keypoints stop matching. When the ROI's size has changed a lot, or the
        inliers have fallen well below the first fix's, the new template takes the ROI where
        the homography puts it now, so the touched point carries over.
        """
        assert result.corners_px is not None and result.pixel is not None
        template = model.template
        # Each resolution has its own first fix: the half-resolution pass finds fewer inliers.
        with self._state_lock:
            references = self._state.reference_inliers
            reference = references.setdefault(result.half_resolution, result.quality.inliers)
        ratio = _area(result.corners_px) / max(_area(template.roi_corners_px), 1e-9)
        resized = not 1.0 / _REFRESH_AREA_RATIO < ratio < _REFRESH_AREA_RATIO
        fading = result.quality.inliers < _REFRESH_INLIER_FRACTION * reference
        if not (resized or fading) or result.quality.inliers < 2 * self._vision.min_inliers:
            return None  # no need, or not confident enough to take a new template
        extent = result.corners_px.max(axis=0) - result.corners_px.min(axis=0)
        side = float(max(extent.max(), self._vision.roi_size_px))
        return self._build(gray, result.pixel, result.corners_px, side, template.version + 1, found)

    def relocate(self, result: TrackResult, pixel: tuple[float, float]) -> None:
        """Drop ``result`` as a false lock: the target is at ``pixel`` instead (by other
        evidence). The next ``track`` searches its whole window around there and results still
        in flight are dropped. Ignored once the template has changed (that lock is gone).
        """
        if result.homography is None or result.pixel is None or result.corners_px is None:
            return
        dx, dy = pixel[0] - result.pixel[0], pixel[1] - result.pixel[1]
        shift = np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])
        moved = replace(
            result,
            pixel=(float(pixel[0]), float(pixel[1])),
            corners_px=result.corners_px + np.array([dx, dy]),
            homography=shift @ result.homography,
        )
        with self._state_lock:
            if self._model is None or self._model.template.version != result.template_version:
                return  # re-selected, cleared or refreshed since: that lock is gone already
            self._state.epoch += 1
            self._state.last = TrackResult(quality=TrackQuality(tracked=False))
            self._state.last_good = moved
            self._state.previous_good = None
            self._state.predicted_radius_px = _PREDICTED_RADIUS_MAX_PX

    def redetect(self, image: np.ndarray) -> TrackResult:
        """Search the whole frame (slow); on success the next ``track`` continues from here.

        The result is only adopted while the tracker is still lost for the same target, so a
        late answer never overrides newer tracking.
        """
        gray = to_gray(image)
        height, width = gray.shape
        with self._state_lock:
            epoch = self._state.epoch
            model = self._model
        if model is None:
            return TrackResult(quality=TrackQuality(tracked=False), full_frame=True)
        with self._redetect_lock:
            plan = _SearchPlan((0, 0, width, height), full_frame=True)
            result, _ = self._match(gray, model, self._redetect_sift, plan)
        if result.tracked:
            self._store(epoch, result, only_if_lost=True, model=model)
        return result

    def _store(self, epoch: int, result: TrackResult, only_if_lost: bool, model: _Model) -> None:
        with self._state_lock:
            if self._state.epoch != epoch or self._model is not model:
                return  # cleared, re-selected or refreshed meanwhile
            if only_if_lost and self._state.last is not None and self._state.last.tracked:
                return
            self._state.last = result
            if result.tracked:
                self._state.previous_good = self._state.last_good
                self._state.last_good = result

    def _guided_matches(
        self,
        template: Template,
        homography: np.ndarray,
        frame_pts: np.ndarray,
        frame_desc: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(template indices, frame pixels, their distances from where the first homography puts
        the template keypoints) matched near there.

        The ratio test against the whole template throws away keypoints on repeated structure
        (the rings of neighbouring buttons look alike); once the position is known, the
        look-alikes are far away and a ratio test among the spatial neighbours is unambiguous.
        """
        proj = cv2.perspectiveTransform(
            template.points_px.reshape(-1, 1, 2).astype(float), homography
        ).reshape(-1, 2)
        if not np.all(np.isfinite(proj)):
            return None
        radius = _GUIDED_RADIUS_FACTOR * self._vision.ransac_reproj_px
        gap = proj[:, None, :] - frame_pts[None, :, :]
        near = np.einsum("mnk,mnk->mn", gap, gap) <= radius * radius
        if not near.any():
            return None
        # Descriptor distances only for the spatially plausible pairs: a few per keypoint.
        t_cand, f_cand = np.nonzero(near)
        f_desc = np.asarray(frame_desc, dtype=np.float32)
        dist = np.linalg.norm(template.descriptors[t_cand] - f_desc[f_cand], axis=1)
        order = np.lexsort((dist, t_cand))
        t_cand, f_cand, dist = t_cand[order], f_cand[order], dist[order]
        first = np.flatnonzero(np.r_[True, t_cand[1:] != t_cand[:-1]])
        nxt = np.minimum(first + 1, len(t_cand) - 1)
        has_second = (first + 1 < len(t_cand)) & (t_cand[nxt] == t_cand[first])
        d1 = dist[first]
        d2 = np.where(has_second, dist[nxt], np.inf)
        ok = (d1 < self._vision.ratio_test * d2) & (d1 < _GUIDED_MAX_DIST)
        t_idx, f_idx, d1 = t_cand[first][ok], f_cand[first][ok], d1[ok]
        # One template keypoint per frame keypoint: keep the closest descriptor.
        keep = np.zeros(len(t_idx), dtype=bool)
        by_dist = np.argsort(d1)
        _, unique_first = np.unique(f_idx[by_dist], return_index=True)
        keep[by_dist[unique_first]] = True
        if keep.sum() < 4:
            return None
        t_idx, f_idx = t_idx[keep], f_idx[keep]
        return t_idx, frame_pts[f_idx], np.linalg.norm(proj[t_idx] - frame_pts[f_idx], axis=1)

    def _match(
        self, gray: np.ndarray, model: _Model, sift: _Sift, plan: _SearchPlan
    ) -> tuple[TrackResult, _Detections | None]:
        """The target where ``plan`` looks, and (with its ``cover``) every keypoint SIFT found
        there; ``sift`` is the calling path's own detector."""
        window, full_frame, half = plan.window, plan.full_frame, plan.half
        predicted_px, cover, radius_px = plan.predicted_px, plan.cover, plan.radius_px
        if full_frame:
            template, matcher = self._coarse(model)
        elif half is not None:
            template, matcher = half
        else:
            template, matcher = model.template, model.track_matcher
        lost = TrackResult(
            quality=TrackQuality(tracked=False),
            window=window,
            full_frame=full_frame,
            template_version=template.version,
        )
        x0, y0, x1, y1 = window
        if x1 - x0 < 16 or y1 - y0 < 16:
            return lost, None
        # SIFT's cost grows with the area (and OpenCV's SIFT doubles the image first): the
        # window is resampled to at most the configured side, the whole frame to the
        # template's resolution, so both see the target at about the template's scale.
        shrink = template.scale if full_frame else self._sift_scale(max(x1 - x0, y1 - y0))
        if half is not None:
            shrink *= half[0].scale / model.template.scale
        if predicted_px is not None:
            # Only the box the predicted keypoints span can hold their matches: SIFT runs
            # over it (at the window's resolution), about half the window's area.
            x0, y0, x1, y1 = _predicted_box(predicted_px, window, radius_px)
            if cover is not None:
                x0, y0 = min(x0, cover[0]), min(y0, cover[1])
                x1, y1 = max(x1, cover[2]), max(y1, cover[3])
            if x1 - x0 < 16 or y1 - y0 < 16:
                return lost, None
        crop = gray[y0:y1, x0:x1]
        keep_all = cover is not None
        near = None if predicted_px is None or keep_all else predicted_px - np.array([x0, y0])
        keypoints, descriptors, frame_pts = _detect(sift, crop, shrink, near, radius_px)
        if descriptors is None or len(keypoints) < 4:
            return lost, None
        frame_pts += np.array([x0, y0])
        descriptors = np.asarray(descriptors, dtype=np.float32)
        found = _Detections(frame_pts, descriptors, (x0, y0, x1, y1), shrink) if keep_all else None
        if keep_all and predicted_px is not None:
            # Kept for the new template, but matched only where a template keypoint can be,
            # as on any other frame (the refresh frame would otherwise match all of them).
            gap = frame_pts[:, None, :] - predicted_px[None, :, :]
            near_any = np.min(np.einsum("fpk,fpk->fp", gap, gap), axis=1) <= radius_px**2
            frame_pts, descriptors = frame_pts[near_any], descriptors[near_any]
            if len(frame_pts) < 4:
                return lost, found
        return self._locate(template, matcher, frame_pts, descriptors, lost), found

    def _locate(
        self,
        template: Template,
        matcher: cv2.FlannBasedMatcher,
        frame_pts: np.ndarray,
        descriptors: np.ndarray,
        lost: TrackResult,
    ) -> TrackResult:
        """Match the keypoints to the template; the homography, trimmed, and its evidence."""
        window, full_frame = lost.window, lost.full_frame
        knn = matcher.knnMatch(descriptors, k=2)
        best: dict[int, tuple[float, int]] = {}
        ratio = self._vision.ratio_test
        for pair in knn:
            if len(pair) < 2 or pair[0].distance >= ratio * pair[1].distance:
                continue
            m = pair[0]
            # One frame keypoint per template keypoint: repeated texture maps many to one.
            if m.trainIdx not in best or m.distance < best[m.trainIdx][0]:
                best[m.trainIdx] = (m.distance, m.queryIdx)
        n_matches = len(best)
        if n_matches < 4:
            return replace(lost, quality=TrackQuality(tracked=False, matches=n_matches))
        train_idx = np.fromiter(best.keys(), dtype=int, count=n_matches)
        query_idx = np.fromiter((q for _, q in best.values()), dtype=int, count=n_matches)
        tidx = train_idx
        src = template.points_px[tidx]
        dst = frame_pts[query_idx]
        homography, inlier_mask = cvcompat.find_homography(
            src.reshape(-1, 1, 2),
            dst.reshape(-1, 1, 2),
            cv2.RANSAC,
            self._vision.ransac_reproj_px,
            max_iters=2000,
            confidence=0.995,
        )
        if homography is None or inlier_mask is None:
            return replace(lost, quality=TrackQuality(tracked=False, matches=n_matches))
        inl = inlier_mask.ravel().astype(bool)
        guided = self._guided_matches(template, homography, frame_pts, descriptors)
        if guided is not None:
            g_tidx, g_dst, g_miss = guided
            # The first fit is RANSAC's: it tells the guided matches' inliers as a second
            # RANSAC would, and the robust fit below re-estimates the model from them.
            g_inl = g_miss <= self._vision.ransac_reproj_px
            if int(g_inl.sum()) > int(inl.sum()):
                src, dst, tidx, inl = template.points_px[g_tidx], g_dst, g_tidx, g_inl
        homography, keep = fit_robust(
            src[inl],
            dst[inl],
            homography,
            self._vision.ransac_reproj_px,
            np.asarray(template.pixel, dtype=float),
        )
        src_in, dst_in, idx_in = src[inl][keep], dst[inl][keep], tidx[inl][keep]
        proj = cv2.perspectiveTransform(src_in.reshape(-1, 1, 2), homography).reshape(-1, 2)
        n_inliers = len(src_in)
        err = (
            float(np.sqrt(np.mean(np.sum((proj - dst_in) ** 2, axis=1)))) if n_inliers else math.inf
        )
        corners = cv2.perspectiveTransform(
            template.roi_corners_px.reshape(-1, 1, 2), homography
        ).reshape(-1, 2)
        pixel_arr = cv2.perspectiveTransform(
            np.array([[template.pixel]], dtype=float), homography
        ).reshape(2)
        area_ratio = _area(corners) / max(_area(template.roi_corners_px), 1e-9)
        sane = (
            _convex(corners)
            and 1.0 / _MAX_AREA_RATIO < area_ratio < _MAX_AREA_RATIO
            and bool(np.all(np.isfinite(pixel_arr)))
        )
        tracked = sane and n_inliers >= self._vision.min_inliers
        return TrackResult(
            quality=TrackQuality(
                tracked=tracked, inliers=n_inliers, matches=n_matches, reproj_error_px=err
            ),
            pixel=(float(pixel_arr[0]), float(pixel_arr[1])) if tracked else None,
            corners_px=corners if tracked else None,
            homography=homography if tracked else None,
            matched_px=dst_in,
            template_px=src_in,
            # Re-detection keypoints are the coarse template's: no identity across frames.
            template_idx=np.full(len(idx_in), -1) if full_frame else idx_in,
            window=window,
            full_frame=full_frame,
            template_version=template.version,
        )
