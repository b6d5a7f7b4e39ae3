"""SIFT tracker on a synthetic planar panel warped by known homographies."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import cv2
import numpy as np
import pytest

from tests.vision.label_glyphs import put_label
from wheelarm.config import VisionConfig
from wheelarm.vision.sift_tracker import SiftTracker, TrackResult

TEXTURE_SIZE = (1400, 1000)


def panel_texture(seed: int) -> tuple[np.ndarray, list[tuple[int, int, int]]]:
    """A wall with a brushed plate of six ringed, labelled buttons; returns (BGR, buttons)."""
    rng = np.random.default_rng(seed)
    w, h = TEXTURE_SIZE
    wall = cv2.resize(rng.normal(0, 1, (h // 4, w // 4)), (w, h), interpolation=cv2.INTER_CUBIC)
    wall = cv2.GaussianBlur(wall, (0, 0), 3) * 25 + rng.normal(0, 6, (h, w))
    grey = np.clip(150 + wall, 0, 255)
    img = np.clip(np.dstack([grey * 0.95, grey, grey * 1.05]), 0, 255).astype(np.uint8)
    px0, py0, px1, py1 = 400, 250, 1000, 750
    brushed = cv2.blur(rng.normal(0, 1, (py1 - py0, px1 - px0)), (41, 1)) * 40
    img[py0:py1, px0:px1] = np.clip(185 + brushed, 0, 255).astype(np.uint8)[..., None]
    cv2.rectangle(img, (px0, py0), (px1, py1), (90, 90, 90), 3)
    buttons = []
    for i in range(6):
        cx, cy = px0 + 130 + (i % 3) * 170, py0 + 150 + (i // 3) * 200
        r = 38
        cv2.circle(img, (cx, cy), r + 8, (60, 60, 60), -1, cv2.LINE_AA)
        cv2.circle(img, (cx, cy), r, (215, 215, 210), -1, cv2.LINE_AA)
        cv2.circle(img, (cx, cy), r - 6, (170, 170, 165), 2, cv2.LINE_AA)
        put_label(img, str(i + 1), (cx + 55, cy + 12), 1.1, (30, 30, 30))
        buttons.append((cx, cy, r + 8))
    for sx, sy in [
        (px0 + 20, py0 + 20),
        (px1 - 20, py0 + 20),
        (px0 + 20, py1 - 20),
        (px1 - 20, py1 - 20),
    ]:
        cv2.circle(img, (sx, sy), 7, (80, 80, 80), -1, cv2.LINE_AA)
        cv2.line(img, (sx - 5, sy), (sx + 5, sy), (200, 200, 200), 2)
    return img, buttons


def view(
    tx: float, ty: float, scale: float, rot_rad: float, px: float = 0.0, py: float = 0.0
) -> np.ndarray:
    """Homography texture → 640×480 image: similarity about the centre plus perspective."""
    c, s = np.cos(rot_rad) * scale, np.sin(rot_rad) * scale
    sim = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    persp = np.array([[1, 0, 0], [0, 1, 0], [px, py, 1.0]])
    to_centre = np.array([[1, 0, -TEXTURE_SIZE[0] / 2], [0, 1, -TEXTURE_SIZE[1] / 2], [0, 0, 1]])
    to_image = np.array([[1, 0, 320 + tx], [0, 1, 240 + ty], [0, 0, 1.0]])
    return to_image @ sim @ persp @ to_centre


def warp_bilinear(texture: np.ndarray, homography: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Bilinear texture → image warp at full precision, reflected at the border.

    ``cv2.warpPerspective`` rounds source positions to 1/32 px on OpenCV 4 but not on 5 (a few
    grey levels apart, enough to change which keypoints a frame has): here the four neighbours
    come from nearest-pixel remaps (exact on both) and the weights from the float64 positions,
    so both draw the same frames.
    """
    w, h = size
    inv = np.linalg.inv(homography)
    xs = np.arange(w, dtype=np.float64)[None, :]
    ys = np.arange(h, dtype=np.float64)[:, None]
    den = inv[2, 0] * xs + inv[2, 1] * ys + inv[2, 2]
    sx = (inv[0, 0] * xs + inv[0, 1] * ys + inv[0, 2]) / den
    sy = (inv[1, 0] * xs + inv[1, 1] * ys + inv[1, 2]) / den
    x0, y0 = np.floor(sx), np.floor(sy)
    fx = (sx - x0).astype(np.float32)[..., None]
    fy = (sy - y0).astype(np.float32)[..., None]
    x0, y0 = x0.astype(np.float32), y0.astype(np.float32)

    def at(mx: np.ndarray, my: np.ndarray) -> np.ndarray:
        near = cv2.remap(texture, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REFLECT)
        return near.astype(np.float32)

    top, right = at(x0, y0), at(x0 + 1, y0)
    bottom, corner = at(x0, y0 + 1), at(x0 + 1, y0 + 1)
    top += (right - top) * fx
    bottom += (corner - bottom) * fx
    top += (bottom - top) * fy
    return np.rint(top).astype(np.uint8)


def render(texture: np.ndarray, homography: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    img = warp_bilinear(texture, homography, (640, 480))
    return np.clip(img + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8)


def project(homography: np.ndarray, points: np.ndarray) -> np.ndarray:
    pts = np.asarray(points, dtype=float).reshape(-1, 1, 2)
    return cv2.perspectiveTransform(pts, homography).reshape(-1, 2)


@pytest.fixture(scope="module")
def scene() -> tuple[np.ndarray, list[tuple[int, int, int]]]:
    return panel_texture(1)


def test_follows_a_planar_target_under_homography_motion(scene) -> None:
    texture, buttons = scene
    rng = np.random.default_rng(0)
    vision = VisionConfig()
    tracker = SiftTracker(vision)
    h0 = view(0, 0, 0.6, 0.0)
    bx, by, _ = buttons[4]  # a plain button centre: the template must grow to find features
    touch = project(h0, [(bx, by)])[0]
    template = tracker.select(render(texture, h0, rng), (touch[0], touch[1]))
    assert template.side_px > vision.roi_size_px
    # The ROI corners are a plane patch: their texture coordinates follow the true homography.
    roi_tex = project(np.linalg.inv(h0), template.roi_corners_px)
    errors = []
    # Template keypoints are in the coordinates of the frame each template was taken from.
    template_views = {template.version: h0}
    for k in range(1, 31):
        hk = view(3.0 * k, -2.0 * k, 0.6 * (1 + 0.012 * k), 0.006 * k, 1e-5 * k, -7e-6 * k)
        current = tracker.template
        assert current is not None
        result = tracker.track(render(texture, hk, rng))
        assert result.template_version == current.version
        assert result.tracked, f"lost at frame {k}: {result.quality}"
        assert result.pixel is not None and result.corners_px is not None
        truth = project(hk, [(bx, by)])[0]
        errors.append(float(np.linalg.norm(np.subtract(result.pixel, truth))))
        np.testing.assert_allclose(result.corners_px, project(hk, roi_tex), atol=8.0)
        x0, y0, x1, y1 = result.window
        assert x0 <= truth[0] <= x1 and y0 <= truth[1] <= y1
        assert (x1 - x0) * (y1 - y0) < 0.5 * 640 * 480  # a window, not the frame
        assert result.quality.inliers >= vision.min_inliers
        assert len(result.matched_px) == result.quality.inliers
        np.testing.assert_array_equal(current.points_px[result.template_idx], result.template_px)
        # Inlier keypoints map from the template to the frame consistently with the truth.
        h_template = template_views[result.template_version]
        mapped = project(hk @ np.linalg.inv(h_template), result.template_px)
        assert np.median(np.linalg.norm(mapped - result.matched_px, axis=1)) < 1.5
        refreshed = tracker.template
        assert refreshed is not None
        template_views.setdefault(refreshed.version, hk)
    assert max(errors) < 2.5
    assert float(np.mean(errors)) < 1.0


def test_loss_is_reported_and_redetection_recovers(scene) -> None:
    texture, buttons = scene
    rng = np.random.default_rng(1)
    tracker = SiftTracker(VisionConfig())
    h0 = view(0, 0, 0.6, 0.0)
    bx, by, _ = buttons[1]
    touch = project(h0, [(bx, by)])[0]
    tracker.select(render(texture, h0, rng), (touch[0], touch[1]))

    covered = tracker.track(np.full((480, 640, 3), 20, np.uint8))  # lens covered
    assert not covered.tracked and covered.pixel is None
    assert tracker.last is covered

    far = view(-190, 130, 0.5, -0.12, 4e-5, 0.0)  # jumped far outside the search window
    far_img = render(texture, far, rng)
    assert not tracker.track(far_img).tracked
    found = tracker.redetect(far_img)
    assert found.tracked and found.full_frame
    assert found.pixel is not None
    truth = project(far, [(bx, by)])[0]
    assert np.linalg.norm(np.subtract(found.pixel, truth)) < 2.0

    nxt = view(-186, 127, 0.51, -0.11, 4e-5, 0.0)
    again = tracker.track(render(texture, nxt, rng))
    assert again.tracked and not again.full_frame and again.pixel is not None
    assert np.linalg.norm(np.subtract(again.pixel, project(nxt, [(bx, by)])[0])) < 2.0


def test_motion_hint_moves_the_search_window(scene) -> None:
    texture, buttons = scene
    rng = np.random.default_rng(2)
    h0 = view(0, 0, 0.6, 0.0)
    bx, by, _ = buttons[0]
    touch = tuple(project(h0, [(bx, by)])[0])
    first = render(texture, h0, rng)
    jumped = view(300, 0, 0.6, 0.0)  # the arm swung: 300 px in one frame
    img = render(texture, jumped, rng)
    blind, hinted = SiftTracker(VisionConfig()), SiftTracker(VisionConfig())
    blind.select(first, touch)
    hinted.select(first, touch)
    assert hinted.predicted_window((640, 480), (300.0, 0.0)) != blind.predicted_window((640, 480))
    assert not blind.track(img).tracked
    result = hinted.track(img, motion_hint_px=(300.0, 0.0))
    assert result.tracked and result.pixel is not None
    assert np.linalg.norm(np.subtract(result.pixel, project(jumped, [(bx, by)])[0])) < 2.0


def test_relocate_sends_the_search_where_other_evidence_puts_the_target(scene) -> None:
    """A fix the map disagrees with is dropped: the tracker searches where the map puts the
    target, even 300 px away, and a relocate for a replaced template changes nothing."""
    texture, buttons = scene
    rng = np.random.default_rng(5)
    tracker = SiftTracker(VisionConfig())
    h0 = view(0, 0, 0.6, 0.0)
    bx, by, _ = buttons[1]
    tracker.select(render(texture, h0, rng), tuple(project(h0, [(bx, by)])[0]))
    fix = tracker.track(render(texture, view(4, 0, 0.6, 0.0), rng))
    assert fix.tracked and fix.pixel is not None
    jumped = view(304, 0, 0.6, 0.0)
    truth = project(jumped, [(bx, by)])[0]
    tracker.relocate(fix, (float(truth[0]), float(truth[1])))
    assert tracker.last is not None and not tracker.last.tracked
    window = tracker.predicted_window((640, 480))
    assert window is not None and window[0] < truth[0] < window[2]
    result = tracker.track(render(texture, jumped, rng))
    assert result.tracked and result.pixel is not None
    assert np.linalg.norm(np.subtract(result.pixel, truth)) < 2.0

    stale = replace(result, template_version=result.template_version + 1)
    tracker.relocate(stale, (10.0, 10.0))
    assert tracker.last is result


def test_late_redetection_does_not_override_newer_tracking(scene) -> None:
    texture, buttons = scene
    rng = np.random.default_rng(3)
    tracker = SiftTracker(VisionConfig())
    h0 = view(0, 0, 0.6, 0.0)
    bx, by, _ = buttons[2]
    tracker.select(render(texture, h0, rng), tuple(project(h0, [(bx, by)])[0]))
    old_frame = render(texture, view(-150, 100, 0.6, 0.0), rng)
    current = tracker.track(render(texture, view(4, 3, 0.6, 0.0), rng))
    assert current.tracked
    stale = tracker.redetect(old_frame)  # finished after the tracker had moved on
    assert stale.tracked
    assert tracker.last is current


def test_tracking_and_redetection_run_concurrently(scene) -> None:
    texture, buttons = scene
    rng = np.random.default_rng(4)
    tracker = SiftTracker(VisionConfig())
    h0 = view(0, 0, 0.6, 0.0)
    bx, by, _ = buttons[3]
    tracker.select(render(texture, h0, rng), tuple(project(h0, [(bx, by)])[0]))
    frames = [(view(2.0 * k, 1.0 * k, 0.6, 0.0)) for k in range(1, 9)]
    images = [render(texture, h, rng) for h in frames]
    with ThreadPoolExecutor(max_workers=1) as pool:
        background = pool.submit(tracker.redetect, images[0])
        results = [tracker.track(img) for img in images]
        assert background.result().tracked
    for h, r in zip(frames, results, strict=True):
        assert r.tracked and r.pixel is not None
        assert np.linalg.norm(np.subtract(r.pixel, project(h, [(bx, by)])[0])) < 2.5


def test_select_rejects_bad_touches() -> None:
    tracker = SiftTracker(VisionConfig())
    flat = np.full((480, 640, 3), 128, np.uint8)
    with pytest.raises(ValueError, match="outside"):
        tracker.select(flat, (700.0, 10.0))
    with pytest.raises(ValueError, match="features"):
        tracker.select(flat, (320.0, 240.0))
    assert not tracker.has_target
    result = tracker.track(flat)
    assert not result.tracked


def test_clear_forgets_the_target(scene) -> None:
    texture, buttons = scene
    rng = np.random.default_rng(5)
    tracker = SiftTracker(VisionConfig())
    h0 = view(0, 0, 0.6, 0.0)
    bx, by, _ = buttons[0]
    img = render(texture, h0, rng)
    tracker.select(img, tuple(project(h0, [(bx, by)])[0]))
    tracker.clear()
    assert not tracker.has_target and tracker.last is None
    assert not tracker.track(img).tracked
    assert not tracker.redetect(img).tracked


def test_follows_a_target_that_grows_past_the_sift_budget(scene) -> None:
    """Approaching the panel: the window outgrows the SIFT budget and is searched shrunk."""
    texture, buttons = scene
    rng = np.random.default_rng(6)
    vision = VisionConfig()
    tracker = SiftTracker(vision)
    bx, by, _ = buttons[1]
    h0 = view(0, 0, 0.45, 0.0)
    tracker.select(render(texture, h0, rng), tuple(project(h0, [(bx, by)])[0]))
    grown = False
    for k in range(1, 26):
        hk = view(0, 0, 0.45 * (1.05**k), 0.0)  # 3.4× larger at the end
        result = tracker.track(render(texture, hk, rng))
        assert result.tracked, f"lost at frame {k}"
        x0, y0, x1, y1 = result.window
        grown |= max(x1 - x0, y1 - y0) > vision.sift_max_side_px / 0.9
        truth = project(hk, [(bx, by)])[0]
        assert np.linalg.norm(np.subtract(result.pixel, truth)) < 2.5
    assert grown


def test_guided_matches_count_only_within_the_ransac_tolerance_of_the_first_fit(
    scene, monkeypatch
) -> None:
    """The guided matches replace the first fit's only as its inliers: a match the first
    (RANSAC) fit puts farther off than the RANSAC tolerance never reaches the final fit."""
    texture, buttons = scene
    rng = np.random.default_rng(1)
    tracker = SiftTracker(VisionConfig())
    tol = VisionConfig().ransac_reproj_px
    h0 = view(0, 0, 0.6, 0.0)
    bx, by, _ = buttons[4]
    touch = project(h0, [(bx, by)])[0]
    tracker.select(render(texture, h0, rng), (touch[0], touch[1]))
    real = SiftTracker._guided_matches
    planted: list[np.ndarray] = []

    def with_a_bad_match(self, template, homography, frame_pts, frame_desc):
        t_idx, pixels, miss = real(self, template, homography, frame_pts, frame_desc)
        # A template keypoint matched 1.5 tolerances from where the first fit puts it.
        spare = np.setdiff1d(np.arange(len(template.points_px)), t_idx)[0]
        at = cv2.perspectiveTransform(template.points_px[[spare]].reshape(-1, 1, 2), homography)
        bad = at.reshape(2) + np.array([1.5 * tol, 0.0])
        planted.append(bad)
        return np.r_[t_idx, spare], np.vstack([pixels, bad]), np.r_[miss, 1.5 * tol]

    monkeypatch.setattr(SiftTracker, "_guided_matches", with_a_bad_match)
    for k in range(1, 6):
        hk = view(3.0 * k, -2.0 * k, 0.6, 0.0)
        result = tracker.track(render(texture, hk, rng))
        assert result.tracked, f"lost at frame {k}"
        truth = project(hk, [(bx, by)])[0]
        assert np.linalg.norm(np.subtract(result.pixel, truth)) < 1.0
        gap = np.linalg.norm(result.matched_px - planted[-1], axis=1)
        assert gap.min() > 1e-6, f"the planted match was kept at frame {k}"
        assert result.quality.inliers >= 2 * VisionConfig().min_inliers


def test_a_refresh_takes_the_frame_own_keypoints_and_redetection_still_works(
    scene, monkeypatch
) -> None:
    """Approaching with the arm's motion known, the template is refreshed from the keypoints
    the frame's search already found (one SIFT pass per frame, no spike), and a later
    full-frame re-detection works from the refreshed template."""
    import wheelarm.vision.sift_tracker as sift_tracker

    texture, buttons = scene
    rng = np.random.default_rng(6)
    cv2.setRNGSeed(6)  # RANSAC draws from OpenCV's global RNG: not from earlier tests' state
    tracker = SiftTracker(VisionConfig())
    bx, by, _ = buttons[1]
    h0 = view(0, 0, 0.45, 0.0)
    tracker.select(render(texture, h0, rng), tuple(project(h0, [(bx, by)])[0]))
    passes: list[int] = []  # at full resolution
    half_passes: list[int] = []  # the half-resolution first pass and its template
    in_half = [False]
    real_detect = sift_tracker._detect
    real_half_pass = SiftTracker._half_pass

    def counted(*args: object, **kwargs: object) -> object:
        (half_passes if in_half[0] else passes)[-1] += 1
        return real_detect(*args, **kwargs)  # type: ignore[arg-type]

    def half_pass(*args: object, **kwargs: object) -> object:
        in_half[0] = True
        try:
            return real_half_pass(*args, **kwargs)  # type: ignore[arg-type]
        finally:
            in_half[0] = False

    monkeypatch.setattr(sift_tracker, "_detect", counted)
    monkeypatch.setattr(SiftTracker, "_half_pass", half_pass)
    refresh_passes = []
    for k in range(1, 26):
        hk = view(0, 0, 0.45 * (1.05**k), 0.0)  # 3.4× larger at the end
        passes.append(0)
        half_passes.append(0)
        version = tracker.template.version if tracker.template else -1
        result = tracker.track(render(texture, hk, rng), motion_hint_px=(0.0, 0.0))
        assert result.tracked, f"lost at frame {k}"
        truth = project(hk, [(bx, by)])[0]
        assert np.linalg.norm(np.subtract(result.pixel, truth)) < 2.5
        template = tracker.template
        if template is not None and template.version != version:
            # Grown past the ROI: too few keypoints in the ROI's own square.
            extent = np.ptp(template.roi_corners_px, axis=0).max()
            grown = template.side_px > max(extent, VisionConfig().roi_size_px) + 1e-6
            refresh_passes.append((passes[-1], grown))
    assert len(refresh_passes) >= 3, "the template was not refreshed while approaching"
    # A refresh needs a pass of its own only when the new template must grow beyond the ROI's
    # square (how often depends on RANSAC's draws and OpenCV's version).
    assert all(n == 1 or grown for n, grown in refresh_passes), refresh_passes
    assert any(n == 1 for n, _ in refresh_passes), refresh_passes
    assert max(passes) <= 2, f"SIFT passes per frame: {passes}"
    # The half-resolution copy of a new template is built once, with the frame's pass.
    assert max(half_passes) <= 2, f"half-resolution passes per frame: {half_passes}"

    far = view(-60, 40, 0.45 * 1.05**25, 0.05)
    far_img = render(texture, far, rng)
    assert not tracker.track(np.full((480, 640, 3), 20, np.uint8)).tracked
    found = tracker.redetect(far_img)
    assert found.tracked and found.pixel is not None
    assert np.linalg.norm(np.subtract(found.pixel, project(far, [(bx, by)])[0])) < 3.0


def test_frames_are_searched_at_half_resolution_first(scene, monkeypatch) -> None:
    """With the arm's motion predicting the keypoints, a frame is searched at half resolution
    (a quarter of SIFT's cost); one whose half-resolution pass finds too few inliers is searched
    at full resolution on the same frame, and the next few frames go straight there."""
    import wheelarm.vision.sift_tracker as sift_tracker

    texture, buttons = scene
    bx, by, _ = buttons[2]
    h0 = view(0, 0, 0.6, 0.0)

    def follow(tracker: SiftTracker, seed: int) -> list[TrackResult]:
        rng = np.random.default_rng(seed)
        cv2.setRNGSeed(seed)
        tracker.select(render(texture, h0, rng), tuple(project(h0, [(bx, by)])[0]))
        results = []
        for k in range(1, 13):
            hk = view(3.0 * k, 2.0 * k, 0.6, 0.01 * k)
            result = tracker.track(render(texture, hk, rng), motion_hint_px=(3.0, 2.0))
            assert result.tracked and result.pixel is not None, f"lost at frame {k}"
            truth = project(hk, [(bx, by)])[0]
            assert np.linalg.norm(np.subtract(result.pixel, truth)) < 2.0
            results.append(result)
        return results

    quick = follow(SiftTracker(VisionConfig()), 8)
    # How many frames this fine texture leaves to full resolution depends on OpenCV's version
    # (on the simulator's panels most are found at half resolution: the pipeline test).
    halves = [r for r in quick if r.half_resolution]
    assert halves
    assert all(r.quality.inliers >= 2 * VisionConfig().min_inliers for r in halves)

    # Never enough at half resolution: each frame is still found, at full resolution, and the
    # half-resolution pass is only tried again after the pause.
    monkeypatch.setattr(sift_tracker, "_HALF_MIN_INLIERS_FACTOR", 1000)
    tried: list[bool] = []
    real_match = SiftTracker._match

    def match(self, gray, model, sift, plan):  # type: ignore[no-untyped-def]
        tried[-1] |= plan.half is not None
        return real_match(self, gray, model, sift, plan)

    monkeypatch.setattr(SiftTracker, "_match", match)
    real_track = SiftTracker.track

    def track(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        tried.append(False)
        return real_track(self, *args, **kwargs)

    monkeypatch.setattr(SiftTracker, "track", track)
    full = follow(SiftTracker(VisionConfig()), 8)
    assert not any(r.half_resolution for r in full)
    pause = sift_tracker._HALF_PAUSE_FRAMES
    assert tried == [k % (pause + 1) == 0 for k in range(len(tried))], tried


@pytest.mark.parametrize("half_resolution", [False, True])
def test_the_match_radius_follows_how_far_off_the_prediction_was(
    scene, monkeypatch, half_resolution: bool
) -> None:
    """Accurate motion hints narrow the searched box (SIFT's cost goes with its area); a hint
    off by more than the radius still finds the target and widens it for the next frame. The
    same with or without the half-resolution first pass (its template build searches no
    predicted keypoints and is left out)."""
    import wheelarm.vision.sift_tracker as sift_tracker

    if not half_resolution:
        monkeypatch.setattr(SiftTracker, "_half_pass", lambda *args, **kwargs: None)

    texture, buttons = scene
    rng = np.random.default_rng(7)
    cv2.setRNGSeed(7)
    tracker = SiftTracker(VisionConfig())
    bx, by, _ = buttons[2]
    h0 = view(0, 0, 0.6, 0.0)
    tracker.select(render(texture, h0, rng), tuple(project(h0, [(bx, by)])[0]))
    calls: list[tuple[bool, float]] = []
    real_detect = sift_tracker._detect

    def recorded(sift, crop, scale, near_px=None, radius_px=8.0):  # type: ignore[no-untyped-def]
        if near_px is not None or not half_resolution:
            calls.append((near_px is not None, radius_px))
        return real_detect(sift, crop, scale, near_px, radius_px)

    monkeypatch.setattr(sift_tracker, "_detect", recorded)

    def step(k: int, hint: tuple[float, float]) -> list[tuple[bool, float]]:
        calls.clear()
        hk = view(4.0 * k, 0, 0.6, 0.0)
        result = tracker.track(render(texture, hk, rng), motion_hint_px=hint)
        assert result.tracked and result.pixel is not None, f"lost at frame {k}"
        truth = project(hk, [(bx, by)])[0]
        assert np.linalg.norm(np.subtract(result.pixel, truth)) < 2.0
        return list(calls)

    first = step(1, (4.0, 0.0))
    assert first == [(True, sift_tracker._PREDICTED_RADIUS_MAX_PX)]
    for k in range(2, 6):
        narrowed = step(k, (4.0, 0.0))
    assert narrowed[0][1] < 0.75 * sift_tracker._PREDICTED_RADIUS_MAX_PX, narrowed
    assert len(narrowed) == 1  # the half-resolution pass, when on, found enough
    # The hint misses by 9 px: found all the same (in the narrow box, or the whole window) ...
    step(6, (4.0 + 9.0, 0.0))
    # ... and the next frame's box is as wide as it gets.
    widened = step(7, (4.0 + 9.0, 0.0))
    assert widened[0] == (True, sift_tracker._PREDICTED_RADIUS_MAX_PX), widened
    # Accurate hints narrow it again, gradually.
    step(8, (4.0, 0.0))
    assert step(9, (4.0, 0.0))[0][1] < sift_tracker._PREDICTED_RADIUS_MAX_PX


def test_the_closed_form_fits_equal_general_least_squares() -> None:
    """Similarity, affine and leave-one-out residuals from the pair moments match lstsq/pinv,
    collinear sources included (they fall back to the general solver)."""
    from wheelarm.vision.robust_fit import fit_affine, fit_similarity, loo_residuals

    rng = np.random.default_rng(3)
    for trial in range(60):
        n = int(rng.integers(3, 50))
        src = rng.uniform(0, 150, (n, 2))
        if trial % 10 == 0:
            src[:, 1] = 2 * src[:, 0] + 1
        dst = src @ rng.normal(0, 0.3, (2, 2)) + src + rng.normal(0, 5, 2)
        dst += rng.normal(0, 0.5, (n, 2))
        ones = np.ones((n, 1))
        design = np.zeros((2 * n, 4))
        design[0::2] = np.column_stack([src[:, 0], -src[:, 1], ones[:, 0], 0 * ones[:, 0]])
        design[1::2] = np.column_stack([src[:, 1], src[:, 0], 0 * ones[:, 0], ones[:, 0]])
        (a, b, tx, ty), *_ = np.linalg.lstsq(design, dst.reshape(-1), rcond=None)
        assert np.allclose(fit_similarity(src, dst)[:2], [[a, -b, tx], [b, a, ty]], atol=1e-6)
        affine_design = np.hstack([src, ones])
        coeffs, *_ = np.linalg.lstsq(affine_design, dst, rcond=None)
        assert np.allclose(fit_affine(src, dst)[:2], coeffs.T, atol=1e-6)
        resid = np.linalg.norm(affine_design @ coeffs - dst, axis=1)
        hat = affine_design @ np.linalg.pinv(affine_design.T @ affine_design) @ affine_design.T
        loo = resid / np.maximum(1.0 - np.diag(hat), 1e-3)
        assert np.allclose(loo_residuals(src, dst), loo, rtol=1e-6, atol=1e-6)


def test_approaching_with_the_arm_s_motion_keeps_the_target(scene) -> None:
    """Eight approaches to 3.4× the touch's size, each template refreshed on the way: the target
    is followed in (nearly) every frame. Templates cut with a thinner descriptor margin lost it
    in 5 of these 200 frames."""
    texture, buttons = scene
    lost = 0
    for seed in range(1, 9):
        rng = np.random.default_rng(seed)
        cv2.setRNGSeed(seed)
        tracker = SiftTracker(VisionConfig())
        bx, by, _ = buttons[seed % 4]
        h0 = view(0, 0, 0.45, 0.0)
        tracker.select(render(texture, h0, rng), tuple(project(h0, [(bx, by)])[0]))
        for k in range(1, 26):
            hk = view(0, 0, 0.45 * 1.05**k, 0.0)
            result = tracker.track(render(texture, hk, rng), motion_hint_px=(0.0, 0.0))
            truth = project(hk, [(bx, by)])[0]
            if result.pixel is None or np.linalg.norm(np.subtract(result.pixel, truth)) > 6.0:
                lost += 1
    assert lost <= 1, f"lost in {lost} of 200 frames"
