"""PTAM building blocks: SE(3) log, camera model, plane homography, triangulation, BA, map."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from wheelarm.geometry import se3_exp
from wheelarm.vision.camera import PinholeCamera
from wheelarm.vision.ptam.bundle import BundleProblem, bundle_adjust
from wheelarm.vision.ptam.lie import camera_centre, projection_jacobians, se3_log
from wheelarm.vision.ptam.map import (
    MapSnapshot,
    MapStore,
    fit_plane,
    rescaled_snapshot,
    similarity_pose_cw,
)
from wheelarm.vision.ptam.measure import apply_homography, distortion, plane_homography
from wheelarm.vision.ptam.pose import refine_pose
from wheelarm.vision.ptam.triangulation import triangulate

CAM = PinholeCamera(500.0, 510.0, 320.0, 240.0, 640, 480)
INTR = (CAM.fx, CAM.fy, CAM.cx, CAM.cy)


def random_pose(rng: np.random.Generator, rot_std: float, trans_std: float) -> np.ndarray:
    return se3_exp(np.concatenate((rng.normal(0, trans_std, 3), rng.normal(0, rot_std, 3))))


def wall_points(rng: np.random.Generator, n: int, depth: float = 1.0) -> np.ndarray:
    return np.column_stack(
        (rng.uniform(-0.5, 0.5, n), rng.uniform(-0.4, 0.4, n), depth + rng.normal(0, 0.02, n))
    )


def project(pose: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return CAM.project_ideal(pts @ pose[:3, :3].T + pose[:3, 3])[0]


def test_se3_log_inverts_exp() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        twist = np.concatenate((rng.normal(0, 1, 3), rng.normal(0, 0.8, 3)))
        assert np.allclose(se3_log(se3_exp(twist)), twist, atol=1e-9)
    assert np.allclose(se3_log(np.eye(4)), 0.0)


def test_pose_jacobian_matches_finite_differences() -> None:
    x = np.array([[0.1, -0.2, 1.3], [-0.3, 0.25, 0.8]])
    _, jac = projection_jacobians(x, CAM.fx, CAM.fy)
    for i in range(6):
        step = np.zeros(6)
        step[i] = 1e-6
        plus = project(se3_exp(step), x)
        minus = project(se3_exp(-step), x)
        assert np.allclose((plus - minus) / 2e-6, jac[:, :, i], atol=1e-3)


def test_distortion_round_trip() -> None:
    cam = PinholeCamera(500.0, 500.0, 319.5, 239.5, 640, 480, (-0.08, 0.02, 0.001, -0.0005, 0.0))
    rng = np.random.default_rng(1)
    ideal = np.column_stack((rng.uniform(20, 620, 200), rng.uniform(20, 460, 200)))
    raw = cam.raw_from_ideal(ideal)
    assert np.abs(raw - ideal).max() > 1.0  # the model does distort
    assert np.allclose(cam.ideal_from_raw(raw), ideal, atol=1e-3)


def test_plane_homography_maps_plane_points_between_views() -> None:
    rng = np.random.default_rng(2)
    normal = np.array([0.1, -0.05, 1.0])
    normal /= np.linalg.norm(normal)
    d = 1.2
    pts = wall_points(rng, 50)
    pts -= np.outer(pts @ normal - d, normal)  # exactly on n·X = d
    a = random_pose(rng, 0.05, 0.05)
    b = random_pose(rng, 0.05, 0.05)
    h = plane_homography(CAM, a, b, normal, d)
    assert np.allclose(apply_homography(h, project(a, pts)), project(b, pts), atol=1e-6)


def test_distortion_is_how_far_a_homography_is_from_a_translation() -> None:
    """J − I of the homography, largest entry over the image, against finite differences."""
    width, height = 640, 480
    assert distortion(np.array([[1.0, 0, 12.5], [0, 1.0, -7.0], [0, 0, 1.0]]), width, height) == 0
    scaled = np.diag([1.01, 1.01, 1.0])
    assert distortion(scaled, width, height) == pytest.approx(0.01)
    rng = np.random.default_rng(5)
    for _ in range(5):
        h = np.eye(3) + rng.normal(0, [[1e-2, 1e-2, 1.0], [1e-2, 1e-2, 1.0], [1e-5, 1e-5, 0]])
        worst = 0.0
        for x, y in [(0, 0), (width, 0), (0, height), (width, height)]:
            step = 1e-3
            at = np.array([[x, y], [x + step, y], [x, y + step]], dtype=float)
            moved = apply_homography(h, at)
            jac = np.column_stack([(moved[1] - moved[0]) / step, (moved[2] - moved[0]) / step])
            worst = max(worst, float(np.max(np.abs(jac - np.eye(2)))))
        assert distortion(h, width, height) == pytest.approx(worst, rel=1e-4, abs=1e-7)
        assert distortion(3.0 * h, width, height) == pytest.approx(worst, rel=1e-4, abs=1e-7)


def test_triangulation_recovers_points_and_flags_bad_ones() -> None:
    rng = np.random.default_rng(3)
    pts = wall_points(rng, 100)
    a = np.eye(4)
    b = se3_exp(np.array([-0.1, 0.02, 0.0, 0.0, 0.05, 0.0]))
    pa, pb = project(a, pts), project(b, pts)
    pb[:5] += 25.0  # mismatches
    tri = triangulate(CAM, a, b, pa, pb)
    good = tri.good(2.0, 1.0)
    assert not good[:5].any()
    assert good[5:].all()
    assert np.allclose(tri.points[5:], pts[5:], atol=1e-8)
    assert np.all(tri.parallax_deg[5:] > 3.0)


def test_refine_pose_recovers_the_pose_despite_outliers() -> None:
    rng = np.random.default_rng(4)
    pts = wall_points(rng, 200)
    truth = random_pose(rng, 0.05, 0.05)
    meas = project(truth, pts) + rng.normal(0, 0.3, (200, 2))
    meas[:40] += rng.uniform(-60, 60, (40, 2))  # 20 % gross outliers
    start = se3_exp(np.array([0.02, -0.01, 0.03, 0.01, -0.02, 0.01])) @ truth
    fit = refine_pose(CAM, start, pts, meas)
    assert np.linalg.norm(camera_centre(fit.pose_cw) - camera_centre(truth)) < 2e-3
    assert np.median(fit.error_px[40:]) < 0.5
    assert np.all(fit.error_px[:40][np.abs(meas[:40] - project(truth, pts[:40])).max(1) > 10] > 3)


def _ba_problem(rng: np.random.Generator, outliers: float = 0.0) -> tuple[BundleProblem, ...]:
    n_kf, n_pts = 6, 300
    pts = wall_points(rng, n_pts)
    poses = np.array([np.eye(4)] + [random_pose(rng, 0.04, 0.08) for _ in range(n_kf - 1)])
    cams, ptsi, px = [], [], []
    for k in range(n_kf):
        seen = np.flatnonzero(rng.random(n_pts) < 0.8)
        cams.append(np.full(seen.size, k))
        ptsi.append(seen)
        px.append(project(poses[k], pts[seen]) + rng.normal(0, 0.3, (seen.size, 2)))
    obs_px = np.vstack(px)
    bad = rng.random(obs_px.shape[0]) < outliers
    obs_px[bad] += rng.uniform(-40, 40, (int(bad.sum()), 2))
    fixed = np.zeros(n_kf, dtype=bool)
    fixed[:2] = True  # two fixed views fix the gauge including scale
    noisy = poses.copy()
    for k in range(2, n_kf):
        noisy[k] = random_pose(rng, 0.005, 0.01) @ poses[k]
    truth = BundleProblem(poses, pts, np.concatenate(cams), np.concatenate(ptsi), obs_px, fixed)
    start = BundleProblem(
        noisy, pts + rng.normal(0, 0.01, pts.shape), truth.obs_cam, truth.obs_pt, obs_px, fixed
    )
    return truth, start, BundleProblem(poses, pts, truth.obs_cam, truth.obs_pt, bad[:, None], fixed)


def test_bundle_adjustment_converges_to_the_true_structure() -> None:
    truth, start, _ = _ba_problem(np.random.default_rng(5))
    result = bundle_adjust(start, INTR, iterations=30)
    assert result.rms_px < 0.5
    assert np.median(np.linalg.norm(result.points - truth.points, axis=1)) < 2e-3
    for k in range(2, 6):
        assert np.linalg.norm(result.poses_cw[k][:3, 3] - truth.poses_cw[k][:3, 3]) < 3e-3
    assert np.array_equal(result.poses_cw[:2], start.poses_cw[:2])  # fixed stay fixed


def test_bundle_adjustment_is_robust_and_exposes_outliers() -> None:
    _, start, marks = _ba_problem(np.random.default_rng(6), outliers=0.05)
    bad = marks.obs_px[:, 0].astype(bool)
    result = bundle_adjust(start, INTR, iterations=30, huber_px=2.0)
    assert np.median(result.residual_px[~bad]) < 0.5
    assert np.median(result.residual_px[bad]) > 5.0
    # Compared with an oracle that never saw the outliers, the robust solution stays close
    # while plain least squares is pulled away.
    clean = BundleProblem(
        start.poses_cw,
        start.points,
        start.obs_cam[~bad],
        start.obs_pt[~bad],
        start.obs_px[~bad],
        start.fixed,
    )
    oracle = bundle_adjust(clean, INTR, iterations=30).points
    plain = bundle_adjust(start, INTR, iterations=30, huber_px=1e6).points
    robust_gap = np.median(np.linalg.norm(result.points - oracle, axis=1))
    plain_gap = np.median(np.linalg.norm(plain - oracle, axis=1))
    assert robust_gap < 1.5e-3
    assert plain_gap > 2.0 * robust_gap


def test_bundle_adjustment_aborts_between_iterations() -> None:
    _, start, _ = _ba_problem(np.random.default_rng(7))
    calls = []

    def abort_after_two() -> bool:
        calls.append(1)
        return len(calls) > 2

    result = bundle_adjust(start, INTR, iterations=30, should_abort=abort_after_two)
    assert result.aborted and result.iterations == 2
    full = bundle_adjust(start, INTR, iterations=30)
    assert not full.aborted and full.iterations > 2
    assert full.rms_px <= result.rms_px


def _snapshot(rng: np.random.Generator) -> MapSnapshot:
    pts = wall_points(rng, 30)
    n, d = fit_plane(pts, np.zeros(3))
    return MapSnapshot(
        epoch=0,
        version=0,
        keyframes=(),
        point_ids=np.arange(30),
        points=pts,
        obs_kf=np.zeros(0, np.int64),
        obs_pt=np.zeros(0, np.int64),
        obs_px=np.zeros((0, 2)),
        plane_n=n,
        plane_d=d,
        units_per_m=2.0,
        next_point_id=30,
        next_kf_id=0,
    )


def test_plane_fit_ignores_off_plane_points_and_faces_away() -> None:
    rng = np.random.default_rng(8)
    pts = wall_points(rng, 200) * [1, 1, 0] + [0, 0, 1.5]
    pts[:20, 2] -= 0.3  # raised clutter
    n, d = fit_plane(pts, np.zeros(3))
    assert np.allclose(n, [0, 0, 1], atol=1e-9) and d == pytest.approx(1.5)


def test_rescale_about_the_camera_keeps_the_camera_and_scales_the_scene() -> None:
    rng = np.random.default_rng(9)
    pose = random_pose(rng, 0.1, 0.2)
    about = camera_centre(pose)
    moved = similarity_pose_cw(pose, 0.5, about)
    assert np.allclose(moved, pose)
    snap = _snapshot(rng)
    scaled = rescaled_snapshot(snap, 0.5, about)
    assert np.allclose(scaled.points - about, 0.5 * (snap.points - about))
    assert scaled.units_per_m == pytest.approx(1.0)
    # The image of every point is unchanged when the camera and the map scale together.
    other = random_pose(rng, 0.1, 0.2)
    moved_other = similarity_pose_cw(other, 0.5, about)
    assert np.allclose(project(moved_other, scaled.points), project(other, snap.points))
    on_plane = scaled.points @ scaled.plane_n - scaled.plane_d
    assert np.allclose(on_plane, 0.5 * (snap.points @ snap.plane_n - snap.plane_d))


def test_store_composes_rescales_made_while_a_job_ran_and_drops_after_reset() -> None:
    rng = np.random.default_rng(10)
    store = MapStore()
    store.install(_snapshot(rng))
    base = store.current()
    assert base is not None
    about = np.array([0.1, 0.0, 0.2])
    store.rescale(2.0, about)  # lands while the "mapper" works on base
    result = base  # a job result computed in the old scale
    committed = store.commit(result, base)
    assert committed is not None and committed.version == 2
    assert np.allclose(committed.points - about, 2.0 * (base.points - about))
    store.reset()
    assert store.commit(result, base) is None and store.current() is None


def test_store_swaps_snapshots_atomically_under_concurrent_readers() -> None:
    rng = np.random.default_rng(11)
    store = MapStore()
    store.install(_snapshot(rng))
    stop = threading.Event()
    torn = []

    def reader() -> None:
        while not stop.is_set():
            snap = store.current()
            assert snap is not None
            if snap.points.shape[0] != snap.point_ids.shape[0]:
                torn.append(snap.version)

    thread = threading.Thread(target=reader)
    thread.start()
    for i in range(200):
        base = store.current()
        assert base is not None
        n = 10 + i % 20
        grown = MapSnapshot(
            **{**base.__dict__, "points": np.zeros((n, 3)), "point_ids": np.arange(n)}
        )
        store.commit(grown, base)
    stop.set()
    thread.join()
    assert not torn
