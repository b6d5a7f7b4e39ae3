"""The vision stages: SIFT target, PTAM pose, sonar scale, metric target, linked by topics."""

from __future__ import annotations

import asyncio
import logging
import math
import threading
from collections import OrderedDict, deque
from collections.abc import Callable, Coroutine
from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from wheelarm.clock import Clock, wait_for
from wheelarm.config import Config
from wheelarm.drivers import Frame, JointState, RangeReading
from wheelarm.errors import TargetRejectedError
from wheelarm.give_way import GiveWay
from wheelarm.inline_executor import InlineExecutor
from wheelarm.joint_history import JointHistory, camera_motion
from wheelarm.kinematics import ArmModel
from wheelarm.topics import Topic
from wheelarm.vision.camera import project_points
from wheelarm.vision.lk_corners import TrackedCorners
from wheelarm.vision.ptam.ptam import Ptam
from wheelarm.vision.ptam.tracker import Quality
from wheelarm.vision.rate import RateMeter
from wheelarm.vision.readiness import VisionReadiness
from wheelarm.vision.scale import ScaleEstimator, ScaleStatus, Verdict
from wheelarm.vision.sift_tracker import SiftTracker, TrackQuality, TrackResult, to_gray
from wheelarm.vision.snap import snap_to_button
from wheelarm.vision.sonar_footprint import SonarFootprint
from wheelarm.vision.target import TargetEstimate, TargetEstimator
from wheelarm.vision.triangulation import KeypointTriangulator

StageFactory = Callable[[], Coroutine[Any, Any, None]]

log = logging.getLogger(__name__)

# Frames kept for a touch on a frame the phone showed a moment ago (~1.5 s at 30 fps).
_FRAME_HISTORY = 45
_POSE_HISTORY = 90
_GRAY_CACHE = 8
_JOINT_HISTORY = 400
_JOINT_HOLD_S = 0.1  # a stamp this far past either end still gets that end's joints (s)
# Without a target estimate yet, the motion hint assumes the panel this far ahead (m).
_DEFAULT_DEPTH_M = 0.35
# Keypoint ids per template version (a template has far fewer keypoints than this).
_TEMPLATE_ID_STRIDE = 4096
# Corners on the target are looked for this many layer radii around it.
_TARGET_CORNER_WINDOW = 1.5
# The footprint and target corners are followed at most this often (s): every third frame of
# a 30 fps camera (100 ms apart, 67 ms too soon) gives their triangulation views enough (the
# accuracy bench's errors as with every other frame), at a third of the LK cost.
_CORNER_INTERVAL_S = 0.09
# A sonar reading is paired with the camera pose of a frame at most this far away in time (s).
_MAX_POSE_AGE_S = 0.05
_POSE_WAIT_S = 1.0  # a sonar reading waits at most this long for PTAM to reach its time (s)
_PENDING_READINGS = 32  # sonar readings kept while they wait (2 s at 16 Hz)
# While the target is lost, full-frame re-detections start at most this often (s): each costs
# several frames' worth of the one core the per-frame stages run on.
_REDETECT_INTERVAL_S = 0.2
# While no target is selected and the arm stands still, PTAM looks at a frame this often (s): a
# still view has nothing new to map, and an idle app must leave the CPU alone.
_IDLE_POSE_INTERVAL_S = 1.0
# A target younger than this is current at any pace (the control loop's default timeout) (s).
_FRESH_TARGET_S = 0.3
_STILL_RAD = 1e-3  # joints that moved less than this since the last PTAM frame stood still
# Map qualities the scale and target estimates may use.
_USABLE = ("good", "dodgy")
# A SIFT fix farther than this from where the map puts the target is a false lock onto a
# look-alike (a neighbouring button of the same make): at least this many pixels, else this
# fraction of the ROI's extent. Look-alikes sit a button spacing apart, about one extent or
# more; the map's own error on a GOOD pose is a few pixels.
_FALSE_LOCK_MIN_PX = 12.0
_FALSE_LOCK_ROI_FRACTION = 0.5


@dataclass(frozen=True)
class TargetPixel:
    """``target_px``: the SIFT result of one frame."""

    seq: int
    stamp_s: float
    track: TrackResult


@dataclass(frozen=True, eq=False)
class CameraPose:
    """``camera_pose``: the PTAM pose of one frame with the map it was measured against.

    ``pose_cw`` is camera-from-map in map units; ``points_map`` the map points of the same
    snapshot (so pose and points never mix two scales); ``found_px`` the points measured in this
    frame (overlay).
    """

    seq: int
    stamp_s: float
    quality: str
    pose_cw: np.ndarray | None
    points_map: np.ndarray
    keyframes: int
    points: int
    found_px: np.ndarray
    units_per_m: float | None
    prior_camera_base: np.ndarray | None


@dataclass
class _Selection:
    seq: int
    pixel: tuple[float, float]
    snapped_from: tuple[float, float]


@dataclass
class _Stats:
    """Counters for the status page and benchmarks."""

    scale_verdicts: dict[str, int] = field(default_factory=dict)
    redetections: int = 0
    frames_tracked: int = 0
    frames_lost: int = 0
    frames_half_resolution: int = 0  # tracked by the half-resolution pass alone
    false_locks: int = 0


@dataclass(frozen=True)
class VisionPace:
    """``vision`` in the status: results per second and their p95 latency (s), None unknown."""

    fps: float | None
    latency_s: float | None

    def as_dict(self) -> dict[str, float | None]:
        return {"fps": self.fps, "latency_s": self.latency_s}


class VisionPipeline:
    """The vision half of docs/design.md §2 as coroutines; heavy work through ``run_blocking``.

    Inputs are the app's ``frames``, ``ranges`` and ``joints`` topics. Outputs:
    ``target_px`` (:class:`TargetPixel`), ``camera_pose`` (:class:`CameraPose`), ``scale``
    (:class:`~wheelarm.vision.scale.ScaleStatus`) and ``target_cam``
    (:class:`~wheelarm.vision.target.TargetEstimate`, metric, camera frame of its frame's time).

    ``stages()`` gives the stage factories for the supervisor (or ``run()`` runs them all);
    ``select(pixel, frame_seq)`` starts tracking a touched target; ``status()`` fills the
    ``target``, ``map`` and ``scale`` fields of ``/api/status``; ``draw_overlay`` is a stream
    overlay. The map keeps its own units: λ (map units per metre) is applied by consumers, so
    a pose and the points it is paired with always share one scale.
    """

    def __init__(
        self,
        config: Config,
        clock: Clock,
        frames: Topic[Frame],
        ranges: Topic[RangeReading],
        joints: Topic[JointState],
        executor: Executor | None = None,
        ptam: Ptam | None = None,
        give_way: GiveWay | None = None,
    ) -> None:
        self.config = config
        self.clock = clock
        self.frames = frames
        self.ranges = ranges
        self.joints = joints
        self.give_way = give_way
        self.target_px: Topic[TargetPixel] = Topic("target_px")
        self.camera_pose: Topic[CameraPose] = Topic("camera_pose")
        self.scale: Topic[ScaleStatus] = Topic("scale")
        self.target_cam: Topic[TargetEstimate] = Topic("target_cam")
        self.arm = ArmModel.from_config(config.robot)
        self.tracker = SiftTracker(config.vision)
        if clock.lockstep:
            # A lockstep run is a function of its seed: mapping runs inside the tracking job
            # (no simulated time), and OpenCV's generator (FLANN's trees) starts from the seed,
            # not from wherever an earlier run on this thread left it.
            cv2.setRNGSeed(config.sim.seed & 0x7FFFFFFF)
            executor = executor or InlineExecutor()
        self.ptam = ptam if ptam is not None else Ptam(config.camera_model, config.vision, executor)
        self.scale_estimator = ScaleEstimator.from_config(config)
        self.target_estimator = TargetEstimator(config.camera_model, config.vision)
        self.keypoints = KeypointTriangulator(config.camera_model)
        self.footprint = TrackedCorners(config.camera_model, min_interval_s=_CORNER_INTERVAL_S)
        # The same corner mapping on the target itself: its label gives many more corners than
        # SIFT keeps as inliers.
        self.target_corners = TrackedCorners(
            config.camera_model, max_tracks=30, min_distance_px=3, min_interval_s=_CORNER_INTERVAL_S
        )
        self.sonar_footprint = SonarFootprint.for_arm(config.camera_model, config.vision, self.arm)
        self._joint_history = JointHistory(_JOINT_HISTORY, hold_s=_JOINT_HOLD_S)
        self._frame_history: OrderedDict[int, Frame] = OrderedDict()
        self._grays: OrderedDict[int, np.ndarray] = OrderedDict()
        self._gray_lock = threading.Lock()
        self._poses: OrderedDict[int, CameraPose] = OrderedDict()
        self._pose_event = asyncio.Event()
        self._selection: _Selection | None = None
        self._last_track: TargetPixel | None = None
        self._redetect_task: asyncio.Task[None] | None = None
        self._redetect_started_s = -math.inf
        # The target in map coordinates, from the last estimate on a GOOD pose: where the map
        # says the target is, against which each new SIFT fix is checked.
        self._target_map: np.ndarray | None = None
        self.stats = _Stats()
        self.track_rate = RateMeter()  # SIFT results
        self.pose_rate = RateMeter()  # PTAM poses
        self.target_rate = RateMeter()  # metric target estimates
        self._ptam_q: np.ndarray | None = None
        self._ptam_s = -math.inf

    # -- stages ------------------------------------------------------------------------------

    def stages(self) -> dict[str, StageFactory]:
        """Stage name → coroutine factory (restartable: each call starts from the newest data)."""
        return {
            "joint history": self._joint_stage,
            "SIFT tracker": self._sift_stage,
            "PTAM tracker": self._ptam_stage,
            "scale estimator": self._scale_stage,
            "target estimator": self._target_stage,
        }

    async def run(self) -> None:
        """Run every stage until cancelled (tests and benchmarks; the app supervises them)."""
        tasks = [asyncio.create_task(f(), name=f"vision:{n}") for n, f in self.stages().items()]
        try:
            await asyncio.gather(*tasks)
        finally:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            await self._cancel_redetect()

    async def close(self) -> None:
        """Stop background work and the mapper."""
        await self._cancel_redetect()
        await self.clock.run_blocking(self.ptam.close)

    async def _cancel_redetect(self) -> None:
        task, self._redetect_task = self._redetect_task, None
        if task is not None:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)

    async def _joint_stage(self) -> None:
        version = self.joints.version
        latest = self.joints.latest()
        if latest is not None:
            self._joint_history.add(latest)
        while True:
            version, state = await self.joints.next(version)
            self._joint_history.add(state)

    def _remember_frame(self, frame: Frame) -> None:
        self._frame_history[frame.seq] = frame
        while len(self._frame_history) > _FRAME_HISTORY:
            self._frame_history.popitem(last=False)

    async def _sift_stage(self) -> None:
        version = self.frames.version
        while True:
            version, frame = await self.frames.next(version)
            self._remember_frame(frame)
            selection = self._selection
            if selection is None or frame.seq <= selection.seq or not self._admits(frame):
                continue
            hint = self._motion_hint(frame.stamp_s)
            result = await self.clock.run_blocking(self.sift_step, frame, hint)
            if self._selection is not selection:
                continue  # re-selected or cleared meanwhile
            published = TargetPixel(frame.seq, frame.stamp_s, result)
            self.track_rate.add(self.clock.now(), self.clock.now() - frame.stamp_s)
            self._last_track = published
            self.target_px.publish(published)
            if result.tracked:
                self.stats.frames_tracked += 1
                self.stats.frames_half_resolution += int(result.half_resolution)
            else:
                self.stats.frames_lost += 1
                self._start_redetect(frame)

    def _start_redetect(self, frame: Frame) -> None:
        if self._redetect_task is not None and not self._redetect_task.done():
            return
        if self.clock.now() - self._redetect_started_s < _REDETECT_INTERVAL_S:
            return
        self._redetect_started_s = self.clock.now()
        self._redetect_task = asyncio.create_task(self._redetect(frame), name="vision:redetect")

    async def _redetect(self, frame: Frame) -> None:
        # The slow full-frame search runs beside the per-frame tracking, never in its way.
        self.stats.redetections += 1
        await self.clock.run_blocking(self.redetect_step, frame)

    def _motion_hint(self, stamp_s: float) -> tuple[float, float] | None:
        """Pixel motion of the target since its last fix, from the arm's forward kinematics."""
        last = self.tracker.last
        fix = self._last_track
        if last is None or last.pixel is None or fix is None or not fix.track.tracked:
            return None
        q_then = self._joint_history.at(fix.stamp_s)
        q_now = self._joint_history.at(stamp_s)
        if q_then is None or q_now is None:
            return None
        rel = camera_motion(self.arm, q_then, q_now)
        target = self.target_cam.latest()
        depth = float(target.position_cam_m[2]) if target is not None else _DEFAULT_DEPTH_M
        cam = self.config.camera_model
        ray = np.array([(last.pixel[0] - cam.cx) / cam.fx, (last.pixel[1] - cam.cy) / cam.fy, 1.0])
        moved = rel[:3, :3] @ (ray * depth) + rel[:3, 3]
        if moved[2] <= 1e-3:
            return None
        pix = project_points(moved[None], self.config.camera_model)[0]
        base = project_points((ray * depth)[None], self.config.camera_model)[0]
        return float(pix[0] - base[0]), float(pix[1] - base[1])

    def _admits(self, frame: Frame) -> bool:
        return self.give_way is None or self.give_way.admits(frame.seq, frame.stamp_s)

    def _idle_skip(self, q: np.ndarray | None) -> bool:
        """No target and a still arm: PTAM only checks in now and then."""
        if self._selection is not None or q is None or self._ptam_q is None:
            return False
        still = float(np.max(np.abs(q - self._ptam_q))) < _STILL_RAD
        return still and self.clock.now() - self._ptam_s < _IDLE_POSE_INTERVAL_S

    async def _ptam_stage(self) -> None:
        version = self.frames.version
        while True:
            version, frame = await self.frames.next(version)
            q = self._joint_history.at(frame.stamp_s)
            if self._idle_skip(q) or not self._admits(frame):
                continue
            self._ptam_q, self._ptam_s = q, self.clock.now()
            prior = None if q is None else self.arm.forward(q, "camera")
            pose = await self.clock.run_blocking(self.ptam_step, frame, prior)
            await self.clock.run_blocking(self.footprint_step, frame, pose)
            self._poses[frame.seq] = pose
            while len(self._poses) > _POSE_HISTORY:
                self._poses.popitem(last=False)
            self.camera_pose.publish(pose)
            self.pose_rate.add(self.clock.now(), self.clock.now() - frame.stamp_s)
            self._pose_event.set()
            self._pose_event = asyncio.Event()

    # Synchronous stage bodies: each runs off the loop through ``clock.run_blocking`` (the
    # pipeline benchmark times them by name).

    def _gray(self, frame: Frame) -> np.ndarray:
        """The frame in grey, converted once for all the stages that need it."""
        with self._gray_lock:
            cached = self._grays.get(frame.seq)
        if cached is not None:
            return cached
        gray = to_gray(frame.image)
        with self._gray_lock:
            self._grays[frame.seq] = gray
            while len(self._grays) > _GRAY_CACHE:
                self._grays.popitem(last=False)
        return gray

    def sift_step(self, frame: Frame, hint: tuple[float, float] | None) -> TrackResult:
        return self.tracker.track(self._gray(frame), hint)

    def redetect_step(self, frame: Frame) -> TrackResult:
        return self.tracker.redetect(self._gray(frame))

    def ptam_step(self, frame: Frame, prior: np.ndarray | None) -> CameraPose:
        result = self.ptam.track(self._gray(frame), frame.stamp_s, prior)
        snap = self.ptam.snapshot()
        # The pipeline never rescales the map, so this pose and these points share one scale.
        pose_cw = result.pose_cw
        points = snap.points if snap is not None else np.empty((0, 3))
        return CameraPose(
            seq=frame.seq,
            stamp_s=frame.stamp_s,
            quality=str(result.quality),
            pose_cw=pose_cw,
            points_map=points,
            keyframes=result.keyframes,
            points=result.points,
            found_px=result.found_px,
            units_per_m=None if snap is None else snap.units_per_m,
            prior_camera_base=prior,
        )

    async def _scale_stage(self) -> None:
        # Readings queue up (boundedly) while one waits for PTAM to reach its time.
        pending: deque[RangeReading] = deque(maxlen=_PENDING_READINGS)
        arrived = asyncio.Event()

        async def collect() -> None:
            version = self.ranges.version
            while True:
                version, reading = await self.ranges.next(version)
                pending.append(reading)
                arrived.set()

        collector = asyncio.create_task(collect(), name="vision:sonar readings")
        try:
            await self._scale_samples(pending, arrived)
        finally:
            collector.cancel()
            await asyncio.gather(collector, return_exceptions=True)

    async def _scale_samples(self, pending: deque[RangeReading], arrived: asyncio.Event) -> None:
        while True:
            while not pending:
                arrived.clear()
                await arrived.wait()
            reading = pending.popleft()
            verdict = await self._scale_sample(reading)
            self.stats.scale_verdicts[verdict] = self.stats.scale_verdicts.get(verdict, 0) + 1
            if verdict == "accepted":
                self.scale.publish(self.scale_estimator.status)

    async def _scale_sample(self, reading: RangeReading) -> Verdict | str:
        if reading.status != "ok":
            return "status"
        max_age_s = self._pose_pairing_s()
        await self._poses_past(reading.stamp_s + max_age_s)
        pose = self._pose_near(reading.stamp_s, max_age_s)
        if pose is None:
            return "no pose"
        geometry = await self.clock.run_blocking(self.echo_step, pose, reading.stamp_s)
        if geometry is None:
            return "no surface"
        normal, distance = geometry
        return self.scale_estimator.add(reading, normal, distance)

    def _pose_pairing_s(self) -> float:
        """How far from a sonar reading its pose may be: half a PTAM frame interval at least
        (the echo geometry carries the pose to the reading's time through the arm's motion)."""
        fps = self.pose_rate.fps(self.clock.now())
        return _MAX_POSE_AGE_S if fps is None else max(_MAX_POSE_AGE_S, 0.5 / fps)

    async def _poses_past(self, stamp_s: float) -> None:
        """Wait (a bounded while) until PTAM has a pose from ``stamp_s`` on: a slow PTAM runs
        behind the sonar, and a reading must not be judged before its pose exists."""
        deadline = self.clock.now() + _POSE_WAIT_S
        while self.clock.now() < deadline:
            newest = next(reversed(self._poses.values()), None)
            if newest is not None and newest.stamp_s >= stamp_s:
                return
            event = self._pose_event
            try:
                await wait_for(self.clock, event.wait(), deadline - self.clock.now())
            except TimeoutError:
                return

    def _pose_near(self, stamp_s: float, max_age_s: float = _MAX_POSE_AGE_S) -> CameraPose | None:
        best: CameraPose | None = None
        for pose in reversed(self._poses.values()):
            if pose.pose_cw is None or pose.quality not in _USABLE:
                continue
            if best is None or abs(pose.stamp_s - stamp_s) < abs(best.stamp_s - stamp_s):
                best = pose
            if pose.stamp_s < stamp_s - max_age_s:
                break
        if best is None or abs(best.stamp_s - stamp_s) > max_age_s:
            return None
        return best

    def _units(self, pose: CameraPose) -> float | None:
        units = self.scale_estimator.value or pose.units_per_m
        return units if units is not None and math.isfinite(units) and units > 0 else None

    def footprint_step(self, frame: Frame, pose: CameraPose) -> None:
        """Follow the corners around the sonar footprint into this frame."""
        if not self.footprint.due(frame.stamp_s):
            return
        usable = pose.pose_cw is not None and pose.quality == "good"
        units = self._units(pose)
        spot = None
        if usable and units is not None:
            assert pose.pose_cw is not None
            spot = self.sonar_footprint.corner_window(pose.points_map, pose.pose_cw, units)
        foot_px, half_px = spot if spot is not None else (None, 0.0)
        gray = self._gray(frame)
        pose_cw = pose.pose_cw if usable else None
        self.footprint.update(gray, pose_cw, foot_px, half_px, frame.stamp_s)

    def echo_step(self, pose: CameraPose, stamp_s: float) -> tuple[np.ndarray, float] | None:
        """(normal, camera-to-surface distance in map units) where the sonar echo came from.

        The pose is carried to the reading's time with the arm's motion and the sonar footprint
        is found on the map's dominant plane. The panel has steps (wall, plate, caps) a few
        millimetres apart: the corners mapped around the footprint say which surface the echo
        came from; without them, the layer most nearby map points lie on.
        """
        assert pose.pose_cw is not None
        pose_cw = pose.pose_cw
        units = self._units(pose)
        if units is None:
            return None
        q_then, q_now = self._joint_history.at(pose.stamp_s), self._joint_history.at(stamp_s)
        if pose.prior_camera_base is not None and q_then is not None and q_now is not None:
            rel = camera_motion(self.arm, q_then, q_now)
            rel[:3, 3] *= units
            pose_cw = rel @ pose_cw
        return self.sonar_footprint.echo(pose.points_map, pose_cw, units, self.footprint)

    async def _target_stage(self) -> None:
        version = self.target_px.version
        while True:
            version, target = await self.target_px.next(version)
            track = target.track
            if not track.tracked or track.pixel is None or track.corners_px is None:
                continue
            pose = await self._pose_for(target.seq)
            if pose is None or pose.pose_cw is None or pose.quality not in _USABLE:
                continue
            scale, sigma = self._current_scale()
            estimate = await self.clock.run_blocking(self.target_step, target, pose, scale, sigma)
            if estimate is not None:
                self.target_cam.publish(estimate)
                self.target_rate.add(self.clock.now(), self.clock.now() - target.stamp_s)

    def target_step(
        self, target: TargetPixel, pose: CameraPose, scale: float | None, sigma: float | None
    ) -> TargetEstimate | None:
        """Record this view of the target's keypoints and corners; estimate it once λ is known."""
        track = target.track
        assert pose.pose_cw is not None and track.pixel is not None
        pose_cw = pose.pose_cw
        good = pose.quality == "good"
        if good and self._false_lock(track, pose_cw):
            return None  # its keypoints would also spoil the triangulation of the real ones
        if good:
            # A refreshed template numbers its keypoints anew, and its half-resolution copy has
            # keypoints of its own: keep each version's and each copy's apart.
            copy = 2 * track.template_version + int(track.half_resolution)
            ids = track.template_idx + _TEMPLATE_ID_STRIDE * copy
            self.keypoints.add(ids, track.matched_px, pose_cw)
        frame = self._frame_history.get(target.seq)
        if frame is not None and self.target_corners.due(frame.stamp_s):
            half_px = _TARGET_CORNER_WINDOW * self.config.vision.layer_radius_px
            self.target_corners.update(
                self._gray(frame), pose_cw if good else None, track.pixel, half_px, frame.stamp_s
            )
        if scale is None:
            return None
        local = np.vstack([self.keypoints.points()[0], self.target_corners.points()])
        pts = pose.points_map @ pose_cw[:3, :3].T + pose_cw[:3, 3]
        local_cam = local @ pose_cw[:3, :3].T + pose_cw[:3, 3]
        assert track.corners_px is not None
        estimate = self.target_estimator.estimate(
            pts, track.pixel, track.corners_px, scale, target.stamp_s, sigma, local_cam
        )
        if good and estimate is not None:
            at_cam = estimate.position_cam_m * scale  # metres to map units (visual ≈ λ·metric)
            self._target_map = pose_cw[:3, :3].T @ (at_cam - pose_cw[:3, 3])
        return estimate

    def _false_lock(self, track: TrackResult, pose_cw: np.ndarray) -> bool:
        """Whether the SIFT fix is far from where the map puts the target; if so the tracker
        is sent back there and the fix is dropped (no estimate: the arm halts on a stale
        target rather than go for the look-alike)."""
        anchor = self._target_map
        if anchor is None or track.pixel is None or track.corners_px is None:
            return False
        at_cam = pose_cw[:3, :3] @ anchor + pose_cw[:3, 3]
        if at_cam[2] <= 1e-9:
            return False
        expected = project_points(at_cam[None], self.config.camera_model)[0]
        gap_px = math.dist(track.pixel, expected)
        extent_px = float(np.max(np.ptp(track.corners_px, axis=0)))
        if gap_px <= max(_FALSE_LOCK_MIN_PX, _FALSE_LOCK_ROI_FRACTION * extent_px):
            return False
        self.stats.false_locks += 1
        log.warning(
            "target fix %.0f px from where the map puts it: a look-alike; searching there again",
            gap_px,
        )
        self.tracker.relocate(track, (float(expected[0]), float(expected[1])))
        return True

    def _current_scale(self) -> tuple[float | None, float | None]:
        status = self.scale_estimator.status
        if status.converged and status.value is not None:
            return status.value, status.sigma
        return None, None

    async def _pose_for(self, seq: int) -> CameraPose | None:
        """The PTAM result of frame ``seq``, waiting for it if PTAM is still on it."""
        while True:
            pose = self._poses.get(seq)
            if pose is not None:
                return pose
            newest = next(reversed(self._poses), None)
            if newest is not None and newest > seq:
                return None  # PTAM skipped that frame
            await self._pose_event.wait()

    # -- commands ----------------------------------------------------------------------------

    async def select(
        self, pixel: tuple[float, float], frame_seq: int | None = None
    ) -> tuple[float, float]:
        """Start tracking what the user touched at ``pixel`` of frame ``frame_seq``.

        The tap snaps to a nearby button, the template is built from that frame (or the newest
        if it is no longer kept); returns the (snapped) pixel. Raises TargetRejectedError when
        there is no frame yet or nothing trackable there.
        """
        frame = self._frame_history.get(frame_seq) if frame_seq is not None else None
        if frame is None:
            frame = self.frames.latest()
        if frame is None:
            raise TargetRejectedError("no camera frame yet")
        height, width = frame.image.shape[:2]
        x, y = float(pixel[0]), float(pixel[1])
        if not (0 <= x < width and 0 <= y < height):
            raise TargetRejectedError(f"({x:.0f}, {y:.0f}) lies outside the {width}×{height} image")
        gray = to_gray(frame.image)
        snapped = await self.clock.run_blocking(
            snap_to_button, gray, (x, y), self.config.vision.snap_radius_px
        )
        await self._cancel_redetect()
        self._redetect_started_s = -math.inf
        try:
            await self.clock.run_blocking(self.tracker.select, gray, snapped)
        except ValueError as exc:
            self._selection = None
            raise TargetRejectedError(str(exc)) from exc
        self.keypoints.reset()
        self.target_corners.reset()
        self._target_map = None
        self._selection = _Selection(frame.seq, snapped, (x, y))
        self._last_track = TargetPixel(frame.seq, frame.stamp_s, self.tracker.last or _lost())
        # Idle, PTAM looked at a frame a second; that rate says nothing about the computer, and
        # the mapping's motion follows PTAM's rate: measure it afresh from now on.
        self.pose_rate.reset()
        return snapped

    def clear_target(self) -> None:
        """Stop tracking (the task ended)."""
        self._selection = None
        self._last_track = None
        self.track_rate.reset()
        self.target_rate.reset()
        self.tracker.clear()
        self.keypoints.reset()
        self.target_corners.reset()
        self._target_map = None

    def reset_map(self) -> None:
        """Start a new map (and a new scale estimate)."""
        self.ptam.reset()
        self.scale_estimator.reset()
        self.keypoints.reset()
        self.target_corners.reset()
        self.footprint.reset()
        self._poses.clear()
        self._target_map = None

    # -- status and overlay --------------------------------------------------------------------

    def readiness(self) -> VisionReadiness:
        """The map, the scale and the target as the task decides on them."""
        track = self._last_track if self._selection is not None else None
        pose = self.camera_pose.latest()
        scale = self.scale_estimator.status
        return VisionReadiness(
            map_quality=Quality.UNINITIALIZED if pose is None else Quality(pose.quality),
            scale_converged=bool(scale.converged),
            scale_samples=scale.samples,
            tracking=bool(track is not None and track.track.tracked),
        )

    def status(self) -> dict[str, Any]:
        """The ``target``, ``map`` and ``scale`` fields of ``/api/status``."""
        ready = self.readiness()
        track = self._last_track if self._selection is not None else None
        target = self.target_cam.latest() if track is not None else None
        pose = self.camera_pose.latest()
        scale = self.scale_estimator.status
        return {
            "target": {
                "pixel": list(track.track.pixel) if track and track.track.pixel else None,
                "camera_m": None if target is None else [float(v) for v in target.position_cam_m],
                "tracking": ready.tracking,
            },
            "map": {
                "quality": str(ready.map_quality),
                "keyframes": 0 if pose is None else pose.keyframes,
                "points": 0 if pose is None else pose.points,
                # Before the first map: why there is none yet (the two-view start's last word).
                "init": self.ptam.init_message if pose is None or pose.keyframes == 0 else None,
            },
            "scale": {
                "value": scale.value,
                "samples": scale.samples,
                "converged": scale.converged,
                # What became of the sonar's readings (accepted, or why not): why a scale
                # does not converge.
                "verdicts": dict(self.stats.scale_verdicts),
            },
            "vision": self.pace().as_dict(),
        }

    def pace(self) -> VisionPace:
        """How fast the vision works now: the target's when one is tracked, else PTAM's."""
        now = self.clock.now()
        if self._selection is not None:
            return VisionPace(self.track_rate.fps(now), self.target_rate.latency_s(now))
        return VisionPace(self.pose_rate.fps(now), self.pose_rate.latency_s(now))

    def target_max_age_s(self) -> float:
        """How old the newest target may be and still count as current at this pace."""
        pace = self.pace()
        if pace.fps is None or pace.latency_s is None:
            return _FRESH_TARGET_S
        return max(_FRESH_TARGET_S, 1.5 * (pace.latency_s + 1.0 / pace.fps))

    def draw_overlay(self, image: np.ndarray, frame: Frame) -> None:
        """Stream overlay: projected map points, ROI, matched features and the target."""
        pose = self.camera_pose.latest()
        if pose is not None and len(pose.found_px):
            for u, v in pose.found_px.astype(int):
                cv2.circle(image, (int(u), int(v)), 1, (255, 200, 0), -1)
        track = self._last_track if self._selection is not None else None
        if track is None:
            return
        result = track.track
        for u, v in result.matched_px.astype(int):
            cv2.circle(image, (int(u), int(v)), 3, (0, 255, 255), 1)
        colour = (0, 220, 0) if result.tracked else (0, 0, 255)
        if result.corners_px is not None:
            cv2.polylines(image, [result.corners_px.astype(np.int32)], True, colour, 2)
        if result.pixel is not None:
            u, v = round(result.pixel[0]), round(result.pixel[1])
            cv2.drawMarker(image, (u, v), colour, cv2.MARKER_CROSS, 18, 2)
            target = self.target_cam.latest()
            if target is not None:
                text = f"{100 * float(target.position_cam_m[2]):.1f} cm"
                cv2.putText(
                    image,
                    text,
                    (u + 12, v - 12),
                    cv2.FONT_HERSHEY_SIMPLEX,
                    0.6,
                    colour,
                    2,
                    cv2.LINE_AA,
                )

    def frame(self, seq: int) -> Frame | None:
        """Camera frame ``seq`` while the vision still keeps it (the recent ones), else None."""
        return self._frame_history.get(seq)


def _lost() -> TrackResult:
    return TrackResult(quality=TrackQuality(tracked=False))
