"""Per-frame tracking: measure projected map points around a predicted pose, refine, grade it."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from wheelarm.config import PtamConfig
from wheelarm.vision.camera import PinholeCamera
from wheelarm.vision.ptam.map import MapSnapshot
from wheelarm.vision.ptam.measure import PointMeasurer
from wheelarm.vision.ptam.pose import refine_pose

# A second, fine measurement pass runs when the first pose moved the points this much (px):
# the references were then warped from a pose that far off. The arm's prior is typically
# 1-2 px off (a third of the frames beyond 1.5 px), which the patches' look does not notice.
_REFINE_SHIFT_PX = 3.0
# Per frame, a reference keyframe is only warped for at least this many points.
_MIN_REF_POINTS = 10
# A reference warped for an earlier frame serves this one while the two warps differ by less
# than this distortion (J − I per axis): 0.03 px at the edge of the LK window.
_REUSE_DISTORTION = 0.005
# The pyramid's top level is for a prediction far off. When the last one was within this
# (px), the first pass starts a level lower (LK's cost goes with the levels); the whole
# pyramid is tried when that pass does not track GOOD.
_NEAR_PRIOR_PX = 3.0


class Quality(StrEnum):
    """Tracking quality, spelled as in the web API's ``map.quality``."""

    UNINITIALIZED = "uninitialized"
    GOOD = "good"
    DODGY = "dodgy"
    LOST = "lost"


@dataclass(frozen=True, eq=False)
class TrackOutcome:
    """One tracking attempt against one snapshot."""

    pose_cw: np.ndarray
    quality: Quality
    found: int
    attempted: int
    index: np.ndarray  # (n,) attempted point indices into the snapshot
    found_mask: np.ndarray  # (n,) bool: measured and consistent with the pose
    measured_mask: np.ndarray  # (n,) bool: the image search converged
    ideal_px: np.ndarray  # (n, 2) measurements, ideal pixels
    raw_px: np.ndarray  # (n, 2) measurements, raw pixels
    prior_error_px: float | None = None  # median shift of the points from the predicted pose


def _priority(ids: np.ndarray) -> np.ndarray:
    # A fixed pseudo-random order per point id: the same subset is measured frame after frame
    # and it is spread evenly over the map.
    return (ids.astype(np.uint64) * np.uint64(2654435761)) % np.uint64(1 << 32)


class Tracker:
    """Stateless per frame: the facade supplies the snapshot and the predicted pose."""

    def __init__(self, camera: PinholeCamera, cfg: PtamConfig) -> None:
        self.camera = camera
        self.cfg = cfg
        self.measurer = PointMeasurer(
            camera,
            cfg.lk_window_px,
            cfg.lk_levels,
            cfg.lk_max_error,
            min_ref_points=_MIN_REF_POINTS,
            reuse_distortion=_REUSE_DISTORTION,
        )

    def grade(self, found: int, attempted: int) -> Quality:
        cfg = self.cfg
        ratio = found / attempted if attempted else 0.0
        # Many consistent points keep the pose trustworthy even when most of the view is
        # occluded: that is DODGY, not LOST.
        if found < cfg.min_points or (ratio < cfg.lost_ratio and found < cfg.min_good_points):
            return Quality.LOST
        if found >= cfg.min_good_points and ratio >= cfg.good_ratio:
            return Quality.GOOD
        return Quality.DODGY

    def select(self, snap: MapSnapshot, pose_cw: np.ndarray) -> np.ndarray:
        """Indices of map points predicted in view, at most ``track_points`` of them."""
        pc = snap.points @ pose_cw[:3, :3].T + pose_cw[:3, 3]
        ideal, z = self.camera.project_ideal(pc)
        raw = self.camera.raw_from_ideal(ideal)
        visible = np.flatnonzero((z > 1e-6) & self.camera.in_image(raw, self.cfg.lk_window_px / 2))
        if visible.size > self.cfg.track_points:
            order = np.argsort(_priority(snap.point_ids[visible]), kind="stable")
            visible = np.sort(visible[order[: self.cfg.track_points]])
        return visible

    def track(
        self,
        snap: MapSnapshot,
        gray: np.ndarray,
        pose_pred: np.ndarray,
        last_prior_error_px: float | None = None,
    ) -> TrackOutcome:
        """Measure the selected points from ``pose_pred`` (coarse to fine) and refine the pose.

        ``last_prior_error_px``: how far off the previous frame's prediction was, if known.
        """
        levels = self.cfg.lk_levels
        near = last_prior_error_px is not None and last_prior_error_px <= _NEAR_PRIOR_PX
        if levels > 0 and near:
            outcome = self._track(snap, gray, pose_pred, levels - 1)
            if outcome.quality == Quality.GOOD:
                return outcome
        return self._track(snap, gray, pose_pred, levels)

    def _track(
        self, snap: MapSnapshot, gray: np.ndarray, pose_pred: np.ndarray, levels: int
    ) -> TrackOutcome:
        idx = self.select(snap, pose_pred)
        meas = self.measurer.measure(snap, gray, pose_pred, idx, levels=levels)
        ideal = self.camera.ideal_from_raw(meas.raw_px)
        pose, err = self._fit(snap, pose_pred, meas.index, ideal, meas.ok)
        shift = None
        if err is not None and meas.index.size:
            shift = self._shift_px(snap.points[meas.index], pose_pred, pose)
            if shift > _REFINE_SHIFT_PX:
                # The prior was off: warp the references again from the better pose and
                # measure at full resolution around it.
                meas2 = self.measurer.measure(snap, gray, pose, idx, levels=1)
                ideal2 = self.camera.ideal_from_raw(meas2.raw_px)
                pose2, err2 = self._fit(snap, pose, meas2.index, ideal2, meas2.ok)
                if err2 is not None:
                    pose, err, meas, ideal = pose2, err2, meas2, ideal2
        attempted = int(meas.index.size)
        if err is None:
            found_mask = np.zeros(attempted, dtype=bool)
        else:
            found_mask = meas.ok & (err < self.cfg.inlier_px)
        found = int(found_mask.sum())
        quality = self.grade(found, attempted)
        return TrackOutcome(
            pose_cw=pose if err is not None else pose_pred,
            quality=quality,
            found=found,
            attempted=attempted,
            index=meas.index,
            found_mask=found_mask,
            measured_mask=meas.ok,
            ideal_px=ideal,
            raw_px=meas.raw_px,
            prior_error_px=shift,
        )

    def _fit(
        self,
        snap: MapSnapshot,
        pose0: np.ndarray,
        index: np.ndarray,
        ideal: np.ndarray,
        ok: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray | None]:
        if int(ok.sum()) < self.cfg.min_points:
            return pose0, None
        fit = refine_pose(self.camera, pose0, snap.points[index[ok]], ideal[ok])
        err = np.full(index.size, np.inf)
        err[ok] = fit.error_px
        return fit.pose_cw, err

    def _shift_px(self, points: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
        pa, _ = self.camera.project_ideal(points @ a[:3, :3].T + a[:3, 3])
        pb, _ = self.camera.project_ideal(points @ b[:3, :3].T + b[:3, 3])
        return float(np.median(np.linalg.norm(pa - pb, axis=1)))
