"""The PTAM facade: initialise, track every frame, map in the background, relocalise, rescale.

Frames and poses:
    The map frame is the camera frame of the first keyframe; its unit is arbitrary (the first
    map's mean depth is ``vision.ptam.init_depth``) until the scale estimator rescales it.
    ``pose_cw`` is camera-from-map (X_cam = R X_map + t), OpenCV camera axes.
    ``prior_camera_base`` is the camera-to-base pose from the arm's forward kinematics (metric,
    what ``ArmModel.forward(q, "camera")`` returns) at the frame's time; only relative motion
    between frames is used, converted to map units with the map's current units per metre.

Threading:
    ``track`` is synchronous and meant to run off the event loop (``clock.run_blocking``); it
    never waits for the mapper, which runs in ``executor`` (owned when not given). ``rescale``,
    ``reset``, ``map_points``, ``snapshot`` and the properties may be called from any thread.
"""

from __future__ import annotations

import logging
import threading
from concurrent.futures import Executor, Future
from dataclasses import dataclass, field, replace
from types import TracebackType

import numpy as np

from wheelarm.config import CameraModelConfig, VisionConfig
from wheelarm.geometry import invert, se3_exp
from wheelarm.vision.camera import PinholeCamera
from wheelarm.vision.ptam.initializer import Initializer, InitialMap
from wheelarm.vision.ptam.lie import camera_centre, se3_log
from wheelarm.vision.ptam.map import MapSnapshot, MapStore, similarity_pose_cw
from wheelarm.vision.ptam.mapmaker import KeyFrameCandidate, MapMaker, initial_snapshot
from wheelarm.vision.ptam.mapper import Mapper
from wheelarm.vision.ptam.relocaliser import Relocaliser
from wheelarm.vision.ptam.tracker import Quality, Tracker, TrackOutcome

__all__ = ["Ptam", "Quality", "TrackResult"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class TrackResult:
    """The outcome of one ``Ptam.track`` call.

    ``pose_cw`` is None until the map exists; on LOST it is the best guess (the prior), not a
    measurement. ``found``/``attempted`` count map points (during initialisation: corners still
    followed / corners started). ``found_px`` are the raw pixels of the found points (overlay).
    ``snapshot`` is the map this pose was measured against: pose and ``snapshot.points`` share
    one scale and gauge even if the mapper or a rescale has moved on since.
    """

    stamp_s: float
    quality: Quality
    pose_cw: np.ndarray | None
    found: int
    attempted: int
    keyframes: int
    points: int
    found_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    initialised: bool = False  # this frame completed initialisation
    keyframe_added: bool = False  # this frame was handed to the mapper
    relocalised: bool = False  # this frame recovered from loss
    message: str = ""
    snapshot: MapSnapshot | None = None
    good_streak: int = 0  # consecutive GOOD frames up to this one (servo only after a few)


@dataclass(frozen=True)
class _Anchor:
    """The last well-tracked frame, from which the arm prior propagates the pose."""

    pose_cw: np.ndarray
    prior: np.ndarray | None
    stamp_s: float


class Ptam:
    """PTAM-style monocular tracking and mapping of the (planar) scene ahead of the camera.

    ``Ptam(camera_model, vision_config, executor=None)``; then per frame
    ``track(gray, stamp_s, prior_camera_base=None) -> TrackResult``. Initialisation is
    automatic: keep feeding frames during a small exploratory motion (a few cm sideways; pure
    rotation cannot initialise). ``map_points()`` / ``snapshot()`` give thread-safe views of the
    map, ``rescale(factor, about)`` scales it without a pose jump, ``reset()`` starts over,
    ``close()`` stops the mapper.
    """

    def __init__(
        self,
        camera_model: CameraModelConfig,
        vision: VisionConfig,
        executor: Executor | None = None,
    ) -> None:
        self.camera = PinholeCamera.from_config(camera_model)
        self.cfg = vision.ptam
        self._store = MapStore()
        self._initializer = Initializer(self.camera, self.cfg)
        self._tracker = Tracker(self.camera, self.cfg)
        self._relocaliser = Relocaliser(
            self.camera,
            min_inliers=max(self.cfg.min_points, 12),
            corner_quality=self.cfg.corner_quality,
        )
        self._mapper = Mapper(
            self._store,
            MapMaker(self.camera, self.cfg, vision.max_keyframes, vision.max_map_points),
            executor,
        )
        self._lock = threading.Lock()
        self._clear_tracking()

    def _clear_tracking(self) -> None:
        # The initialisation attempt in the mapper's pool (its result is dropped on reset).
        self._init_future: Future[InitialMap | None] | None = None
        self._pose: np.ndarray | None = None
        self._last_stamp: float | None = None
        self._velocity = np.zeros(6)  # twist per second, camera frame
        self._anchor: _Anchor | None = None
        self._quality = Quality.UNINITIALIZED
        self._lost_frames = 0
        self._good_streak = 0
        self._frames_since_kf = 0
        self._prior_error_px: float | None = None  # how far off the last prediction was
        self._attempted = np.zeros(0, np.int64)
        self._found = np.zeros(0, np.int64)

    # -- per frame ---------------------------------------------------------------------------

    def track(
        self, gray: np.ndarray, stamp_s: float, prior_camera_base: np.ndarray | None = None
    ) -> TrackResult:
        """Track one grey uint8 frame (raw, as captured) taken at ``stamp_s``.

        ``prior_camera_base`` (4×4, metric) is the forward-kinematics camera pose at the same
        time; without it a decaying constant-velocity model predicts the motion.
        """
        if gray.ndim != 2 or gray.dtype != np.uint8:
            raise ValueError(f"track() needs a grey uint8 image (got {gray.dtype}, {gray.shape})")
        size = (self.camera.height, self.camera.width)
        if gray.shape != size:
            raise ValueError(f"frame is {gray.shape}, camera_model says {size} (rows, cols)")
        prior = None if prior_camera_base is None else np.asarray(prior_camera_base, dtype=float)
        with self._lock:
            snap = self._store.current()
            if snap is None:
                return self._initialise(gray, stamp_s, prior)
            return self._track(snap, gray, stamp_s, prior)

    def _initialise(
        self, gray: np.ndarray, stamp_s: float, prior: np.ndarray | None
    ) -> TrackResult:
        """Follow the corners in this frame; the two-view attempt (tens of ms) runs in the
        mapper's pool, never on the frame's path, and its map is taken up by a later frame."""
        init = self._take_initial_map()
        if init is None:
            pending = self._initializer.feed(gray, stamp_s, prior)
            if pending is not None and self._init_future is None:
                self._init_future = self._mapper.run(self._initializer.attempt, pending)
                init = self._take_initial_map()  # an inline executor has finished already
        status = self._initializer.status
        if init is None:
            return TrackResult(
                stamp_s,
                Quality.UNINITIALIZED,
                None,
                status.tracked,
                status.started,
                0,
                0,
                message=status.message,
            )
        snap = initial_snapshot(init, self.camera)
        self._store.install(snap)
        self._pose = init.pose1_cw.copy()
        self._last_stamp = init.views.stamp1_s
        self._anchor = _Anchor(self._pose, init.views.prior1, init.views.stamp1_s)
        self._quality = Quality.GOOD
        self._good_streak = 1
        self._frames_since_kf = 0
        n = snap.n_points
        message = f"initialised: {n} points, {init.parallax_deg:.1f}° parallax"
        if init.views.stamp1_s != stamp_s:
            # The map is of an earlier frame: this one is tracked against it.
            tracked = self._track(snap, gray, stamp_s, prior)
            return replace(tracked, initialised=True, message=message)
        return TrackResult(
            stamp_s,
            Quality.GOOD,
            self._pose.copy(),
            n,
            n,
            len(snap.keyframes),
            n,
            found_px=self.camera.raw_from_ideal(init.px1),
            initialised=True,
            message=message,
            snapshot=self._store.current(),
            good_streak=1,
        )

    def _take_initial_map(self) -> InitialMap | None:
        """The finished initialisation attempt's map (None while running or after a failed
        one, which lets the next frame with enough motion try again)."""
        future = self._init_future
        if future is None or not future.done():
            return None
        self._init_future = None
        try:
            return future.result()
        except Exception:  # the tracker must keep going; the next frame tries again
            log.exception("map initialisation failed")
            return None

    def _predict(self, stamp_s: float, prior: np.ndarray | None, snap: MapSnapshot) -> np.ndarray:
        anchor = self._anchor
        assert anchor is not None and self._pose is not None
        units = snap.units_per_m
        if prior is not None and anchor.prior is not None and units is not None:
            rel = invert(prior) @ anchor.prior  # anchor camera → this camera, metric
            rel[:3, 3] *= units
            return rel @ anchor.pose_cw
        dt = 0.0 if self._last_stamp is None else max(stamp_s - self._last_stamp, 0.0)
        return se3_exp(self._velocity * dt * self.cfg.velocity_decay) @ self._pose

    def _track(
        self, snap: MapSnapshot, gray: np.ndarray, stamp_s: float, prior: np.ndarray | None
    ) -> TrackResult:
        pred = self._predict(stamp_s, prior, snap)
        outcome = self._tracker.track(snap, gray, pred, self._prior_error_px)
        relocalised = False
        if self._lost_frames >= self.cfg.lost_frames and outcome.quality != Quality.GOOD:
            guided = (
                prior is not None and self._anchor is not None and self._anchor.prior is not None
            )
            candidate = self._relocaliser.estimate(snap, gray, pred if guided else None)
            if candidate is not None:
                retry = self._tracker.track(snap, gray, candidate)
                if retry.quality == Quality.GOOD:
                    outcome, relocalised = retry, True
        if outcome.quality == Quality.GOOD and self._lost_frames >= self.cfg.lost_frames:
            relocalised = True
        self._update_state(snap, outcome, stamp_s, prior, pred)
        # A relocalised pose was measured from the relocaliser's guess, not from the prediction.
        predicted_well = outcome.quality == Quality.GOOD and not relocalised
        self._prior_error_px = outcome.prior_error_px if predicted_well else None
        keyframe = self._maybe_keyframe(snap, gray, outcome, stamp_s, prior)
        found = outcome.found_mask
        return TrackResult(
            stamp_s,
            outcome.quality,
            None if self._pose is None else self._pose.copy(),
            outcome.found,
            outcome.attempted,
            len(snap.keyframes),
            snap.n_points,
            found_px=outcome.raw_px[found],
            keyframe_added=keyframe,
            relocalised=relocalised,
            message="relocalised" if relocalised else "",
            snapshot=snap,
            good_streak=self._good_streak,
        )

    def _update_state(
        self,
        snap: MapSnapshot,
        outcome: TrackOutcome,
        stamp_s: float,
        prior: np.ndarray | None,
        pred: np.ndarray,
    ) -> None:
        dt = None if self._last_stamp is None else stamp_s - self._last_stamp
        if outcome.quality == Quality.LOST:
            self._lost_frames += 1
            self._velocity *= self.cfg.velocity_decay
            self._pose = pred
        else:
            # After a loss the previous pose was only a guess: no velocity from the jump.
            was_tracked = self._lost_frames == 0
            self._lost_frames = 0
            if was_tracked and dt is not None and dt > 1e-6 and self._pose is not None:
                self._velocity = se3_log(outcome.pose_cw @ invert(self._pose)) / dt
            else:
                self._velocity = np.zeros(6)
            self._pose = outcome.pose_cw
            self._anchor = _Anchor(outcome.pose_cw, prior, stamp_s)
            if outcome.quality == Quality.GOOD:
                self._count(snap, outcome)
        self._quality = outcome.quality
        self._good_streak = self._good_streak + 1 if outcome.quality == Quality.GOOD else 0
        self._last_stamp = stamp_s
        self._frames_since_kf += 1

    def _count(self, snap: MapSnapshot, outcome: TrackOutcome) -> None:
        """Per point id: how often it was measured and then agreed with the pose (PTAM).

        Points the image search did not find (occluded, out of view) are not counted, so a
        hand over part of the lens does not cull that part of the map.
        """
        if snap.next_point_id > self._attempted.size:
            grow = snap.next_point_id - self._attempted.size
            self._attempted = np.concatenate((self._attempted, np.zeros(grow, np.int64)))
            self._found = np.concatenate((self._found, np.zeros(grow, np.int64)))
        ids = snap.point_ids[outcome.index[outcome.measured_mask]]
        self._attempted[ids] += 1
        self._found[snap.point_ids[outcome.index[outcome.found_mask]]] += 1

    def _maybe_keyframe(
        self,
        snap: MapSnapshot,
        gray: np.ndarray,
        outcome: TrackOutcome,
        stamp_s: float,
        prior: np.ndarray | None,
    ) -> bool:
        cfg = self.cfg
        if outcome.quality != Quality.GOOD or self._frames_since_kf < cfg.keyframe_min_frames:
            return False
        if not self._mapper.accepts_keyframe:
            return False
        c = camera_centre(outcome.pose_cw)
        depth = abs(float(snap.plane_n @ c) - snap.plane_d)
        nearest = float(np.min(np.linalg.norm(snap.keyframe_centres() - c, axis=1)))
        if nearest < cfg.keyframe_min_baseline * depth:
            return False
        found = outcome.found_mask
        ids = snap.point_ids
        cand = KeyFrameCandidate(
            image=gray.copy(),
            pose_cw=outcome.pose_cw.copy(),
            stamp_s=stamp_s,
            prior_camera_base=None if prior is None else prior.copy(),
            obs_ids=ids[outcome.index[found]],
            obs_px=outcome.ideal_px[found],
            stat_ids=ids.copy(),
            stat_attempted=self._attempted[ids],
            stat_found=self._found[ids],
        )
        if not self._mapper.submit(cand):
            return False
        self._frames_since_kf = 0
        return True

    # -- map access and control --------------------------------------------------------------

    @property
    def quality(self) -> Quality:
        """Quality of the last tracked frame."""
        return self._quality

    def quality_at(self, now_s: float) -> Quality:
        """Quality as of ``now_s``: LOST when no frame arrived for ``vision.ptam.stale_s``."""
        last = self._last_stamp
        stale = last is not None and now_s - last > self.cfg.stale_s
        if self._quality != Quality.UNINITIALIZED and stale:
            return Quality.LOST
        return self._quality

    @property
    def pose_cw(self) -> np.ndarray | None:
        """Last camera-from-map pose (a copy), None before initialisation."""
        pose = self._pose
        return None if pose is None else pose.copy()

    @property
    def initialised(self) -> bool:
        return self._store.current() is not None

    @property
    def keyframe_count(self) -> int:
        snap = self._store.current()
        return 0 if snap is None else len(snap.keyframes)

    @property
    def point_count(self) -> int:
        snap = self._store.current()
        return 0 if snap is None else snap.n_points

    @property
    def init_message(self) -> str:
        """Where the map's initialisation stands (or why its last attempt failed)."""
        return self._initializer.status.message

    @property
    def units_per_m(self) -> float | None:
        """Map units per metre estimated from the arm's kinematics (None if unknown)."""
        snap = self._store.current()
        return None if snap is None else snap.units_per_m

    @property
    def mapper_error(self) -> BaseException | None:
        """The last exception a mapping job raised (it is also logged)."""
        return self._mapper.last_error

    def snapshot(self) -> MapSnapshot | None:
        """The current immutable map (keyframes, points, observations); do not modify arrays."""
        return self._store.current()

    def map_points(self) -> np.ndarray:
        """(N, 3) copy of the map points in the map frame (empty before initialisation)."""
        snap = self._store.current()
        return np.zeros((0, 3)) if snap is None else snap.points.copy()

    def rescale(self, factor: float, about: np.ndarray | None = None) -> None:
        """Scale the map by ``factor`` about ``about`` (map frame; default the camera centre).

        With the fixed point at the camera centre the camera pose does not change at all, so
        the tracker and anything servoing on it see no jump; mapping results computed meanwhile
        are rescaled the same way when they land. No-op before initialisation. Waits for a
        ``track`` call in progress (one frame's work), so call it off the event loop.
        """
        if not np.isfinite(factor) or factor <= 0:
            raise ValueError(f"rescale factor must be positive and finite (got {factor})")
        with self._lock:
            if self._pose is None:
                return
            fix = camera_centre(self._pose) if about is None else np.asarray(about, dtype=float)
            if self._store.rescale(factor, fix) is None:
                return
            self._pose = similarity_pose_cw(self._pose, factor, fix)
            self._velocity[:3] *= factor
            if self._anchor is not None:
                a = self._anchor
                self._anchor = _Anchor(
                    similarity_pose_cw(a.pose_cw, factor, fix), a.prior, a.stamp_s
                )

    def reset(self) -> None:
        """Forget the map and start initialising again with the next frame."""
        with self._lock:
            self._mapper.abort()
            self._store.reset()
            self._initializer.reset()
            self._clear_tracking()

    def wait_mapper_idle(self, timeout_s: float | None = None) -> bool:
        """Block until queued mapping work is done (tests, benchmarks); False on timeout."""
        return self._mapper.wait_idle(timeout_s)

    def close(self) -> None:
        """Stop mapping (aborting a global bundle adjustment) and release an owned pool."""
        self._mapper.close()

    def __enter__(self) -> Ptam:
        return self

    def __exit__(
        self,
        _exc_type: type[BaseException] | None,
        _exc: BaseException | None,
        _tb: TracebackType | None,
    ) -> None:
        self.close()
