"""Camera renderer: per-pixel rays of the true lens, intersected with the layered panel scene."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from wheelarm_sim.glare import add_glare
from wheelarm_sim.scene import Scene
from wheelarm_sim.textures import Texture

if TYPE_CHECKING:
    from wheelarm_sim.finger_view import FingerOverlay

NOISE_BANK = 4  # precomputed noise images; each frame takes a random window of one
NOISE_PAD = 32
_EPS = 1e-9


@dataclass(frozen=True)
class Lens:
    """True intrinsics and OpenCV distortion (k1, k2, p1, p2, k3) of the simulated camera."""

    K: np.ndarray
    dist: np.ndarray
    width: int
    height: int


def undistort(lens: Lens, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalised undistorted (x, y) of pixel coordinates, by fixed-point iteration."""
    fx, fy, cx, cy = lens.K[0, 0], lens.K[1, 1], lens.K[0, 2], lens.K[1, 2]
    k1, k2, p1, p2, k3 = (float(c) for c in lens.dist)
    xd = (u - cx) / fx
    yd = (v - cy) / fy
    x, y = xd.copy(), yd.copy()
    for _ in range(100):
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        x_new = (xd - dx) / radial
        y_new = (yd - dy) / radial
        change = max(float(np.max(np.abs(x_new - x))), float(np.max(np.abs(y_new - y))))
        x, y = x_new, y_new
        if change < 1e-12:
            break
    resid = np.max(np.abs(distort(lens, x, y) - np.stack([u, v])))
    if resid > 1e-4:
        raise ValueError(f"lens distortion too strong to invert (residual {resid:.2g} px)")
    return x, y


def undistorted_rays(lens: Lens) -> tuple[np.ndarray, np.ndarray]:
    """Normalised (x, y) of the ray through every pixel centre."""
    u, v = np.meshgrid(np.arange(lens.width, dtype=float), np.arange(lens.height, dtype=float))
    x, y = undistort(lens, u, v)
    return x.astype(np.float32), y.astype(np.float32)


def max_ray_r2(lens: Lens) -> float:
    """Largest squared normalised radius inside the image (it lies on the border)."""
    w, h = lens.width - 1.0, lens.height - 1.0
    u = np.concatenate([np.linspace(0, w, 64), np.linspace(0, w, 64), np.zeros(48), np.full(48, w)])
    v = np.concatenate([np.zeros(64), np.full(64, h), np.linspace(0, h, 48), np.linspace(0, h, 48)])
    x, y = undistort(lens, u, v)
    return float(np.max(x * x + y * y))


def project(
    lens: Lens, max_r2: float, points_base: np.ndarray, camera_pose: np.ndarray
) -> list[tuple[float, float] | None]:
    """True pixel of each base-frame point, None when behind, outside the lens or image."""
    cam_from_base = np.linalg.inv(camera_pose)
    pts = points_base @ cam_from_base[:3, :3].T + cam_from_base[:3, 3]
    out: list[tuple[float, float] | None] = []
    for p in pts:
        if p[2] <= 1e-6:
            out.append(None)
            continue
        x, y = p[0] / p[2], p[1] / p[2]
        # Beyond the lens's field the distortion polynomial folds back; never project there.
        if x * x + y * y > max_r2 * 1.05:
            out.append(None)
            continue
        u, v = distort(lens, np.array(x), np.array(y))
        if -0.5 <= u < lens.width - 0.5 and -0.5 <= v < lens.height - 0.5:
            out.append((float(u), float(v)))
        else:
            out.append(None)
    return out


def distort(lens: Lens, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Pixel coordinates (2, ...) of normalised undistorted coordinates."""
    k1, k2, p1, p2, k3 = (float(v) for v in lens.dist)
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([lens.K[0, 0] * xd + lens.K[0, 2], lens.K[1, 1] * yd + lens.K[1, 2]])


class Renderer:
    """Renders BGR frames of ``scene`` from a camera pose (camera → base, OpenCV axes)."""

    def __init__(
        self,
        lens: Lens,
        scene: Scene,
        wall: Texture,
        panel: Texture,
        cap_mask: np.ndarray,
        noise_std: float,
        noise_rng: np.random.Generator,
    ) -> None:
        self.lens = lens
        self.scene = scene
        self.wall = wall
        self.panel = panel
        self.cap_mask = cap_mask
        # The finger in view (sim.render_finger); set by the world, None: not drawn.
        self.finger: FingerOverlay | None = None
        self.rx, self.ry = undistorted_rays(lens)
        self.max_r2 = float(np.max(self.rx**2 + self.ry**2))
        shape = (lens.height + NOISE_PAD, lens.width + NOISE_PAD, 3)
        self._noise_pos: list[np.ndarray] = []
        self._noise_neg: list[np.ndarray] = []
        self.noise_std = noise_std
        if noise_std > 0:
            for _ in range(NOISE_BANK):
                n = np.round(noise_std * noise_rng.standard_normal(shape, np.float32))
                n = np.clip(n, -255, 255)
                self._noise_pos.append(np.maximum(n, 0).astype(np.uint8))
                self._noise_neg.append(np.maximum(-n, 0).astype(np.uint8))

    # -- geometry -------------------------------------------------------------------------

    def project(
        self, points_base: np.ndarray, camera_pose: np.ndarray
    ) -> list[tuple[float, float] | None]:
        return project(self.lens, self.max_r2, points_base, camera_pose)

    # -- rendering ------------------------------------------------------------------------

    def render(self, camera_pose: np.ndarray, noise_key: np.random.Generator | None) -> np.ndarray:
        """One frame; ``noise_key`` picks the noise window (None: noiseless)."""
        h, w = self.lens.height, self.lens.width
        T = self.scene.base_to_wall @ camera_pose
        R, c = T[:3, :3].astype(np.float32), T[:3, 3]
        cu, cv_, cn = float(c[0]), float(c[1]), float(c[2])
        if cn <= 0:
            return np.zeros((h, w, 3), np.uint8)
        r_n = R[2, 0] * self.rx + R[2, 1] * self.ry + R[2, 2]
        behind = r_n > -1e-6
        any_behind = bool(behind.any())
        if any_behind:
            r_n = np.where(behind, np.float32(-1e-6), r_n)
        inv_n = 1.0 / r_n
        A = (R[0, 0] * self.rx + R[0, 1] * self.ry + R[0, 2]) * inv_n
        B = (R[1, 0] * self.rx + R[1, 1] * self.ry + R[1, 2]) * inv_n

        centre_cos = max(abs(float(R[2, 2])), 0.05)
        dh_plate = self.scene.plate_thickness_m - cn
        box, covered = self._panel_cover(A, B, cu, cv_, dh_plate)
        if covered:
            # The plate fills the view (pressing distance): no wall, no edge blending.
            image = self._panel_layer(A, B, cu, cv_, cn, centre_cos)[0]
        else:
            image = self._remap_layer(
                self.wall, A, B, cu, cv_, 0.0 - cn, centre_cos, cv2.BORDER_REFLECT_101
            )
            if box is not None:
                self._composite_panel(image, box, A, B, cu, cv_, cn, centre_cos)
        if any_behind:
            image[behind] = 0
        if self.finger is not None:
            self.finger.composite(image)
        if noise_key is not None and self._noise_pos:
            k = int(noise_key.integers(NOISE_BANK))
            oy, ox = (int(v) for v in noise_key.integers(0, NOISE_PAD, 2))
            cv2.add(image, self._noise_pos[k][oy : oy + h, ox : ox + w], dst=image)
            cv2.subtract(image, self._noise_neg[k][oy : oy + h, ox : ox + w], dst=image)
        return image

    def _level(self, tex: Texture, depth_m: float, cos_incidence: float) -> int:
        # Metres of surface under one pixel at the image centre; oblique views stretch it.
        footprint = depth_m / self.lens.K[0, 0] / np.sqrt(cos_incidence)
        level = int(np.floor(np.log2(max(footprint / tex.res_m, _EPS))))
        return int(np.clip(level, 0, len(tex.levels) - 1))

    def _maps(
        self,
        tex: Texture,
        level: int,
        A: np.ndarray,
        B: np.ndarray,
        cu: float,
        cv_: float,
        dh: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        # u = cu + dh·A (dh = layer height − camera height); level-L texel = (x0 + ½)/2^L − ½.
        s = 1.0 / (tex.res_m * 2**level)
        off = 0.5 / 2**level - 0.5
        mx = A * np.float32(dh * s) + np.float32((cu - tex.origin_uv_m[0]) * s + off)
        my = B * np.float32(-dh * s) + np.float32((tex.origin_uv_m[1] - cv_) * s + off)
        return mx, my

    def _remap_layer(
        self,
        tex: Texture,
        A: np.ndarray,
        B: np.ndarray,
        cu: float,
        cv_: float,
        dh: float,
        cos_incidence: float,
        border: int,
    ) -> np.ndarray:
        level = self._level(tex, -dh / cos_incidence, cos_incidence)
        mx, my = self._maps(tex, level, A, B, cu, cv_, dh)
        return cv2.remap(tex.levels[level], mx, my, cv2.INTER_LINEAR, borderMode=border)

    def _panel_cover(
        self, A: np.ndarray, B: np.ndarray, cu: float, cv_: float, dh: float
    ) -> tuple[tuple[slice, slice] | None, bool]:
        """Image box holding the plate (or None), and whether the plate covers the whole view.

        Tested on a coarse grid that includes the last row and column; the plate is convex and
        the view nearly projective, so the border pixels decide full coverage.
        """
        h, w = A.shape
        if not self.scene.has_plate:
            return None, False
        step = 8
        rows_i = np.r_[0:h:step, h - 1]
        cols_i = np.r_[0:w:step, w - 1]
        a, b = A[np.ix_(rows_i, cols_i)], B[np.ix_(rows_i, cols_i)]
        u = np.abs(cu + dh * a)
        v = np.abs(cv_ + dh * b)
        hw, hh = 0.5 * self.scene.plate_size_m[0], 0.5 * self.scene.plate_size_m[1]
        margin = 0.002
        if bool(np.all(u < hw - margin) and np.all(v < hh - margin)):
            return (slice(0, h), slice(0, w)), True
        inside = (u < hw + 0.01) & (v < hh + 0.01)
        if not inside.any():
            return None, False
        rows = np.flatnonzero(inside.any(axis=1))
        cols = np.flatnonzero(inside.any(axis=0))
        y0 = int(rows_i[max(rows[0] - 1, 0)])
        y1 = int(rows_i[min(rows[-1] + 1, len(rows_i) - 1)]) + 1
        x0 = int(cols_i[max(cols[0] - 1, 0)])
        x1 = int(cols_i[min(cols[-1] + 1, len(cols_i) - 1)]) + 1
        return (slice(y0, y1), slice(x0, x1)), False

    def _panel_layer(
        self, a: np.ndarray, b: np.ndarray, cu: float, cv_: float, cn: float, centre_cos: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """Panel pixels for rays (a, b): caps at their own height, the rest at the plate's.

        Also returns the plate-layer texel maps and the pyramid level (for edge coverage).
        """
        scene = self.scene
        dh_plate = scene.plate_thickness_m - cn
        dh_cap = scene.plate_thickness_m + scene.cap_height_m - cn
        level = self._level(self.panel, -dh_plate / centre_cos, centre_cos)
        mx, my = self._maps(self.panel, level, a, b, cu, cv_, dh_plate)
        plate_mx, plate_my = mx.copy(), my.copy()
        cap_x0, cap_y0 = self._maps(self.panel, 0, a, b, cu, cv_, dh_cap)
        on_cap = (
            cv2.remap(
                self.cap_mask,
                cap_x0,
                cap_y0,
                cv2.INTER_NEAREST,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=0,
            )
            > 0
        )
        if on_cap.any():
            cap_mx, cap_my = self._maps(self.panel, level, a, b, cu, cv_, dh_cap)
            np.copyto(mx, cap_mx, where=on_cap)
            np.copyto(my, cap_my, where=on_cap)
        image = cv2.remap(
            self.panel.levels[level], mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
        if scene.glare is not None:
            add_glare(image, scene.glare, a, b, (cu, cv_, cn), scene.plate_thickness_m)
        return image, plate_mx, plate_my, level

    def _composite_panel(
        self,
        image: np.ndarray,
        box: tuple[slice, slice],
        A: np.ndarray,
        B: np.ndarray,
        cu: float,
        cv_: float,
        cn: float,
        centre_cos: float,
    ) -> None:
        sy, sx = box
        a, b = A[sy, sx], B[sy, sx]
        panel, plate_mx, plate_my, level = self._panel_layer(a, b, cu, cv_, cn, centre_cos)
        # Box-filter coverage of the plate edges: a ramp one pixel footprint wide, measured in
        # level-L texels (plate_mx/my are the plate-layer texel coordinates).
        scene = self.scene
        s = 1.0 / (self.panel.res_m * 2**level)
        off = 0.5 / 2**level - 0.5
        cx = (0.0 - self.panel.origin_uv_m[0]) * s + off
        cy = (self.panel.origin_uv_m[1] - 0.0) * s + off
        half_w = 0.5 * scene.plate_size_m[0] * s
        half_h = 0.5 * scene.plate_size_m[1] * s
        fp_u, fp_v = self._footprint(plate_mx, plate_my)
        alpha = np.clip(
            (half_w + 0.5 * fp_u - np.abs(plate_mx - np.float32(cx))) / np.float32(fp_u), 0, 1
        )
        alpha *= np.clip(
            (half_h + 0.5 * fp_v - np.abs(plate_my - np.float32(cy))) / np.float32(fp_v), 0, 1
        )
        # Only the thin band along the outline needs real blending.
        region = image[sy, sx]
        cv2.copyTo(panel, (alpha >= 1.0).view(np.uint8), region)
        edge = cv2.findNonZero(cv2.inRange(alpha, 1e-7, 1.0 - 1e-7))
        if edge is not None:
            xs, ys = edge.reshape(-1, 2).T
            weight = alpha[ys, xs][:, None]
            mixed = panel[ys, xs] * weight + region[ys, xs] * (1.0 - weight) + 0.5
            region[ys, xs] = mixed.astype(np.uint8)

    @staticmethod
    def _footprint(mx: np.ndarray, my: np.ndarray) -> tuple[float, float]:
        """Texels spanned by one pixel along the texture's x and y, at the box centre."""
        h, w = mx.shape
        i, j = h // 2, w // 2
        i1, j1 = min(i + 1, h - 1), min(j + 1, w - 1)
        fp_u = abs(float(mx[i, j1] - mx[i, j])) + abs(float(mx[i1, j] - mx[i, j]))
        fp_v = abs(float(my[i, j1] - my[i, j])) + abs(float(my[i1, j] - my[i, j]))
        return max(fp_u, 1e-6), max(fp_v, 1e-6)


def motion_blur(
    image: np.ndarray,
    renderer: Renderer,
    previous_pose: np.ndarray,
    pose: np.ndarray,
    fraction: float,
) -> np.ndarray:
    """Smear the frame along the image motion of its centre during the exposure.

    The motion is the centre's shift since the previous frame times ``fraction`` (exposure /
    frame period); the kernel is centred so the frame stays registered to ``pose``.
    """
    scene = renderer.scene
    lens = renderer.lens
    axis = pose[:3, 2]
    origin = pose[:3, 3]
    n = scene.normal_base
    denom = float(np.dot(axis, n))
    if denom >= -1e-6:
        return image
    t = float(np.dot(scene.origin_base - origin, n)) / denom
    point = origin + t * axis
    before = renderer.project(point[None, :], previous_pose)[0]
    if before is None:
        return image
    centre = (lens.K[0, 2], lens.K[1, 2])
    dx, dy = (centre[0] - before[0]) * fraction, (centre[1] - before[1]) * fraction
    length = float(np.hypot(dx, dy))
    if length < 0.5:
        return image
    size = 2 * int(np.ceil(length / 2)) + 1
    kernel = np.zeros((size, size), np.float32)
    mid = size // 2
    cv2.line(
        kernel,
        (round((mid - dx / 2) * 16), round((mid - dy / 2) * 16)),
        (round((mid + dx / 2) * 16), round((mid + dy / 2) * 16)),
        1.0,
        1,
        cv2.LINE_AA,
        4,
    )
    kernel /= max(float(kernel.sum()), 1e-9)
    return cv2.filter2D(image, -1, kernel, borderType=cv2.BORDER_REPLICATE)
