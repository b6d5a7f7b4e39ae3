"""cvcompat gives OpenCV 5's answers on OpenCV 4.11 too: iterated undistortion, RANSAC masks."""

from __future__ import annotations

import cv2
import numpy as np

from wheelarm.vision import cvcompat

K = np.array([[500.0, 0.0, 320.0], [0.0, 505.0, 240.0], [0.0, 0.0, 1.0]])
DIST = np.array([-0.28, 0.09, 0.001, -0.0005, -0.01])


def test_undistortion_to_a_tolerance_inverts_the_distortion() -> None:
    rng = np.random.default_rng(0)
    normal = rng.uniform([-0.55, -0.42], [0.55, 0.42], (200, 2))
    points = np.column_stack((normal, np.ones(len(normal))))
    pixels, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), K, DIST)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    exact = cvcompat.undistort_points(pixels, K, DIST, criteria=criteria).reshape(-1, 2)
    np.testing.assert_allclose(exact, normal, atol=1e-9)
    # OpenCV's default of five iterations stops visibly short towards the corners.
    default = cvcompat.undistort_points(pixels, K, DIST).reshape(-1, 2)
    assert np.abs(default - normal).max() > 1e-5
    in_pixels = cvcompat.undistort_points(pixels, K, DIST, None, K, criteria).reshape(-1, 2)
    np.testing.assert_allclose(in_pixels, normal * [500.0, 505.0] + [320.0, 240.0], atol=1e-6)


def test_the_ransac_mask_holds_the_points_the_returned_homography_explains() -> None:
    truth = np.array([[1.02, 0.01, 3.0], [-0.01, 0.99, -2.0], [1e-4, -5e-5, 1.0]])
    threshold_px = 2.0
    mismatched = 0
    for seed in range(20):
        rng = np.random.default_rng(seed)
        src = rng.uniform(0, 200, (40, 1, 2))
        dst = cv2.perspectiveTransform(src, truth) + rng.normal(0, 0.8, (40, 1, 2))
        dst[:8] += rng.uniform(-30, 30, (8, 1, 2))
        homography, mask = cvcompat.find_homography(src, dst, cv2.RANSAC, threshold_px)
        assert homography is not None and mask is not None
        err = np.linalg.norm(cv2.perspectiveTransform(src, homography) - dst, axis=2).ravel()
        explained = err <= threshold_px
        mismatched += int(np.sum(mask.ravel().astype(bool) != explained))
        assert not mask.ravel()[:8].any()  # the gross outliers
    assert mismatched == 0


def test_least_squares_homographies_pass_through() -> None:
    rng = np.random.default_rng(1)
    src = rng.uniform(0, 200, (10, 1, 2))
    truth = np.array([[0.9, 0.1, 5.0], [-0.1, 1.1, -3.0], [2e-4, 1e-4, 1.0]])
    homography, mask = cvcompat.find_homography(src, cv2.perspectiveTransform(src, truth))
    assert homography is not None and mask is not None
    np.testing.assert_allclose(homography, truth, atol=1e-5)  # OpenCV fits in float32
    assert mask.all()
