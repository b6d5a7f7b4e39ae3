"""Target estimation: plane fit (eq. 5), back-projection (eq. 6–7), the metric target."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from wheelarm.config import CameraModelConfig, VisionConfig
from wheelarm.geometry import rot_x, rot_y
from wheelarm.vision.camera import project_points, undistort_pixels
from wheelarm.vision.lk_corners import TrackedCorners
from wheelarm.vision.panel_layers import surface_layer
from wheelarm.vision.plane_fit import fit_plane, intersect_ray
from wheelarm.vision.target import TargetEstimator, points_in_polygon
from wheelarm.vision.triangulation import KeypointTriangulator

DISTORTED = CameraModelConfig(
    fx=510.0, fy=505.0, cx=322.0, cy=236.0, dist=(-0.2, 0.08, 0.001, -0.002, 0.0)
)


def plane_points(
    rng: np.random.Generator, normal_away: np.ndarray, dist: float, n: int, half_extent: float
) -> np.ndarray:
    """Points on the plane n·X = dist (camera frame), spread over a square patch."""
    u = np.cross(normal_away, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal_away, u)
    ab = rng.uniform(-half_extent, half_extent, (n, 2))
    return dist * normal_away + ab[:, :1] * u + ab[:, 1:] * v


def random_plane(rng: np.random.Generator) -> tuple[np.ndarray, float]:
    n = rot_x(rng.uniform(-0.4, 0.4)) @ rot_y(rng.uniform(-0.4, 0.4)) @ np.array([0.0, 0.0, 1.0])
    return n, float(rng.uniform(0.5, 3.0))


@pytest.mark.parametrize("seed", range(5))
def test_plane_fit_is_exact_without_noise(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n_away, dist = random_plane(rng)
    pts = plane_points(rng, n_away, dist, 50, 0.5 * dist)
    plane = fit_plane(pts, threshold=1e-6, rng=rng)
    assert plane is not None
    # Oriented towards the camera (origin): n = −n_away, d = +dist.
    np.testing.assert_allclose(plane.normal, -n_away, atol=1e-10)
    assert plane.offset == pytest.approx(dist, rel=1e-10)
    assert plane.inliers.all()
    assert plane.rms < 1e-10


@pytest.mark.parametrize("seed", range(5))
def test_plane_fit_is_robust_to_outliers(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    n_away, dist = random_plane(rng)
    good = plane_points(rng, n_away, dist, 70, 0.3 * dist)
    good += rng.normal(0, 0.001 * dist, good.shape)
    bad = good[:30] + rng.normal(0, 0.2 * dist, (30, 3))  # 30 % gross outliers
    pts = np.vstack([good, bad])
    plane = fit_plane(pts, threshold=0.005 * dist, rng=rng)
    assert plane is not None
    angle = np.degrees(np.arccos(np.clip(plane.normal @ -n_away, -1, 1)))
    assert angle < 0.5
    assert plane.offset == pytest.approx(dist, rel=2e-3)
    assert plane.inliers[:70].mean() > 0.95
    far = np.abs(bad @ n_away - dist) > 0.01 * dist
    assert not plane.inliers[70:][far].any()


def test_plane_fit_rejects_degenerate_sets() -> None:
    assert fit_plane(np.zeros((2, 3)), 0.01) is None
    line = np.outer(np.linspace(0, 1, 20), [1.0, 2.0, 3.0])
    assert fit_plane(line, 0.01) is None


def test_projection_matches_opencv_and_undistortion_inverts_it() -> None:
    rng = np.random.default_rng(4)
    pts = np.column_stack(
        [rng.uniform(-0.2, 0.2, 40), rng.uniform(-0.15, 0.15, 40), rng.uniform(0.3, 0.6, 40)]
    )
    k = np.array([[DISTORTED.fx, 0, DISTORTED.cx], [0, DISTORTED.fy, DISTORTED.cy], [0, 0, 1]])
    ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), k, np.array(DISTORTED.dist))
    pix = project_points(pts, DISTORTED)
    np.testing.assert_allclose(pix, ref.reshape(-1, 2), atol=1e-9)
    np.testing.assert_allclose(undistort_pixels(pix, DISTORTED), pts[:, :2] / pts[:, 2:], atol=1e-8)


@pytest.mark.parametrize("model", [CameraModelConfig(), DISTORTED])
def test_back_projection_recovers_points_exactly(model: CameraModelConfig) -> None:
    rng = np.random.default_rng(5)
    n_away, dist = random_plane(rng)
    pts = plane_points(rng, n_away, dist, 40, 0.2 * dist)
    plane = fit_plane(pts, threshold=1e-6)
    assert plane is not None
    pix = project_points(pts, model)
    for p, target in zip(undistort_pixels(pix, model), pts, strict=True):
        hit = intersect_ray(plane, (p[0], p[1]))
        assert hit is not None
        np.testing.assert_allclose(hit, target, atol=1e-7 * dist)


def test_ray_missing_the_plane_gives_none() -> None:
    rng = np.random.default_rng(0)
    side_wall = np.column_stack([np.full(10, 1.0), rng.uniform(-1, 1, 10), rng.uniform(1, 2, 10)])
    plane = fit_plane(side_wall, 1e-6)  # the plane x = 1, parallel to the optical axis
    assert plane is not None
    assert intersect_ray(plane, (0.0, 0.3)) is None  # parallel ray
    assert intersect_ray(plane, (-0.5, 0.0)) is None  # meets it behind the camera
    hit = intersect_ray(plane, (0.5, 0.0))
    assert hit is not None
    np.testing.assert_allclose(hit, [1.0, 0.0, 2.0])


def test_points_in_polygon_either_winding() -> None:
    square = np.array([[0, 0], [10, 0], [10, 10], [0, 10]], dtype=float)
    probe = np.array([[5, 5], [11, 5], [0, 0], [-1, -1], [9.9, 0.1]])
    expected = [True, False, True, False, True]
    assert points_in_polygon(probe, square).tolist() == expected
    assert points_in_polygon(probe, square[::-1]).tolist() == expected


def synthetic_map(
    rng: np.random.Generator, scale: float, n: int = 300, noise_m: float = 0.0, outliers: int = 0
) -> tuple[np.ndarray, np.ndarray, float]:
    """Map points (camera frame, map units) on a tilted panel ~0.3 m ahead; returns the normal."""
    n_away = rot_x(0.15) @ rot_y(-0.1) @ np.array([0.0, 0.0, 1.0])
    dist_m = 0.3
    pts_m = plane_points(rng, n_away, dist_m, n, 0.15)
    pts_m += rng.normal(0, noise_m, pts_m.shape) if noise_m else 0.0
    if outliers:
        pts_m = np.vstack([pts_m, pts_m[:outliers] * rng.uniform(0.6, 0.9, (outliers, 1))])
    return pts_m * scale, n_away, dist_m


def target_on_plane(
    n_away: np.ndarray, dist_m: float, pixel: tuple[float, float], model: CameraModelConfig
) -> np.ndarray:
    xy = undistort_pixels(np.array([pixel]), model)[0]
    ray = np.array([xy[0], xy[1], 1.0])
    return ray * dist_m / float(n_away @ ray)


def roi_around(pixel: tuple[float, float], side: float) -> np.ndarray:
    h = side / 2
    x, y = pixel
    return np.array([[x - h, y - h], [x + h, y - h], [x + h, y + h], [x - h, y + h]])


@pytest.mark.parametrize("model", [CameraModelConfig(), DISTORTED])
def test_estimate_recovers_metric_target_exactly_without_noise(model: CameraModelConfig) -> None:
    rng = np.random.default_rng(6)
    scale = 3.3
    pts, n_away, dist_m = synthetic_map(rng, scale)
    pixel = (350.0, 210.0)
    est = TargetEstimator(model, VisionConfig()).estimate(
        pts, pixel, roi_around(pixel, 96), scale, stamp_s=1.25
    )
    assert est is not None
    np.testing.assert_allclose(
        est.position_cam_m, target_on_plane(n_away, dist_m, pixel, model), atol=1e-9
    )
    np.testing.assert_allclose(est.normal_cam, -n_away, atol=1e-9)
    assert est.normal_cam[2] < 0  # towards the camera
    assert est.plane_distance_m == pytest.approx(dist_m, rel=1e-9)
    assert est.stamp_s == 1.25
    assert est.uncertainty_m < 1e-9
    assert est.n_points >= VisionConfig().min_plane_points


def test_estimate_with_noise_and_outliers_is_accurate_and_honest() -> None:
    model = CameraModelConfig()
    vision = VisionConfig()
    pixel = (300.0, 260.0)
    errors, sigmas = [], []
    for seed in range(40):
        rng = np.random.default_rng(seed)
        pts, n_away, dist_m = synthetic_map(rng, 2.0, n=400, noise_m=0.0005, outliers=60)
        est = TargetEstimator(model, vision).estimate(pts, pixel, roi_around(pixel, 96), 2.0, 0.0)
        assert est is not None
        truth = target_on_plane(n_away, dist_m, pixel, model)
        errors.append(float(np.linalg.norm(est.position_cam_m - truth)))
        sigmas.append(est.uncertainty_m)
    assert max(errors) < 0.0015
    # The reported 1-σ is the right size: the RMS error is within a factor 1.5 of it.
    ratio = np.sqrt(np.mean(np.square(errors))) / np.mean(sigmas)
    assert 1 / 1.5 < ratio < 1.5


def test_estimate_grows_the_roi_when_it_holds_too_few_points() -> None:
    rng = np.random.default_rng(8)
    pts, n_away, dist_m = synthetic_map(rng, 1.0, n=300)
    pixel = (320.0, 240.0)
    estimator = TargetEstimator(CameraModelConfig(), VisionConfig(min_plane_points=12))
    roi = roi_around(pixel, 40)
    mask, growth = estimator.select_points(pts, roi)
    assert growth > 1.0 and mask.sum() >= 12
    est = estimator.estimate(pts, pixel, roi, 1.0, 0.0)
    assert est is not None
    np.testing.assert_allclose(
        est.position_cam_m, target_on_plane(n_away, dist_m, pixel, CameraModelConfig()), atol=1e-9
    )


def test_estimate_refuses_without_points_or_scale() -> None:
    estimator = TargetEstimator(CameraModelConfig(), VisionConfig())
    pts, _, _ = synthetic_map(np.random.default_rng(9), 1.0)
    roi = roi_around((320.0, 240.0), 96)
    assert estimator.estimate(pts[:5], (320.0, 240.0), roi, 1.0, 0.0) is None
    assert estimator.estimate(pts, (320.0, 240.0), roi, 0.0, 0.0) is None
    assert estimator.estimate(pts, (320.0, 240.0), roi, float("nan"), 0.0) is None


def test_scale_uncertainty_adds_to_the_target_uncertainty() -> None:
    pts, _, _ = synthetic_map(np.random.default_rng(10), 1.0, noise_m=0.0003)
    estimator = TargetEstimator(CameraModelConfig(), VisionConfig())
    roi = roi_around((320.0, 240.0), 96)
    sure = estimator.estimate(pts, (320.0, 240.0), roi, 1.0, 0.0, scale_sigma=0.0)
    unsure = estimator.estimate(pts, (320.0, 240.0), roi, 1.0, 0.0, scale_sigma=0.01)
    assert sure is not None and unsure is not None
    # 1 % scale error at ~0.3 m is ~3 mm and dominates.
    assert unsure.uncertainty_m == pytest.approx(
        np.hypot(sure.uncertainty_m, 0.01 * np.linalg.norm(unsure.position_cam_m)), rel=1e-6
    )


def stepped_panel(rng: np.random.Generator, noise_m: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A plate 0.3 m ahead with a 4 mm-proud round cap (r = 12 mm) around the optical axis.

    Returns the points (camera frame, metres) and the cap-surface target on the axis.
    """
    plate = plane_points(rng, np.array([0.0, 0.0, 1.0]), 0.3, 400, 0.1)
    plate = plate[np.hypot(plate[:, 0], plate[:, 1]) > 0.013]
    ang = rng.uniform(0, 2 * np.pi, 12)
    rad = 0.011 * np.sqrt(rng.uniform(0, 1, 12))
    cap = np.column_stack([rad * np.cos(ang), rad * np.sin(ang), np.full(12, 0.296)])
    pts = np.vstack([plate, cap])
    return pts + rng.normal(0, noise_m, pts.shape), np.array([0.0, 0.0, 0.296])


def test_surface_layer_picks_the_step_under_the_anchor() -> None:
    pts, target = stepped_panel(np.random.default_rng(12))
    n = np.array([0.0, 0.0, -1.0])
    on_cap = surface_layer(pts, n, target, radius=0.006, tol=0.0015)
    assert on_cap is not None and on_cap.offset == pytest.approx(0.296, abs=1e-12)
    beside = surface_layer(pts, n, np.array([0.04, 0.0, 0.3]), radius=0.015, tol=0.0015)
    assert beside is not None and beside.offset == pytest.approx(0.3, abs=1e-12)
    assert surface_layer(pts, n, np.array([1.0, 1.0, 0.3]), radius=0.006, tol=0.0015) is None


@pytest.mark.parametrize("noise_m", [0.0, 0.0004])
def test_estimate_lands_on_a_cap_proud_of_the_plate(noise_m: float) -> None:
    pts, target = stepped_panel(np.random.default_rng(13), noise_m)
    model = CameraModelConfig()
    vision = VisionConfig(plane_inlier_rel=0.005)
    centre = (model.cx, model.cy)
    est = TargetEstimator(model, vision).estimate(pts, centre, roi_around(centre, 96), 1.0, 0.0)
    assert est is not None
    assert est.layer_points >= 3
    assert est.position_cam_m[2] == pytest.approx(target[2], abs=0.0006 + 1e-12)
    flat = TargetEstimator(model, vision.model_copy(update={"layer_radius_px": 0.0}))
    plate_only = flat.estimate(pts, centre, roi_around(centre, 96), 1.0, 0.0)
    assert plate_only is not None  # without the step the plate is 4 mm behind the cap
    assert plate_only.position_cam_m[2] == pytest.approx(0.3, abs=0.0006)


def sweep_poses(n: int, half_width: float) -> list[np.ndarray]:
    """Camera-from-map poses sliding sideways (map frame = the first camera's)."""
    from wheelarm.geometry import make_pose

    poses = []
    for s in np.linspace(-half_width, half_width, n):
        poses.append(make_pose(rot_y(0.05 * s / half_width), [-s, 0.0, 0.0]))
    return poses


def test_keypoint_triangulation_recovers_points_from_a_sweep() -> None:
    rng = np.random.default_rng(14)
    model = DISTORTED
    pts = np.column_stack(
        [rng.uniform(-0.05, 0.05, 30), rng.uniform(-0.04, 0.04, 30), rng.uniform(0.29, 0.31, 30)]
    )
    tri = KeypointTriangulator(model)
    for pose in sweep_poses(25, 0.025):
        cam = pts @ pose[:3, :3].T + pose[:3, 3]
        pix = project_points(cam, model) + rng.normal(0, 0.2, (30, 2))
        seen = rng.random(30) < 0.8  # not every keypoint matches in every frame
        tri.add(np.flatnonzero(seen), pix[seen], pose)
    found, idx = tri.points()
    assert len(idx) >= 28
    err = np.linalg.norm(found - pts[idx], axis=1)
    assert np.median(err) < 0.0005 and err.max() < 0.002


def test_keypoint_triangulation_read_every_frame_equals_one_read_at_the_end() -> None:
    """A read solves only the keypoints seen since the previous one; the rest must be what a
    read of all of them would give, including keypoints that turn bad after being good."""
    rng = np.random.default_rng(16)
    model = DISTORTED
    pts = np.column_stack(
        [rng.uniform(-0.05, 0.05, 40), rng.uniform(-0.04, 0.04, 40), rng.uniform(0.29, 0.31, 40)]
    )
    every, once = KeypointTriangulator(model), KeypointTriangulator(model)
    for k, pose in enumerate(sweep_poses(30, 0.03)):
        pix = project_points(pts @ pose[:3, :3].T + pose[:3, 3], model)
        pix += rng.normal(0, 0.2, (40, 2))
        if k >= 20:
            pix[:5] += 30.0  # these jump to a look-alike late: good first, then inconsistent
        seen = np.flatnonzero(rng.random(40) < 0.5)
        every.add(seen, pix[seen], pose)
        once.add(seen, pix[seen], pose)
        found, idx = every.points()
        if k == 19:
            assert set(range(5)) <= set(idx.tolist())
    found, idx = every.points()
    expected, expected_idx = once.points()
    np.testing.assert_array_equal(idx, expected_idx)
    np.testing.assert_array_equal(found, expected)
    assert not set(range(5)) & set(idx.tolist()) and len(idx) >= 30


def test_keypoint_triangulation_needs_parallax_and_rejects_mismatches() -> None:
    rng = np.random.default_rng(15)
    model = CameraModelConfig()
    pts = np.column_stack(
        [rng.uniform(-0.05, 0.05, 10), rng.uniform(-0.04, 0.04, 10), np.full(10, 0.3)]
    )
    still = KeypointTriangulator(model)
    for pose in sweep_poses(20, 0.0005):  # a 1 mm wobble: no depth information
        still.add(np.arange(10), project_points(pts @ pose[:3, :3].T + pose[:3, 3], model), pose)
    assert len(still.points()[1]) == 0
    moving = KeypointTriangulator(model)
    for k, pose in enumerate(sweep_poses(20, 0.03)):
        pix = project_points(pts @ pose[:3, :3].T + pose[:3, 3], model)
        pix[3] += 8.0 * (k % 2)  # keypoint 3 jumps between two look-alikes
        moving.add(np.arange(10), pix, pose)
    found, idx = moving.points()
    assert 3 not in idx and len(idx) == 9
    np.testing.assert_allclose(found, pts[idx], atol=1e-6)


def render_plane(texture: np.ndarray, pose_cw: np.ndarray, depth: float) -> np.ndarray:
    """Image of a textured plane z = depth (map frame = first camera) seen from ``pose_cw``.

    The texture is laid out at 0.5 mm per pixel with its centre on the optical axis.
    """
    k = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])
    h_tex, w_tex = texture.shape
    # Texture pixel (u, v) → map point (X, Y, depth).
    tex_to_map = np.array(
        [[0.0005, 0, -0.0005 * w_tex / 2], [0, 0.0005, -0.0005 * h_tex / 2], [0, 0, depth]]
    )
    rot, t = pose_cw[:3, :3], pose_cw[:3, 3]
    # Camera point = R·X + t with X = tex_to_map·(u, v, 1): a homography for the plane.
    cam = rot @ tex_to_map + np.outer(t, [0, 0, 1])
    return cv2.warpPerspective(texture, k @ cam, (640, 480), flags=cv2.INTER_LINEAR)


def test_tracked_corners_map_the_spot_they_follow() -> None:
    rng = np.random.default_rng(16)
    texture = cv2.GaussianBlur(rng.uniform(0, 255, (900, 1200)), (0, 0), 2.0).astype(np.uint8)
    texture = cv2.equalizeHist(texture)
    corners = TrackedCorners(CameraModelConfig())
    poses = sweep_poses(40, 0.03)
    for pose in poses:
        image = render_plane(texture, pose, 0.3)
        corners.update(image, pose, (320.0, 240.0), 40.0)
    assert corners.tracks > 10
    pts = corners.points()
    assert len(pts) >= 10
    # Every mapped corner lies on the plane, to a fraction of a millimetre.
    assert np.max(np.abs(pts[:, 2] - 0.3)) < 0.0005
    corners.reset()
    assert corners.tracks == 0 and len(corners.points()) == 0


def test_tracked_corners_follow_every_third_frame_at_the_pipelines_interval() -> None:
    """At 30 fps with the pipeline's interval every third frame is followed (a third of the LK
    cost); LK bridges the tripled motion and the mapped corners are as precise."""
    from wheelarm.vision.pipeline import _CORNER_INTERVAL_S

    rng = np.random.default_rng(17)
    texture = cv2.GaussianBlur(rng.uniform(0, 255, (900, 1200)), (0, 0), 2.0).astype(np.uint8)
    texture = cv2.equalizeHist(texture)
    corners = TrackedCorners(CameraModelConfig(), min_interval_s=_CORNER_INTERVAL_S)
    followed = 0
    for k, pose in enumerate(sweep_poses(40, 0.03)):
        stamp_s = k / 30.0
        due = corners.due(stamp_s)
        before = corners.observations
        corners.update(render_plane(texture, pose, 0.3), pose, (320.0, 240.0), 40.0, stamp_s)
        assert (corners.observations > before) == due, k
        followed += due
        assert due == (k % 3 == 0), k
    assert followed == 14
    assert corners.due(0.0)  # stamps that go back are a new time base, not 40 frames to skip
    pts = corners.points()
    assert len(pts) >= 10
    assert np.max(np.abs(pts[:, 2] - 0.3)) < 0.0005


def test_a_reset_from_another_thread_waits_for_a_read_in_progress(monkeypatch) -> None:
    """A new touch resets the keypoint sums from the event loop while the target stage reads
    them in its thread; the reset used to land mid-read and crash the stage (IndexError)."""
    import threading

    import wheelarm.vision.triangulation as triangulation_module

    model = CameraModelConfig()
    pts = np.column_stack([np.linspace(-0.05, 0.05, 10), np.zeros(10), np.full(10, 0.3)])
    tri = KeypointTriangulator(model)
    for pose in sweep_poses(10, 0.03):
        tri.add(np.arange(10), project_points(pts @ pose[:3, :3].T + pose[:3, 3], model), pose)
    resetter = threading.Thread(target=tri.reset)
    real_solve = np.linalg.solve

    def solve_with_a_reset_racing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        resetter.start()
        resetter.join(timeout=0.05)  # unguarded, the reset is done by now
        return real_solve(a, b)

    monkeypatch.setattr(triangulation_module.np.linalg, "solve", solve_with_a_reset_racing)
    found, idx = tri.points()
    monkeypatch.setattr(triangulation_module.np.linalg, "solve", real_solve)
    resetter.join()
    np.testing.assert_allclose(found, pts[idx], atol=1e-6)
    assert len(idx) == 10
    assert len(tri.points()[1]) == 0  # and the reset did happen, after the read
