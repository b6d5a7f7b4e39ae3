"""The door scene: a wooden door leaf with panels, a frame and a handle, laid out by seed."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from wheelarm_sim.scene import Scene, wall_pose
from wheelarm_sim.textures import Texture, fractal_noise

LEAF_HEIGHT_M = 2.0
FRAME_GAP_M = 0.003  # the dark gap between the leaf and its frame
# Wood tones (BGR) of the leaf: oak, walnut, beech, cherry.
WOODS = ((70, 130, 185), (40, 68, 105), (105, 158, 205), (55, 90, 150))
FRAME_PAINTS = ((228, 230, 232), (200, 206, 210), (60, 62, 66))
HANDLE_METALS = ((190, 192, 196), (60, 150, 190), (45, 45, 48))  # steel, brass, black


@dataclass(frozen=True)
class Door:
    """Door geometry in wall coordinates (u right, v up, m); the leaf lies in the wall plane.

    ``leaf_m`` is (left, bottom, right, top); the frame is a band ``frame_width_m`` wide around
    the leaf's sides and top; the handle's rose is at ``handle_uv_m``, its lever points to the
    leaf's middle.
    """

    leaf_m: tuple[float, float, float, float]
    frame_width_m: float
    handle_uv_m: tuple[float, float]
    panels_m: tuple[tuple[float, float, float, float], ...]

    def surface_at(self, u: float, v: float) -> str:
        left, bottom, right, top = self.leaf_m
        if left <= u <= right and bottom <= v <= top:
            return "door"
        band = self.frame_width_m + FRAME_GAP_M
        if left - band <= u <= right + band and bottom <= v <= top + band:
            return "frame"
        return "wall"

    def leaf_corners_wall(self) -> np.ndarray:
        """(4, 3) leaf corners: top-left, top-right, bottom-right, bottom-left."""
        left, bottom, right, top = self.leaf_m
        return np.array(
            [[left, top, 0.0], [right, top, 0.0], [right, bottom, 0.0], [left, bottom, 0.0]]
        )


def _panels(
    leaf_m: tuple[float, float, float, float], handle_v_m: float, rng: np.random.Generator
) -> tuple[tuple[float, float, float, float], ...]:
    """Two columns of raised panels above and below the lock rail at the handle's height."""
    left, bottom, right, top = leaf_m
    stile = float(rng.uniform(0.10, 0.13))
    muntin = float(rng.uniform(0.08, 0.11))
    rail = float(rng.uniform(0.10, 0.13))
    mid = 0.5 * (left + right)
    columns = ((left + stile, mid - muntin / 2), (mid + muntin / 2, right - stile))
    rows = ((handle_v_m + 0.5 * rail, top - rail), (bottom + 1.8 * rail, handle_v_m - 0.5 * rail))
    return tuple((c0, r0, c1, r1) for c0, c1 in columns for r0, r1 in rows)


def door_scene(rng: np.random.Generator, camera_home: np.ndarray) -> Scene:
    """A door whose leaf the camera at home looks at from 36–46 cm, handle and frame in view.

    The wall frame's origin (what the camera looks at) is on the leaf, between its middle and
    the latch edge, a little above the handle.
    """
    width = float(rng.uniform(0.80, 0.92))
    latch_side = 1.0 if rng.random() < 0.5 else -1.0
    edge = float(rng.uniform(0.18, 0.24))  # origin to the latch edge
    top = float(rng.uniform(0.55, 0.75))
    left, right = (edge - width, edge) if latch_side > 0 else (-edge, width - edge)
    leaf = (left, top - LEAF_HEIGHT_M, right, top)
    handle = (
        latch_side * (edge - float(rng.uniform(0.06, 0.07))),
        float(rng.uniform(-0.14, -0.09)),
    )
    door = Door(leaf, float(rng.uniform(0.05, 0.08)), handle, _panels(leaf, handle[1], rng))
    distance = float(rng.uniform(0.36, 0.46))
    yaw = float(np.deg2rad(rng.uniform(-8.0, 8.0)))
    pitch = float(np.deg2rad(rng.uniform(-4.0, 4.0)))
    pose = wall_pose(camera_home, distance, yaw, pitch, (0.0, 0.0))
    return Scene(pose, (0.0, 0.0), [], "door", 0.0, 0.0, finish="door", door=door)


def draw_door(rng: np.random.Generator, img: np.ndarray, tex: Texture, door: Door) -> None:
    """Paint frame, leaf (wood grain, raised panels), handle and escutcheon onto the wall."""
    h, w = img.shape[:2]
    left, bottom, right, top = door.leaf_m
    band = door.frame_width_m + FRAME_GAP_M
    paint = np.array(FRAME_PAINTS[int(rng.integers(len(FRAME_PAINTS)))], np.float32)
    fx0, fy0 = _texel(tex, left - band, top + band)
    fx1, fy1 = _texel(tex, right + band, bottom)
    frame = _clip(fx0, fy0, fx1, fy1, w, h)
    if frame is not None:
        sy, sx = frame
        shade = fractal_noise(rng, (sy.stop - sy.start, sx.stop - sx.start), [(4, 1.5), (60, 3.0)])
        img[sy, sx] = np.clip(paint[None, None, :] + shade[:, :, None], 0, 255).astype(np.uint8)
        _bevel(img, tex, (left - band, bottom, right + band, top + band), 0.003, 45)
        _bevel(
            img,
            tex,
            (left - FRAME_GAP_M, bottom, right + FRAME_GAP_M, top + FRAME_GAP_M),
            0.002,
            -45,
        )
    gap = _clip(
        *_texel(tex, left - FRAME_GAP_M, top + FRAME_GAP_M),
        *_texel(tex, right + FRAME_GAP_M, bottom),
        w,
        h,
    )
    if gap is not None:
        img[gap] = (30, 30, 32)
    region = _clip(*_texel(tex, left, top), *_texel(tex, right, bottom), w, h)
    if region is not None:
        img[region] = _wood(rng, region, tex)
    for panel in door.panels_m:
        _raised_panel(img, tex, panel)
    _bevel(img, tex, door.leaf_m, 0.002, 30)
    _handle(rng, img, tex, door)


def _texel(tex: Texture, u: float, v: float) -> tuple[float, float]:
    x, y = tex.texel(u, v)
    return float(x), float(y)


def _clip(x0: float, y0: float, x1: float, y1: float, w: int, h: int) -> tuple[slice, slice] | None:
    c0, c1 = max(0, round(x0)), min(w, round(x1))
    r0, r1 = max(0, round(y0)), min(h, round(y1))
    if c1 <= c0 or r1 <= r0:
        return None
    return slice(r0, r1), slice(c0, c1)


def _wood(rng: np.random.Generator, region: tuple[slice, slice], tex: Texture) -> np.ndarray:
    """Wood grain for the leaf: long streaks along v, wavy growth rings, pores."""
    sy, sx = region
    h, w = sy.stop - sy.start, sx.stop - sx.start
    base = np.array(WOODS[int(rng.integers(len(WOODS)))], np.float32)
    coarse = rng.standard_normal((max(2, h // 200), max(2, w // 2)), np.float32)
    streaks = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
    warp = fractal_noise(rng, (h, w), [(400, 18.0), (80, 3.0)])
    xs = np.arange(w, dtype=np.float32)[None, :] + warp
    period_px = float(rng.uniform(0.006, 0.012)) / tex.res_m
    rings = np.sin(2 * np.pi * xs / period_px) ** 8
    pores = cv2.GaussianBlur(rng.standard_normal((h, w), np.float32), (0, 0), 0.6, sigmaY=3.0)
    lum = 1.0 + 0.09 * streaks - 0.22 * rings + 0.08 * pores
    lum += fractal_noise(rng, (h, w), [(300, 0.04)])
    # Knots and flecks: the grain alone repeats too evenly for a feature tracker.
    for _ in range(int(rng.integers(6, 14))):
        centre = (int(rng.integers(w)), int(rng.integers(h)))
        axes = (int(rng.uniform(0.004, 0.01) / tex.res_m), int(rng.uniform(0.01, 0.03) / tex.res_m))
        for k in range(3):
            scale = 1.0 - 0.3 * k
            size = (max(1, int(axes[0] * scale)), max(1, int(axes[1] * scale)))
            cv2.ellipse(lum, centre, size, 0, 0, 360, 0.7 + 0.1 * k, 2, cv2.LINE_AA)
    flecks = rng.random((h, w), dtype=np.float32) < 0.002
    lum[flecks] *= 0.75
    return np.clip(base[None, None, :] * lum[:, :, None], 0, 255).astype(np.uint8)


def _bevel(
    img: np.ndarray,
    tex: Texture,
    rect_m: tuple[float, float, float, float],
    width_m: float,
    light: int,
) -> None:
    """Lighten the top and left edges of a rectangle by ``light`` and darken the others (a
    negative ``light`` for a recess): the light comes from above left."""
    left, bottom, right, top = rect_m
    h, w = img.shape[:2]
    edges = (
        ((left, top, right, top - width_m), light),
        ((left, top, left + width_m, bottom), light),
        ((left, bottom + width_m, right, bottom), -light),
        ((right - width_m, top, right, bottom), -light),
    )
    for (u0, v0, u1, v1), delta in edges:
        box = _clip(*_texel(tex, u0, v0), *_texel(tex, u1, v1), w, h)
        if box is not None:
            part = img[box].astype(np.int16) + delta
            img[box] = np.clip(part, 0, 255).astype(np.uint8)


def _raised_panel(
    img: np.ndarray, tex: Texture, panel_m: tuple[float, float, float, float]
) -> None:
    """A moulded panel: a recessed groove round a raised, slightly darker field."""
    left, bottom, right, top = panel_m
    _bevel(img, tex, panel_m, 0.004, -40)
    inner = (left + 0.018, bottom + 0.018, right - 0.018, top - 0.018)
    _bevel(img, tex, (left + 0.006, bottom + 0.006, right - 0.006, top - 0.006), 0.012, 18)
    h, w = img.shape[:2]
    box = _clip(*_texel(tex, inner[0], inner[3]), *_texel(tex, inner[2], inner[1]), w, h)
    if box is not None:
        img[box] = (img[box].astype(np.float32) * 0.93).astype(np.uint8)


def _handle(rng: np.random.Generator, img: np.ndarray, tex: Texture, door: Door) -> None:
    """Rose, lever (with its shadow) and a keyhole escutcheon below."""
    metal = HANDLE_METALS[int(rng.integers(len(HANDLE_METALS)))]
    dark = tuple(int(c * 0.45) for c in metal)
    bright = tuple(min(255, int(c * 1.3) + 30) for c in metal)
    u, v = door.handle_uv_m
    middle = 0.5 * (door.leaf_m[0] + door.leaf_m[2])
    lever_m = 0.12 if middle < u else -0.12
    cx, cy = _texel(tex, u, v)
    r = 0.026 / tex.res_m
    lever_end = _texel(tex, u - lever_m, v)
    thick = round(0.018 / tex.res_m)
    shadow = round(0.008 / tex.res_m)
    cv2.line(
        img,
        (round(cx), round(cy) + shadow),
        (round(lever_end[0]), round(lever_end[1]) + shadow),
        (25, 25, 25),
        thick,
        cv2.LINE_AA,
    )
    cv2.circle(img, (round(cx), round(cy)), round(r * 1.08), dark, -1, cv2.LINE_AA)
    cv2.circle(img, (round(cx), round(cy)), round(r), metal, -1, cv2.LINE_AA)
    cv2.line(
        img,
        (round(cx), round(cy)),
        (round(lever_end[0]), round(lever_end[1])),
        metal,
        thick,
        cv2.LINE_AA,
    )
    cv2.line(
        img,
        (round(cx), round(cy - thick * 0.25)),
        (round(lever_end[0]), round(lever_end[1] - thick * 0.25)),
        bright,
        max(1, thick // 5),
        cv2.LINE_AA,
    )
    cv2.circle(
        img, (round(cx - r * 0.35), round(cy - r * 0.35)), round(r * 0.3), bright, -1, cv2.LINE_AA
    )
    kx, ky = _texel(tex, u, v - 0.075)
    cv2.circle(img, (round(kx), round(ky)), round(r * 0.7), dark, -1, cv2.LINE_AA)
    cv2.circle(img, (round(kx), round(ky)), round(r * 0.62), metal, -1, cv2.LINE_AA)
    hole = 0.004 / tex.res_m
    cv2.circle(img, (round(kx), round(ky - hole * 0.5)), round(hole), (15, 15, 15), -1, cv2.LINE_AA)
    slot = np.array(
        [
            [kx - hole * 0.5, ky],
            [kx + hole * 0.5, ky],
            [kx + hole * 0.8, ky + hole * 2.5],
            [kx - hole * 0.8, ky + hole * 2.5],
        ]
    )
    cv2.fillConvexPoly(img, np.round(slot).astype(np.int32), (15, 15, 15), cv2.LINE_AA)
