"""Map editing for the mapper: keyframe insertion, new points, bundle adjustment, culling.

Everything here is synchronous and works on immutable snapshots: a job reads one `MapSnapshot`
and returns a new one; `wheelarm.vision.ptam.mapper` runs the jobs in a pool.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import cv2
import numpy as np

from wheelarm.config import PtamConfig
from wheelarm.vision.camera import PinholeCamera
from wheelarm.vision.ptam.bundle import BundleProblem, bundle_adjust
from wheelarm.vision.ptam.corners import detect_corners
from wheelarm.vision.ptam.initializer import InitialMap
from wheelarm.vision.ptam.lie import rotation_angle
from wheelarm.vision.ptam.map import KeyFrame, MapSnapshot, fit_plane
from wheelarm.vision.ptam.measure import (
    PointMeasurer,
    apply_homography,
    plane_homography,
    reference_order,
)
from wheelarm.vision.ptam.relocaliser import thumbnail, upright_orb
from wheelarm.vision.ptam.triangulation import triangulate

_LOCAL_NEIGHBOURS = 4  # keyframes bundle-adjusted with the newest one (PTAM)
_EXTRA_VIEWS = 2  # older keyframes new points are also looked for in
_MIN_FK_BASELINE_M = 0.02  # keyframe pairs closer than this do not inform the map's unit
_BAD_POINT_MIN_TRIES = 10
_BAD_POINT_RATIO = 0.3


@dataclass(frozen=True, eq=False)
class KeyFrameCandidate:
    """What the tracker hands over: the frame, its pose and the points it measured."""

    image: np.ndarray
    pose_cw: np.ndarray
    stamp_s: float
    prior_camera_base: np.ndarray | None
    obs_ids: np.ndarray  # point ids found in this frame
    obs_px: np.ndarray  # their ideal pixels
    stat_ids: np.ndarray  # tracking statistics since the points were made
    stat_attempted: np.ndarray
    stat_found: np.ndarray


class _Work:
    """A mutable copy of a snapshot's arrays while a job edits them."""

    def __init__(self, snap: MapSnapshot) -> None:
        self.base = snap
        self.keyframes = list(snap.keyframes)
        self.point_ids = snap.point_ids.copy()
        self.points = snap.points.copy()
        self.obs_kf = snap.obs_kf.copy()
        self.obs_pt = snap.obs_pt.copy()
        self.obs_px = snap.obs_px.copy()
        self.next_point_id = snap.next_point_id
        self.next_kf_id = snap.next_kf_id

    def add_points(self, xyz: np.ndarray) -> np.ndarray:
        n = xyz.shape[0]
        start = self.points.shape[0]
        self.points = np.vstack((self.points, xyz))
        self.point_ids = np.concatenate(
            (self.point_ids, np.arange(self.next_point_id, self.next_point_id + n, dtype=np.int64))
        )
        self.next_point_id += n
        return np.arange(start, start + n)

    def add_obs(self, kf: int, pts: np.ndarray, px: np.ndarray) -> None:
        have = self.obs_pt[self.obs_kf == kf]
        fresh = ~np.isin(pts, have)
        pts = pts[fresh]
        self.obs_kf = np.concatenate((self.obs_kf, np.full(pts.size, kf, dtype=np.int64)))
        self.obs_pt = np.concatenate((self.obs_pt, pts.astype(np.int64)))
        self.obs_px = np.vstack((self.obs_px, px[fresh]))

    def keep_obs(self, keep: np.ndarray) -> None:
        self.obs_kf, self.obs_pt, self.obs_px = (
            self.obs_kf[keep],
            self.obs_pt[keep],
            self.obs_px[keep],
        )

    def keep_points(self, keep: np.ndarray) -> None:
        remap = np.cumsum(keep) - 1
        obs_keep = keep[self.obs_pt]
        self.keep_obs(obs_keep)
        self.obs_pt = remap[self.obs_pt]
        self.points, self.point_ids = self.points[keep], self.point_ids[keep]

    def drop_keyframe(self, k: int) -> None:
        self.keep_obs(self.obs_kf != k)
        self.obs_kf = np.where(self.obs_kf > k, self.obs_kf - 1, self.obs_kf)
        del self.keyframes[k]

    def cap_points(self, max_points: int, newest: int) -> None:
        """Keep at most ``max_points``: those the newest keyframe sees, then the most observed.

        Press after press over the same panel adds new points for corners the map already has;
        without a bound the map (and each frame's tracking) grew with every press."""
        n = self.points.shape[0]
        if n <= max_points:
            return
        counts = np.bincount(self.obs_pt, minlength=n)
        seen_now = np.zeros(n, dtype=bool)
        seen_now[self.obs_pt[self.obs_kf == newest]] = True
        # lexsort: the last key is the primary one; newer points win ties.
        order = np.lexsort((self.point_ids, counts, seen_now))
        keep = np.zeros(n, dtype=bool)
        keep[order[-max_points:]] = True
        self.keep_points(keep)

    def prune(self) -> None:
        """Drop points with fewer than two observations or behind a camera observing them."""
        counts = np.bincount(self.obs_pt, minlength=self.points.shape[0])
        poses = np.array([kf.pose_cw for kf in self.keyframes])
        z = np.einsum("mj,mj->m", poses[self.obs_kf, 2, :3], self.points[self.obs_pt])
        z += poses[self.obs_kf, 2, 3]
        behind = np.zeros(self.points.shape[0], dtype=bool)
        behind[self.obs_pt[z <= 0]] = True
        self.keep_points((counts >= 2) & ~behind)

    def snapshot(self) -> MapSnapshot:
        keyframes = tuple(self.keyframes)
        normal, d = fit_plane(self.points, keyframes[0].centre)
        return replace(
            self.base,
            keyframes=keyframes,
            point_ids=self.point_ids,
            points=self.points,
            obs_kf=self.obs_kf,
            obs_pt=self.obs_pt,
            obs_px=self.obs_px,
            plane_n=normal,
            plane_d=d,
            units_per_m=_units_per_m(keyframes, self.base.units_per_m),
            next_point_id=self.next_point_id,
            next_kf_id=self.next_kf_id,
        )


def _units_per_m(keyframes: tuple[KeyFrame, ...], fallback: float | None) -> float | None:
    """Median ratio of map baseline to kinematic baseline over keyframe pairs far enough apart."""
    priors = [
        (kf.centre, kf.prior_camera_base) for kf in keyframes if kf.prior_camera_base is not None
    ]
    if len(priors) < 2:
        return fallback
    centres = np.array([c for c, _ in priors])
    metric = np.array([p[:3, 3] for _, p in priors])
    iu = np.triu_indices(len(priors), 1)
    d_map = np.linalg.norm(centres[iu[0]] - centres[iu[1]], axis=1)
    d_fk = np.linalg.norm(metric[iu[0]] - metric[iu[1]], axis=1)
    far = d_fk > _MIN_FK_BASELINE_M
    if not far.any():
        return fallback
    return float(np.median(d_map[far] / d_fk[far]))


def _keyframe(
    kf_id: int,
    image: np.ndarray,
    pose_cw: np.ndarray,
    stamp_s: float,
    prior: np.ndarray | None,
) -> KeyFrame:
    return KeyFrame(kf_id, pose_cw, image, thumbnail(image), stamp_s, prior)


def _with_descriptors(work: _Work, k: int, camera: PinholeCamera, orb: cv2.ORB) -> None:
    """Attach relocalisation descriptors of the points keyframe ``k`` observes."""
    sel = work.obs_kf == k
    raw = camera.raw_from_ideal(work.obs_px[sel])
    kept, desc = upright_orb(orb, work.keyframes[k].image, raw)
    ids = work.point_ids[work.obs_pt[sel][kept]]
    work.keyframes[k] = replace(work.keyframes[k], reloc_ids=ids, reloc_desc=desc)


def initial_snapshot(init: InitialMap, camera: PinholeCamera) -> MapSnapshot:
    """The first map: two keyframes and the initial points (ids 0..N-1)."""
    n = init.points.shape[0]
    views = init.views
    kf0 = _keyframe(0, views.image0, np.eye(4), views.stamp0_s, views.prior0)
    kf1 = _keyframe(1, views.image1, init.pose1_cw, views.stamp1_s, views.prior1)
    normal, d = fit_plane(init.points, np.zeros(3))
    snap = MapSnapshot(
        epoch=0,
        version=0,
        keyframes=(kf0, kf1),
        point_ids=np.arange(n, dtype=np.int64),
        points=init.points.copy(),
        obs_kf=np.concatenate((np.zeros(n, np.int64), np.ones(n, np.int64))),
        obs_pt=np.concatenate((np.arange(n), np.arange(n))).astype(np.int64),
        obs_px=np.vstack((init.px0, init.px1)),
        plane_n=normal,
        plane_d=d,
        units_per_m=init.units_per_m,
        next_point_id=n,
        next_kf_id=2,
    )
    work = _Work(snap)
    orb = cv2.ORB.create()
    for k in range(2):
        _with_descriptors(work, k, camera, orb)
    return work.snapshot()


class MapMaker:
    """The mapping computations themselves, synchronous; `Mapper` runs them in the pool."""

    def __init__(
        self, camera: PinholeCamera, cfg: PtamConfig, max_keyframes: int, max_points: int
    ) -> None:
        self.camera = camera
        self.cfg = cfg
        self.max_keyframes = max_keyframes
        self.max_points = max_points
        self.measurer = PointMeasurer(camera, cfg.lk_window_px, cfg.lk_levels, cfg.lk_max_error)
        self.orb = cv2.ORB.create()
        self.intrinsics = (camera.fx, camera.fy, camera.cx, camera.cy)

    def add_keyframe(self, snap: MapSnapshot, cand: KeyFrameCandidate) -> tuple[MapSnapshot, int]:
        """The snapshot with the candidate as a keyframe, its observations and new points."""
        work = _Work(snap)
        self._cull_bad_points(work, cand)
        k = len(work.keyframes)
        work.keyframes.append(
            _keyframe(
                work.next_kf_id, cand.image, cand.pose_cw, cand.stamp_s, cand.prior_camera_base
            )
        )
        work.next_kf_id += 1
        where = np.searchsorted(work.point_ids, cand.obs_ids)
        where = np.clip(where, 0, max(work.point_ids.size - 1, 0))
        alive = (work.point_ids.size > 0) & (work.point_ids[where] == cand.obs_ids)
        work.add_obs(k, where[alive], cand.obs_px[alive])
        self._observe_existing(work, k, cand.image)
        self._new_points(work, k)
        if len(work.keyframes) > self.max_keyframes:
            k = self._drop_farthest(work, k)
        work.prune()
        work.cap_points(self.max_points, k)
        _with_descriptors(work, k, self.camera, self.orb)
        return work.snapshot(), k

    def _cull_bad_points(self, work: _Work, cand: KeyFrameCandidate) -> None:
        tried = cand.stat_attempted >= _BAD_POINT_MIN_TRIES
        bad_ids = cand.stat_ids[tried & (cand.stat_found < _BAD_POINT_RATIO * cand.stat_attempted)]
        if bad_ids.size:
            work.keep_points(~np.isin(work.point_ids, bad_ids))

    def _observe_existing(self, work: _Work, k: int, image: np.ndarray) -> None:
        """Measure the map points visible in keyframe ``k`` that the tracker did not use."""
        pose = work.keyframes[k].pose_cw
        snap = work.snapshot()
        seen = work.obs_pt[work.obs_kf == k]
        missing = np.setdiff1d(np.arange(work.points.shape[0]), seen)
        if missing.size == 0:
            return
        meas = self.measurer.measure(snap, image, pose, missing, exclude_kf=k)
        self._accept(work, k, pose, meas.index, meas.raw_px, meas.ok)

    def _accept(
        self,
        work: _Work,
        k: int,
        pose: np.ndarray,
        index: np.ndarray,
        raw_px: np.ndarray,
        ok: np.ndarray,
    ) -> None:
        if not ok.any():
            return
        ideal = self.camera.ideal_from_raw(raw_px[ok])
        idx = index[ok]
        pc = work.points[idx] @ pose[:3, :3].T + pose[:3, 3]
        proj, z = self.camera.project_ideal(pc)
        good = (z > 0) & (np.linalg.norm(proj - ideal, axis=1) < self.cfg.inlier_px)
        work.add_obs(k, idx[good], ideal[good])

    def _new_points(self, work: _Work, k: int) -> None:
        cfg = self.cfg
        if cfg.new_points_per_keyframe == 0 or k == 0:
            return
        cam = self.camera
        kf = work.keyframes[k]
        mask = np.full(kf.image.shape[:2], 255, np.uint8)
        seen = self.camera.raw_from_ideal(work.obs_px[work.obs_kf == k])
        inside = self.camera.in_image(seen, 0.0)
        cols = np.round(seen[inside]).astype(int)
        mask[cols[:, 1], cols[:, 0]] = 0
        radius = int(cfg.init_corner_spacing_px)
        disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1,) * 2)
        mask = np.asarray(cv2.erode(mask, disk), dtype=np.uint8)
        raw_k = detect_corners(
            kf.image,
            cfg.new_points_per_keyframe,
            cfg.corner_quality,
            cfg.init_corner_spacing_px,
            mask,
        )
        if raw_k.shape[0] == 0:
            return
        snap = work.snapshot()
        order = [int(j) for j in reference_order(snap, kf.pose_cw) if j != k]
        nb = self._partner(snap, k, order)
        if nb is None:
            return
        raw_nb, ok = self._match(snap, k, nb, raw_k)
        if int(ok.sum()) == 0:
            return
        ideal_k = cam.ideal_from_raw(raw_k[ok])
        ideal_nb = cam.ideal_from_raw(raw_nb[ok])
        tri = triangulate(cam, kf.pose_cw, snap.keyframes[nb].pose_cw, ideal_k, ideal_nb)
        good = tri.good(cfg.inlier_px, cfg.init_min_parallax_deg / 2.0)
        if not good.any():
            return
        new = work.add_points(tri.points[good])
        work.add_obs(k, new, ideal_k[good])
        work.add_obs(nb, new, ideal_nb[good])
        snap = work.snapshot()
        for j in [j for j in order if j != nb][:_EXTRA_VIEWS]:
            other = work.keyframes[j]
            meas = self.measurer.measure(snap, other.image, other.pose_cw, new, exclude_kf=j)
            self._accept(work, j, other.pose_cw, meas.index, meas.raw_px, meas.ok)

    def _partner(self, snap: MapSnapshot, k: int, order: list[int]) -> int | None:
        """The most similar keyframe with enough baseline to triangulate against."""
        if not order:
            return None
        c = snap.keyframes[k].centre
        depth = max(abs(float(snap.plane_n @ c) - snap.plane_d), 1e-9)
        base = np.array([np.linalg.norm(snap.keyframes[j].centre - c) / depth for j in order])
        wide = np.flatnonzero(base >= self.cfg.keyframe_min_baseline / 2.0)
        return order[int(wide[0])] if wide.size else order[int(np.argmax(base))]

    def _match(
        self, snap: MapSnapshot, k: int, nb: int, raw_k: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Where corners of keyframe ``k`` appear in keyframe ``nb`` (plane warp, LK both ways)."""
        cam = self.camera
        src_kf, dst_kf = snap.keyframes[k], snap.keyframes[nb]
        h = plane_homography(cam, src_kf.pose_cw, dst_kf.pose_cw, snap.plane_n, snap.plane_d)
        warped = cv2.warpPerspective(
            src_kf.image, h, (cam.width, cam.height), flags=cv2.INTER_LINEAR
        )
        src = apply_homography(h, raw_k).astype(np.float32).reshape(-1, 1, 2)
        win = (self.cfg.lk_window_px, self.cfg.lk_window_px)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01)
        fwd, st1, err = cv2.calcOpticalFlowPyrLK(
            warped,
            dst_kf.image,
            src,
            src.copy(),
            winSize=win,
            maxLevel=2,
            criteria=crit,
            flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
        )
        back, st2, _ = cv2.calcOpticalFlowPyrLK(
            dst_kf.image,
            warped,
            fwd,
            fwd.copy(),
            winSize=win,
            maxLevel=2,
            criteria=crit,
            flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
        )
        fb = np.linalg.norm((back - src).reshape(-1, 2), axis=1)
        fwd = fwd.reshape(-1, 2).astype(np.float64)
        ok = (st1.reshape(-1) == 1) & (st2.reshape(-1) == 1) & (fb < self.cfg.init_fb_max_px)
        ok &= (err.reshape(-1) < self.cfg.lk_max_error) & cam.in_image(fwd, 1.0)
        return fwd, ok

    def _drop_farthest(self, work: _Work, k: int) -> int:
        """Remove the keyframe least like the newest (never the newest); return its new index."""
        newest = work.keyframes[k]
        scores = []
        for j, kf in enumerate(work.keyframes):
            move = float(np.linalg.norm(kf.centre - newest.centre))
            scores.append(
                -1.0
                if j == k
                else move + rotation_angle(kf.pose_cw[:3, :3] @ newest.pose_cw[:3, :3].T)
            )
        drop = int(np.argmax(scores))
        work.drop_keyframe(drop)
        return k - 1 if drop < k else k

    def bundle(
        self,
        snap: MapSnapshot,
        newest: int | None,
        iterations: int,
        should_abort: Callable[[], bool] | None = None,
    ) -> tuple[MapSnapshot, bool]:
        """Local (around ``newest``) or global (``newest`` None) bundle adjustment, then culling.

        The oldest keyframe is always held fixed so the map frame does not move. Returns the
        new snapshot and whether ``should_abort`` cut the adjustment short.
        """
        n_kf = len(snap.keyframes)
        if newest is None:
            free = np.ones(n_kf, dtype=bool)
        else:
            free = np.zeros(n_kf, dtype=bool)
            near = [int(j) for j in reference_order(snap, snap.keyframes[newest].pose_cw)]
            free[near[: _LOCAL_NEIGHBOURS + 1]] = True
            free[newest] = True
        free[0] = False
        pts_sel = np.zeros(snap.n_points, dtype=bool)
        pts_sel[snap.obs_pt[free[snap.obs_kf]]] = True
        obs_sel = pts_sel[snap.obs_pt]
        if not obs_sel.any():
            return snap, False
        used_kf = np.unique(snap.obs_kf[obs_sel])
        kf_slot = np.full(n_kf, -1)
        kf_slot[used_kf] = np.arange(used_kf.size)
        pt_index = np.flatnonzero(pts_sel)
        pt_slot = np.full(snap.n_points, -1)
        pt_slot[pt_index] = np.arange(pt_index.size)
        poses = snap.keyframe_poses()
        problem = BundleProblem(
            poses_cw=poses[used_kf],
            points=snap.points[pt_index],
            obs_cam=kf_slot[snap.obs_kf[obs_sel]],
            obs_pt=pt_slot[snap.obs_pt[obs_sel]],
            obs_px=snap.obs_px[obs_sel],
            fixed=~free[used_kf],
        )
        result = bundle_adjust(
            problem, self.intrinsics, iterations, self.cfg.ba_huber_px, should_abort
        )
        work = _Work(snap)
        work.points[pt_index] = result.points
        for slot, j in enumerate(used_kf):
            if free[j]:
                work.keyframes[j] = replace(work.keyframes[j], pose_cw=result.poses_cw[slot])
        obs_keep = np.ones(snap.obs_kf.size, dtype=bool)
        obs_keep[np.flatnonzero(obs_sel)] = result.residual_px < self.cfg.inlier_px
        work.keep_obs(obs_keep)
        work.prune()
        return work.snapshot(), result.aborted
