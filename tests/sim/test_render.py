"""The camera renders the scene where a true pinhole-plus-distortion camera would see it."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from wheelarm_sim.render import distort
from wheelarm_sim.textures import chessboard_corners_wall
from wheelarm_sim.world import SimWorld

from wheelarm.clock import LockstepClock
from wheelarm.geometry import make_pose
from wheelarm.kinematics import ArmModel
from wheelarm.vision import cvcompat

from .conftest import make_config

HOME = np.array([0.0, 1.755, -2.41, 0.655, 0.0])
# A second viewpoint: base turned, wrist pitched and rolled, so the plate is seen obliquely.
TILTED = HOME + np.array([0.06, 0.03, -0.02, 0.08, 0.12])


def pattern_world(*overrides: str) -> SimWorld:
    return SimWorld(make_config("sim.scene=test_pattern", *overrides), LockstepClock())


def grey(image: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY).astype(np.float64)


def edge_points(img: np.ndarray, p0: np.ndarray, p1: np.ndarray, n: int = 40) -> np.ndarray:
    """Sub-pixel points of the dark/bright step along the segment p0→p1 (mid 70 % only).

    Each point is the half-way crossing of a profile taken across the segment, searched ±6 px
    around the segment, far wider than the accuracy the test asks for.
    """
    direction = (p1 - p0) / np.linalg.norm(p1 - p0)
    normal = np.array([-direction[1], direction[0]])
    offsets = np.arange(-6.0, 6.01, 0.05)
    points = []
    for s in np.linspace(0.15, 0.85, n):
        base = p0 + s * (p1 - p0)
        xy = base[None, :] + offsets[:, None] * normal[None, :]
        profile = cv2.remap(
            img.astype(np.float32),
            xy[:, 0].astype(np.float32)[None, :],
            xy[:, 1].astype(np.float32)[None, :],
            cv2.INTER_LINEAR,
        )[0].astype(np.float64)
        lo, hi = np.percentile(profile, 5), np.percentile(profile, 95)
        half = 0.5 * (lo + hi)
        above = profile > half
        flips = np.flatnonzero(above[1:] != above[:-1])
        assert len(flips) == 1, "expected exactly one edge across the profile"
        i = flips[0]
        t = (half - profile[i]) / (profile[i + 1] - profile[i])
        points.append(base + (offsets[i] + t * 0.05) * normal)
    return np.array(points)


def plate_corners_measured(world: SimWorld, image: np.ndarray) -> np.ndarray:
    """Corners as the intersections of lines fitted to the four rendered plate edges.

    Edge points are undistorted with the true lens first, so the fitted lines are straight.
    """
    corners_base = np.array(world.truth()["wall"]["plate_corners_base_m"])
    guess = np.array(world.renderer.project(corners_base, world.true_camera_pose()))
    img = grey(image)
    lens = world.renderer.lens
    lines = []
    for i in range(4):
        pts = edge_points(img, guess[i], guess[(i + 1) % 4])
        und = cvcompat.undistort_points(
            pts.reshape(-1, 1, 2),
            lens.K,
            lens.dist,
            None,
            np.eye(3),
            criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12),
        ).reshape(-1, 2)
        centre = und.mean(axis=0)
        _, _, vt = np.linalg.svd(und - centre)
        normal = vt[1]
        lines.append((normal, float(normal @ centre)))
    measured = []
    for i in range(4):
        (n1, c1), (n2, c2) = lines[i - 1], lines[i]
        xy = np.linalg.solve(np.array([n1, n2]), np.array([c1, c2]))
        measured.append(distort(lens, np.array(xy[0]), np.array(xy[1])))
    return np.array(measured)


def pinhole_projection(world: SimWorld, points_base: np.ndarray) -> np.ndarray:
    """Independent projection with OpenCV at the true pose, true intrinsics and distortion."""
    pose = world.true_camera_pose()
    cam_from_base = np.linalg.inv(pose)
    rvec, _ = cv2.Rodrigues(cam_from_base[:3, :3])
    px, _ = cv2.projectPoints(
        points_base.reshape(-1, 1, 3), rvec, cam_from_base[:3, 3], world.lens.K, world.lens.dist
    )
    return px.reshape(-1, 2)


@pytest.mark.parametrize("joints", [HOME, TILTED], ids=["home", "tilted"])
@pytest.mark.parametrize("seed", [1, 7])
def test_plate_corners_match_pinhole_projection(joints: np.ndarray, seed: int) -> None:
    world = pattern_world(f"sim.seed={seed}")
    world.set_joints(joints)
    image = world.render_now()
    measured = plate_corners_measured(world, image)
    corners_base = np.array(world.truth()["wall"]["plate_corners_base_m"])
    expected = pinhole_projection(world, corners_base)
    err = np.linalg.norm(measured - expected, axis=1)
    assert err.max() < 0.5, f"corner errors {err} px"


@pytest.mark.parametrize("joints", [HOME, TILTED], ids=["home", "tilted"])
def test_chessboard_corners_match_pinhole_projection(joints: np.ndarray) -> None:
    world = pattern_world("sim.seed=3")
    world.set_joints(joints)
    image = world.render_now()
    found, corners = cv2.findChessboardCornersSB(grey(image).astype(np.uint8), (7, 5))
    assert found
    corners = corners.reshape(-1, 2)
    expected = pinhole_projection(
        world, np.array([world.scene.to_base(p) for p in chessboard_corners_wall()])
    )
    if np.linalg.norm(corners[0] - expected[0]) > np.linalg.norm(corners[-1] - expected[0]):
        corners = corners[::-1]
    err = np.linalg.norm(corners - expected, axis=1)
    assert err.max() < 0.5, f"max chessboard corner error {err.max():.3f} px"


def test_button_pixels_in_truth_are_the_rendered_cap_centres() -> None:
    world = pattern_world("sim.seed=5")
    world.set_joints(TILTED)
    image = world.render_now()
    bright = (grey(image) > 128).astype(np.uint8)
    _, labels, _, centroids = cv2.connectedComponentsWithStats(bright)
    truth = world.truth()
    # truth pixels refer to the last delivered frame; none was delivered, so the current pose
    for button in truth["buttons"]:
        assert button["pixel"] is not None
        u, v = button["pixel"]
        label = labels[round(v), round(u)]
        assert label != 0, "the truth pixel of a cap centre must lie on the bright cap"
        assert np.hypot(*(centroids[label] - (u, v))) < 0.5


def test_true_lens_and_pose_differ_from_the_nominal_model() -> None:
    world = pattern_world("sim.seed=2")
    nominal = ArmModel.from_config(world.config.robot)
    q_reported, *_ = world.joint_state()
    pose_nominal = nominal.forward(q_reported, "camera")
    pose_true = world.true_camera_pose()
    assert np.linalg.norm(pose_true[:3, 3] - pose_nominal[:3, 3]) > 1e-4
    cam = world.config.camera_model
    assert abs(world.lens.K[0, 0] - cam.fx) > 1e-3
    assert np.any(world.lens.dist[:2] != 0.0)


def test_no_model_errors_means_nominal_projection() -> None:
    zero = [
        f"sim.errors.{k}=0"
        for k in (
            "link_length_m",
            "joint_offset_rad",
            "camera_mount_m",
            "camera_mount_rad",
            "focal_rel",
            "principal_px",
            "distortion",
            "finger_mount_m",
            "sonar_mount_m",
            "sonar_mount_rad",
        )
    ]
    world = pattern_world(*zero, "sim.backlash_rad=0")
    nominal = ArmModel.from_config(world.config.robot)
    q, *_ = world.joint_state()
    assert np.allclose(world.true_camera_pose(), nominal.forward(q, "camera"), atol=1e-3)
    assert np.allclose(world.lens.K, [[500, 0, 319.5], [0, 500, 239.5], [0, 0, 1]])


def test_elevator_scene_has_trackable_texture_on_and_around_the_plate() -> None:
    world = SimWorld(make_config("sim.seed=4"), LockstepClock())
    image = world.render_now()
    corners = np.array(
        world.renderer.project(
            np.array(world.truth()["wall"]["plate_corners_base_m"]), world.true_camera_pose()
        )
    )
    plate = np.zeros(image.shape[:2], np.uint8)
    cv2.fillConvexPoly(plate, np.round(corners).astype(np.int32), 1)
    keypoints = cv2.ORB_create(2000).detect(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY))
    on_plate = sum(int(plate[round(k.pt[1]), round(k.pt[0])]) for k in keypoints)
    off_plate = len(keypoints) - on_plate
    assert on_plate >= 100
    assert off_plate >= 30


def facing_pose(world: SimWorld, distance_m: float) -> np.ndarray:
    """Camera pose looking straight at the panel centre from ``distance_m``."""
    camera_in_wall = make_pose(np.diag([1.0, -1.0, -1.0]), (0.0, 0.0, distance_m))
    return world.scene.wall_pose @ camera_in_wall


def test_far_view_does_not_alias() -> None:
    # From 1.2 m one pixel covers ~12 brushed-metal texels. Sampled without the texture pyramid
    # the streaks alias and a 0.3 px camera shift changes the image by ~2.5 grey levels on
    # average; filtered, it changes by well under one.
    world = SimWorld(make_config("sim.seed=4", "sim.image_noise=0"), LockstepClock())
    pose = facing_pose(world, 1.2)
    shift = make_pose(np.eye(3), (0.3 * 1.2 / world.lens.K[0, 0], 0.0, 0.0))
    a = grey(world.renderer.render(pose, None))
    b = grey(world.renderer.render(pose @ shift, None))
    assert 0.0 < np.mean(np.abs(a - b)) < 1.2


def test_seed_changes_the_scene() -> None:
    a = SimWorld(make_config("sim.seed=1"), LockstepClock())
    b = SimWorld(make_config("sim.seed=2"), LockstepClock())
    assert a.scene.plate_size_m != b.scene.plate_size_m
    assert not np.array_equal(a.render_now(), b.render_now())
