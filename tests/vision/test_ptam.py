"""The PTAM mapper on a synthetic textured wall rendered exactly (cv2.warpPerspective)."""

from __future__ import annotations

import functools
import math
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import numpy as np
import pytest

from wheelarm.config import CameraModelConfig, VisionConfig, load_config
from wheelarm.inline_executor import InlineExecutor
from wheelarm.vision.ptam import Ptam, Quality, TrackResult
from wheelarm.vision.ptam.lie import camera_centre, rotation_angle
from wheelarm.vision.ptam.synthetic import PlanarScene, look_at_wall

CAMERA = CameraModelConfig()
K = np.array([[CAMERA.fx, 0, CAMERA.cx], [0, CAMERA.fy, CAMERA.cy], [0, 0, 1.0]])
HOME = np.array([0.25, 0.0, 0.28])
INIT_FRAMES = 40


class GatedExecutor(ThreadPoolExecutor):
    """A real pool whose keyframe jobs wait for ``release``: a mapper that is arbitrarily slow
    (the map's initialisation, which also runs in the pool, goes through)."""

    def __init__(self) -> None:
        super().__init__(1)
        self.release = threading.Event()
        self.entered = threading.Event()
        self.started = 0

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        if getattr(fn, "__name__", "") == "attempt":
            return super().submit(fn, *args, **kwargs)

        def gated() -> Any:
            self.started += 1
            self.entered.set()
            self.release.wait()
            return fn(*args, **kwargs)

        return super().submit(gated)


@functools.cache
def vision(*overrides: str) -> VisionConfig:
    return load_config("config.yaml", overrides=list(overrides)).vision


class _Scenes(dict[int, PlanarScene]):
    """Walls by seed, textured on first use (each takes a moment to generate)."""

    def __missing__(self, seed: int) -> PlanarScene:
        self[seed] = PlanarScene(seed)
        return self[seed]


@pytest.fixture(scope="module")
def scenes() -> dict[int, PlanarScene]:
    return _Scenes()


def sideways(i: int) -> np.ndarray:
    """The exploratory motion: 1 mm per frame to the camera's right, a little up."""
    return look_at_wall(HOME + np.array([0.0, -0.001 * i, 0.0003 * i]))


def wander(i: int) -> np.ndarray:
    """Exploration, then sway, bob, turn and an approach from 45 to about 33 cm."""
    if i < INIT_FRAMES:
        return sideways(i)
    s = (i - INIT_FRAMES) / 30.0
    centre = HOME + np.array([0.0, -0.04, 0.012])
    centre = centre + np.array(
        [0.12 * (1 - math.cos(0.4 * s)) / 2, 0.04 * math.sin(0.9 * s), 0.025 * math.sin(1.3 * s)]
    )
    return look_at_wall(centre, 0.06 * math.sin(0.7 * s), 0.04 * math.sin(1.1 * s))


def frames(
    scene: PlanarScene, poses: Callable[[int], np.ndarray], n: int, seed: int
) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    for i in range(n):
        pose = poses(i)
        yield i, pose, scene.render(pose, K, rng=rng)


def umeyama(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Similarity (s, R, t) with dst ≈ s R src + t (least squares)."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    u, sv, vt = np.linalg.svd(b.T @ a / len(src))
    d = np.eye(3)
    d[2, 2] = np.sign(np.linalg.det(u @ vt))
    rot = u @ d @ vt
    scale = float(np.trace(np.diag(sv) @ d) / ((a**2).sum() / len(src)))
    return scale, rot, mu_d - scale * rot @ mu_s


def pose_errors(
    tracked: list[tuple[TrackResult, np.ndarray]], scene: PlanarScene
) -> tuple[np.ndarray, np.ndarray, float]:
    """Per frame: position error over camera–wall distance, rotation error (deg); m per unit."""
    est = np.array([camera_centre(r.pose_cw) for r, _ in tracked if r.pose_cw is not None])
    true = np.array([t[:3, 3] for _, t in tracked])
    scale, rot, trans = umeyama(est, true)
    aligned = scale * est @ rot.T + trans
    depth = np.array([scene.depth(t) for _, t in tracked])
    rel = np.linalg.norm(aligned - true, axis=1) / depth
    # Orientation: base-from-map rotation of every frame against their chordal mean.
    base_from_map = []
    for r, t in tracked:
        assert r.pose_cw is not None
        base_from_map.append(t[:3, :3] @ r.pose_cw[:3, :3])
    u, _, vt = np.linalg.svd(np.sum(base_from_map, axis=0))
    mean = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    rot_err = [math.degrees(rotation_angle(r @ mean.T)) for r in base_from_map]
    return rel, np.array(rot_err), scale


def run(
    ptam: Ptam,
    scene: PlanarScene,
    poses: Callable[[int], np.ndarray],
    n: int,
    seed: int = 0,
    prior: bool = True,
    covered: range = range(0),
    catch_up_every: int = 0,
) -> list[tuple[TrackResult, np.ndarray]]:
    """Track ``n`` frames; with ``catch_up_every`` the mapper finishes its work after each
    that many frames (it runs beside the tracker in between)."""
    out = []
    for i, pose, image in frames(scene, poses, n, seed):
        if i in covered:
            image = np.zeros_like(image)
        out.append((ptam.track(image, i / 30.0, pose if prior else None), pose))
        if catch_up_every and (i + 1) % catch_up_every == 0:
            assert ptam.wait_mapper_idle(timeout_s=60.0)
    return out


def initialise(ptam: Ptam, scene: PlanarScene) -> TrackResult:
    """Feed the exploratory motion until the map exists."""
    for i, pose, image in frames(scene, sideways, INIT_FRAMES, 0):
        result = ptam.track(image, i / 30.0, pose)
        if result.initialised:
            return result
    raise AssertionError(f"no initialisation: {result.message}")


@pytest.fixture(scope="module")
def tracked(
    scenes: dict[int, PlanarScene],
) -> Iterator[tuple[Ptam, list[tuple[TrackResult, np.ndarray]]]]:
    """One deterministic 8-second run with the arm prior, shared by the read-only checks."""
    with Ptam(CAMERA, vision(), InlineExecutor()) as ptam:
        yield ptam, run(ptam, scenes[2], wander, 240, seed=2)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_initialises_from_a_small_sideways_motion(
    scenes: dict[int, PlanarScene], seed: int
) -> None:
    scene = scenes[seed]
    with Ptam(CAMERA, vision(), InlineExecutor()) as ptam:
        results = run(ptam, scene, sideways, INIT_FRAMES, seed)
        first = next(i for i, (r, _) in enumerate(results) if r.initialised)
        assert all(r.quality == Quality.UNINITIALIZED for r, _ in results[:first])
        result, truth = results[first]
        assert result.pose_cw is not None and result.quality == Quality.GOOD
        # The second keyframe's pose relative to the first, against the true relative motion.
        true_rel = np.linalg.inv(truth) @ sideways(0)
        assert math.degrees(rotation_angle(result.pose_cw[:3, :3] @ true_rel[:3, :3].T)) < 0.5
        t_est, t_true = result.pose_cw[:3, 3], true_rel[:3, 3]
        cos = t_est @ t_true / (np.linalg.norm(t_est) * np.linalg.norm(t_true))
        assert math.degrees(math.acos(min(1.0, cos))) < 3.0
        # Mean depth is the configured unit, so map units per metre = 1 / depth in metres.
        assert ptam.units_per_m == pytest.approx(1.0 / scene.depth(sideways(0)), rel=0.03)
        assert ptam.keyframe_count == 2 and result.points >= 60
        assert result.snapshot is ptam.snapshot()


def test_initialisation_without_the_arm_prior_picks_the_wall_facing_the_camera(
    scenes: dict[int, PlanarScene],
) -> None:
    with Ptam(CAMERA, vision(), InlineExecutor()) as ptam:
        results = run(ptam, scenes[1], sideways, INIT_FRAMES, prior=False)
        result, truth = next((r, t) for r, t in results if r.initialised)
        assert result.pose_cw is not None
        true_rel = np.linalg.inv(truth) @ sideways(0)
        assert math.degrees(rotation_angle(result.pose_cw[:3, :3] @ true_rel[:3, :3].T)) < 0.5
        assert ptam.units_per_m is None  # no kinematics, no metric hint


@pytest.mark.parametrize(
    "motion",
    [
        pytest.param(lambda i: look_at_wall(HOME), id="static"),
        pytest.param(lambda i: look_at_wall(HOME, 0.004 * i, 0.002 * i), id="pure-rotation"),
    ],
)
def test_no_initialisation_without_parallax(
    scenes: dict[int, PlanarScene], motion: Callable[[int], np.ndarray]
) -> None:
    with Ptam(CAMERA, vision(), InlineExecutor()) as ptam:
        results = run(ptam, scenes[0], motion, 45)
        assert all(r.quality == Quality.UNINITIALIZED for r, _ in results)
        assert not ptam.initialised and ptam.map_points().shape == (0, 3)


def test_a_prior_contradicting_the_images_blocks_initialisation(
    scenes: dict[int, PlanarScene],
) -> None:
    def mirrored(i: int) -> np.ndarray:
        return look_at_wall(HOME + np.array([0.0, 0.001 * i, -0.0003 * i]))  # arm says left

    with Ptam(CAMERA, vision(), InlineExecutor()) as ptam:
        for i, _, image in frames(scenes[0], sideways, INIT_FRAMES, 0):
            result = ptam.track(image, i / 30.0, mirrored(i))
        assert not ptam.initialised
        assert "disagrees with the arm" in result.message


def check_tracking(results: list[tuple[TrackResult, np.ndarray]], scene: PlanarScene) -> None:
    tracked = [(r, t) for r, t in results if r.quality != Quality.UNINITIALIZED]
    assert len(tracked) > len(results) - 20
    assert all(r.quality == Quality.GOOD for r, _ in tracked)
    rel, rot_deg, m_per_unit = pose_errors(tracked, scene)
    assert rel.max() < 0.02
    assert float(np.median(rel)) < 0.003
    assert rot_deg.max() < 0.5
    assert m_per_unit == pytest.approx(scene.depth(sideways(0)), rel=0.05)  # unit = mean depth


def test_tracks_a_moving_camera_within_two_percent_of_the_distance(
    scenes: dict[int, PlanarScene],
    tracked: tuple[Ptam, list[tuple[TrackResult, np.ndarray]]],
) -> None:
    ptam, results = tracked
    check_tracking(results, scenes[2])
    assert ptam.keyframe_count >= 5  # the map grew as the camera moved
    assert ptam.point_count > results[INIT_FRAMES - 1][0].points
    assert sum(r.keyframe_added for r, _ in results) == ptam.keyframe_count - 2


def test_tracks_without_the_arm_prior_on_the_velocity_model(
    scenes: dict[int, PlanarScene],
) -> None:
    with Ptam(CAMERA, vision(), InlineExecutor()) as ptam:
        check_tracking(run(ptam, scenes[2], wander, 160, seed=2, prior=False), scenes[2])


def test_mapping_in_a_real_thread_pool_tracks_as_well(scenes: dict[int, PlanarScene]) -> None:
    scene = scenes[3]
    with Ptam(CAMERA, vision()) as ptam:
        # The mapper works beside the tracker for a third of a second of frames at a time, then
        # catches up: as on the arm, where it keeps up with 30 frames/s, and not a race with
        # however fast this machine tracks (a busy one added fewer keyframes).
        results = run(ptam, scene, wander, 160, seed=3, catch_up_every=10)
        assert ptam.wait_mapper_idle(timeout_s=60.0)
        assert ptam.mapper_error is None
        tracked = [(r, t) for r, t in results if r.quality != Quality.UNINITIALIZED]
        assert all(r.quality == Quality.GOOD for r, _ in tracked)
        rel, _, _ = pose_errors(tracked, scene)
        assert rel.max() < 0.02
        assert ptam.keyframe_count >= 4


def test_the_tracker_never_waits_for_the_mapper(scenes: dict[int, PlanarScene]) -> None:
    pool = GatedExecutor()
    try:
        eager = vision("vision.ptam.keyframe_min_baseline=0.04")
        with Ptam(CAMERA, eager, pool) as ptam:
            results = run(ptam, scenes[0], wander, 160)
            # The first keyframe's job is stuck, yet every later frame was tracked meanwhile
            # and no further keyframe was queued behind it.
            assert pool.entered.wait(timeout=30.0) and pool.started == 1
            first = next(i for i, (r, _) in enumerate(results) if r.keyframe_added)
            assert first < 100
            assert sum(r.keyframe_added for r, _ in results) == 1
            assert ptam.keyframe_count == 2
            tracked = [r for r, _ in results if r.quality != Quality.UNINITIALIZED]
            assert len(tracked) > 140 and all(r.quality == Quality.GOOD for r in tracked)
            pool.release.set()
            assert ptam.wait_mapper_idle(timeout_s=60.0)
            assert ptam.keyframe_count == 3
    finally:
        pool.release.set()
        pool.shutdown()


class InitGate(ThreadPoolExecutor):
    """A real pool whose initialisation attempts wait for ``release``."""

    def __init__(self) -> None:
        super().__init__(1)
        self.release = threading.Event()
        self.entered = threading.Event()

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        if getattr(fn, "__name__", "") != "attempt":
            return super().submit(fn, *args, **kwargs)

        def gated() -> Any:
            self.entered.set()
            self.release.wait()
            return fn(*args, **kwargs)

        return super().submit(gated)


def test_initialisation_runs_beside_the_tracker(scenes: dict[int, PlanarScene]) -> None:
    """The two-view attempt runs in the mapper's pool: frames keep coming back while it runs,
    and the map (of an earlier frame) is taken up by a later frame, which it tracks."""
    pool = InitGate()
    try:
        with Ptam(CAMERA, vision(), pool) as ptam:
            waiting = []
            result = None
            for i, pose, image in frames(scenes[0], wander, INIT_FRAMES + 40, 0):
                result = ptam.track(image, i / 30.0, pose)
                if result.initialised:
                    break
                if pool.entered.is_set():
                    waiting.append(i)
                    if len(waiting) == 5:
                        pool.release.set()
            assert result is not None and result.initialised, "never initialised"
            assert len(waiting) >= 5, "the attempt ran on the frame's path"
            assert result.quality == Quality.GOOD and result.pose_cw is not None
            # Tracked on this frame, not the attempt's: it measured map points here.
            assert result.found >= 40 and result.attempted >= result.found
    finally:
        pool.release.set()
        pool.shutdown()


@pytest.mark.parametrize("prior", [True, False], ids=["arm-prior", "relocaliser"])
def test_covering_the_camera_is_detected_and_recovered(
    scenes: dict[int, PlanarScene], prior: bool
) -> None:
    scene = scenes[1]
    covered = range(90, 115)  # most of a second of black frames while the camera moves on
    with Ptam(CAMERA, vision(), InlineExecutor()) as ptam:
        results = run(ptam, scene, wander, 140, seed=1, prior=prior, covered=covered)
        assert all(results[i][0].quality == Quality.LOST for i in covered)
        assert all(results[i][0].good_streak == 0 for i in covered)
        assert results[covered.start - 1][0].good_streak > 30
        assert results[covered.stop - 1][0].found == 0
        after = [r for r, _ in results[covered.stop : covered.stop + 3]]
        assert any(r.quality == Quality.GOOD for r in after)
        assert any(r.relocalised for r in after)
        good = [(r, t) for r, t in results[INIT_FRAMES:] if r.quality == Quality.GOOD]
        assert all(r.quality == Quality.GOOD for r, _ in results[covered.stop + 3 :])
        rel, _, _ = pose_errors(good, scene)
        assert rel.max() < 0.02  # recovered onto the same map, not a new one


def test_a_mostly_covered_view_is_dodgy_and_keeps_the_map(scenes: dict[int, PlanarScene]) -> None:
    scene = scenes[1]
    with Ptam(CAMERA, vision(), InlineExecutor()) as ptam:
        out = []
        for i, pose, image in frames(scene, wander, 140, 1):
            if i == 90:
                snap = ptam.snapshot()
                assert snap is not None
                ids_before = snap.point_ids.copy()
            if 90 <= i < 120:
                image = image.copy()
                image[:, :450] = 0  # a hand over 70 % of the lens for a second
            out.append((ptam.track(image, i / 30.0, pose), pose))
        during = [r for r, _ in out[90:120]]
        assert all(r.quality == Quality.DODGY for r in during)
        assert all(r.found < ptam.cfg.good_ratio * r.attempted for r in during)
        assert all(r.quality == Quality.GOOD for r, _ in out[120:])
        rel, _, _ = pose_errors([x for x in out if x[0].quality != Quality.UNINITIALIZED], scene)
        assert rel.max() < 0.02  # the visible 30 % still give the pose
        snap = ptam.snapshot()
        assert snap is not None
        assert np.isin(ids_before, snap.point_ids).mean() > 0.9  # occluded points survive


def test_relocalises_after_a_jump_without_any_prior(scenes: dict[int, PlanarScene]) -> None:
    """Frames resume from a different place (a dropped stretch): only relocalisation helps."""
    scene = scenes[0]

    def jump(i: int) -> np.ndarray:
        return wander(i) if i < 100 else wander(i + 60)

    with Ptam(CAMERA, vision(), InlineExecutor()) as ptam:
        results = run(ptam, scene, jump, 130, prior=False)
        assert results[99][0].quality == Quality.GOOD
        recovered = next(i for i in range(100, 130) if results[i][0].relocalised)
        assert recovered <= 100 + ptam.cfg.lost_frames + 2
        tail = [(r, t) for r, t in results[recovered:] if r.quality == Quality.GOOD]
        assert len(tail) == len(results) - recovered
        head = [(r, t) for r, t in results[INIT_FRAMES:100]]
        rel, _, _ = pose_errors(head + tail, scene)
        assert rel.max() < 0.02


def test_rescale_scales_the_map_without_moving_the_camera(scenes: dict[int, PlanarScene]) -> None:
    scene = scenes[2]
    with Ptam(CAMERA, vision(), InlineExecutor()) as ptam:
        results = run(ptam, scene, wander, 100, seed=2)
        before_pose = ptam.pose_cw
        before_points = ptam.map_points()
        held = ptam.snapshot()
        units = ptam.units_per_m
        assert before_pose is not None and units is not None
        centre = camera_centre(before_pose)
        ptam.rescale(1.0 / units)  # the scale estimator makes the map metric
        assert np.allclose(ptam.pose_cw, before_pose)
        assert np.allclose(ptam.map_points() - centre, (before_points - centre) / units)
        assert ptam.units_per_m == pytest.approx(1.0)
        # Snapshots held by readers (e.g. a TrackResult's) keep the scale they were made in.
        assert held is not None and held is not ptam.snapshot()
        assert np.allclose(held.points, before_points)
        more = [(r, t) for r, t in results[INIT_FRAMES:]]
        for i, pose, image in frames(scene, wander, 170, 2):
            if i >= 100:
                more.append((ptam.track(image, i / 30.0, pose), pose))
        assert all(r.quality == Quality.GOOD for r, _ in more[-70:])
        # Continuing in metres: the new poses line up with the truth at scale ≈ 1.
        after = more[-70:]
        est = np.array([camera_centre(r.pose_cw) for r, _ in after if r.pose_cw is not None])
        true = np.array([t[:3, 3] for _, t in after])
        scale, _, _ = umeyama(est, true)
        assert scale == pytest.approx(1.0, rel=0.05)
        step_est = np.linalg.norm(np.diff(est, axis=0), axis=1).sum()
        assert step_est == pytest.approx(
            np.linalg.norm(np.diff(true, axis=0), axis=1).sum(), rel=0.05
        )


def test_keyframes_are_capped(scenes: dict[int, PlanarScene]) -> None:
    config = vision(
        "vision.max_keyframes=4",
        "vision.ptam.keyframe_min_frames=5",
        "vision.ptam.keyframe_min_baseline=0.04",
    )
    with Ptam(CAMERA, config, InlineExecutor()) as ptam:
        results = run(ptam, scenes[3], wander, 120, seed=3)
        counts = [r.keyframes for r, _ in results]
        assert sum(r.keyframe_added for r, _ in results) > 4
        assert max(counts) == 4
        assert ptam.keyframe_count == 4
        snap = ptam.snapshot()
        assert snap is not None and snap.obs_kf.max() == 3


def test_reset_starts_over_and_initialises_again(scenes: dict[int, PlanarScene]) -> None:
    with Ptam(CAMERA, vision(), InlineExecutor()) as ptam:
        initialise(ptam, scenes[0])
        ptam.reset()
        assert not ptam.initialised and ptam.pose_cw is None
        assert ptam.quality == Quality.UNINITIALIZED and ptam.keyframe_count == 0
        assert initialise(ptam, scenes[0]).quality == Quality.GOOD


def test_stale_frames_count_as_lost(scenes: dict[int, PlanarScene]) -> None:
    with Ptam(CAMERA, vision(), InlineExecutor()) as ptam:
        last = initialise(ptam, scenes[0]).stamp_s
        assert ptam.quality_at(last + 0.1) == Quality.GOOD
        assert ptam.quality_at(last + ptam.cfg.stale_s + 0.01) == Quality.LOST


def test_map_views_are_copies_and_inputs_are_checked(scenes: dict[int, PlanarScene]) -> None:
    with Ptam(CAMERA, vision(), InlineExecutor()) as ptam:
        initialise(ptam, scenes[0])
        points = ptam.map_points()
        points[:] = 0.0
        assert not np.allclose(ptam.map_points(), 0.0)
        with pytest.raises(ValueError, match="grey uint8"):
            ptam.track(np.zeros((480, 640, 3), np.uint8), 2.0)
        with pytest.raises(ValueError, match="camera_model"):
            ptam.track(np.zeros((240, 320), np.uint8), 2.0)
        with pytest.raises(ValueError, match="positive"):
            ptam.rescale(0.0)


def record_passes(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """The LK pyramid levels of every tracking pass, in order."""
    import wheelarm.vision.ptam.tracker as tracker_module

    levels: list[int] = []
    real = tracker_module.Tracker._track

    def recorded(self, snap, gray, pose_pred, lk_levels):  # type: ignore[no-untyped-def]
        levels.append(lk_levels)
        return real(self, snap, gray, pose_pred, lk_levels)

    monkeypatch.setattr(tracker_module.Tracker, "_track", recorded)
    return levels


def test_the_cheaper_passes_track_as_well_as_the_full_ones(
    scenes: dict[int, PlanarScene], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Two savings of the per-frame measurement: after a well-predicted frame LK starts a
    pyramid level lower, and a reference warped for an earlier frame is used again while the
    view's warp differs from it by about a translation. The poses match the full passes'."""
    import cv2

    import wheelarm.vision.ptam.measure as measure_module
    import wheelarm.vision.ptam.tracker as tracker_module

    levels = record_passes(monkeypatch)
    warps = []
    real_warp = cv2.warpPerspective

    def counted_warp(*args: object, **kwargs: object) -> np.ndarray:
        warps.append(1)
        return real_warp(*args, **kwargs)

    monkeypatch.setattr(measure_module.cv2, "warpPerspective", counted_warp)
    n = 160
    with Ptam(CAMERA, vision(), InlineExecutor()) as ptam:
        cheap = run(ptam, scenes[2], wander, n, seed=2)
    cheap_levels, cheap_warps = list(levels), len(warps)
    monkeypatch.setattr(tracker_module, "_NEAR_PRIOR_PX", -1.0)
    monkeypatch.setattr(tracker_module, "_REUSE_DISTORTION", 0.0)
    levels.clear()
    warps.clear()
    with Ptam(CAMERA, vision(), InlineExecutor()) as ptam:
        full = run(ptam, scenes[2], wander, n, seed=2)
    top = vision().ptam.lk_levels
    assert cheap_levels.count(top - 1) > 0.8 * (n - INIT_FRAMES) and set(levels) == {top}
    assert cheap_warps < 0.8 * len(warps)
    check_tracking(cheap, scenes[2])
    for (a, truth), (b, _) in zip(cheap[INIT_FRAMES + 5 :], full[INIT_FRAMES + 5 :], strict=True):
        assert a.pose_cw is not None and b.pose_cw is not None
        gap = np.linalg.norm(camera_centre(a.pose_cw) - camera_centre(b.pose_cw))
        assert gap < 0.002 * scenes[2].depth(truth)


def test_a_lower_pass_that_fails_gets_the_whole_pyramid(
    scenes: dict[int, PlanarScene], monkeypatch: pytest.MonkeyPatch
) -> None:
    """When the lower pass does not track GOOD (LK found nothing at its levels: a prediction
    beyond its reach), the whole pyramid is tried on the same frame and tracks it GOOD."""
    import wheelarm.vision.ptam.measure as measure_module

    levels = record_passes(monkeypatch)
    full = vision().ptam.lk_levels
    real = measure_module.PointMeasurer.measure
    failing = {"on": False}

    def measure(self, snap, target, pose_cw, index, levels=None, exclude_kf=None):  # type: ignore[no-untyped-def]
        found = real(self, snap, target, pose_cw, index, levels, exclude_kf)
        if failing["on"] and levels == full - 1:
            return measure_module.Measurements(found.index, found.raw_px, np.zeros_like(found.ok))
        return found

    monkeypatch.setattr(measure_module.PointMeasurer, "measure", measure)
    fail_at = 100
    with Ptam(CAMERA, vision(), InlineExecutor()) as ptam:
        for i, pose, image in frames(scenes[1], wander, fail_at + 2, seed=1):
            failing["on"] = i == fail_at
            before = len(levels)
            result = ptam.track(image, i / 30.0, pose)
            if i == fail_at - 1:
                assert result.quality == Quality.GOOD and levels[before:] == [full - 1]
            if i == fail_at:
                assert levels[before:] == [full - 1, full]
                assert result.quality == Quality.GOOD
