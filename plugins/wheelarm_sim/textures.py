"""Procedural textures for the wall and the panel, drawn with numpy and cv2 (no image files)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from wheelarm_sim.scene import Button, Scene

PANEL_RES_M = 0.0002  # panel texel size: sharp down to the press distance
WALL_RES_M = 0.0005  # wall texel size
WALL_EXTENT_M = (1.2, 1.0)  # wall texture width, height around the panel (reflected beyond)
PANEL_MARGIN_M = 0.004  # texture border around the plate so interpolation stays on metal
MAX_LEVELS = 6
_SHIFT = 4  # cv2 drawing sub-pixel bits
_ONE = 1 << _SHIFT

MAKERS = ("ASCENTA", "LIFTRONIC", "VERTEX", "ELEVO", "KONEX", "SCHINDEL", "OTTO", "HYDRAX")
SIGNS = (
    ("IN CASE OF FIRE", "DO NOT USE LIFT"),
    ("NO SMOKING", ""),
    ("MAX 8 PERSONS", "630 kg"),
    ("FLOOR", "DIRECTORY"),
    ("SERVICE", "TEL 0800 555"),
)


@dataclass
class Texture:
    """A texture pyramid over wall coordinates; texel (row 0, col 0) centre is at ``origin_uv``."""

    levels: list[np.ndarray]
    origin_uv_m: tuple[float, float]
    res_m: float

    def texel(self, u: np.ndarray | float, v: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Level-0 (col, row) of wall coordinates."""
        return (
            np.asarray((np.asarray(u) - self.origin_uv_m[0]) / self.res_m),
            np.asarray((self.origin_uv_m[1] - np.asarray(v)) / self.res_m),
        )


def pyramid(image: np.ndarray) -> list[np.ndarray]:
    levels = [image]
    while len(levels) < MAX_LEVELS and min(levels[-1].shape[:2]) > 64:
        levels.append(cv2.pyrDown(levels[-1]))
    return levels


def fractal_noise(
    rng: np.random.Generator, shape: tuple[int, int], scales_amps: list[tuple[int, float]]
) -> np.ndarray:
    """Sum of smooth noise octaves: each ``(scale_texels, amplitude)`` is upsampled normal noise."""
    h, w = shape
    out = np.zeros(shape, np.float32)
    for scale, amp in scales_amps:
        small = rng.standard_normal((max(2, h // scale + 2), max(2, w // scale + 2)), np.float32)
        big = cv2.resize(
            small,
            (w + 2 * scale, h + 2 * scale),
            interpolation=cv2.INTER_CUBIC,
        )
        out += amp * big[scale : scale + h, scale : scale + w]
    return out


def _pt(x: float, y: float) -> tuple[int, int]:
    return round(x * _ONE), round(y * _ONE)


def _circle(
    img: np.ndarray, c: tuple[float, float], r: float, color: tuple[int, ...], thickness: int = -1
) -> None:
    cv2.circle(img, _pt(*c), round(r * _ONE), color, thickness, cv2.LINE_AA, _SHIFT)


def _text_centered(
    img: np.ndarray,
    text: str,
    c: tuple[float, float],
    height_px: float,
    color: tuple[int, ...],
    font: int = cv2.FONT_HERSHEY_SIMPLEX,
    weight: float = 0.12,
) -> None:
    base = cv2.getTextSize(text, font, 1.0, 1)[0]
    scale = height_px / max(base[1], 1)
    thick = max(1, round(height_px * weight))
    (tw, th), _ = cv2.getTextSize(text, font, scale, thick)
    org = (round(c[0] - tw / 2), round(c[1] + th / 2))
    cv2.putText(img, text, org, font, scale, color, thick, cv2.LINE_AA)


def wall_texture(rng: np.random.Generator, scene: Scene) -> Texture:
    w_px = round(WALL_EXTENT_M[0] / WALL_RES_M)
    h_px = round(WALL_EXTENT_M[1] / WALL_RES_M)
    origin = (-0.5 * WALL_EXTENT_M[0], 0.5 * WALL_EXTENT_M[1])
    tex = Texture([], origin, WALL_RES_M)
    if scene.style == "test_pattern":
        img = np.full((h_px, w_px, 3), 215, np.uint8)
        _chessboard(img, tex)
        tex.levels = pyramid(img)
        return tex
    palette = [(225, 232, 236), (200, 215, 225), (205, 205, 200), (200, 222, 210), (180, 200, 215)]
    base = palette[int(rng.integers(len(palette)))]
    # One luminance layer for plaster grain, tile shades and grout; colour comes last.
    lum = fractal_noise(rng, (h_px, w_px), [(2, 2.5), (8, 2.0), (40, 3.0), (200, 5.0)])
    lum += 2.0 * rng.standard_normal((h_px, w_px), dtype=np.float32)
    gain = _tiles(rng, lum, tex) if rng.random() < 0.4 else None
    img8 = np.empty((h_px, w_px, 3), np.uint8)
    channel = np.empty((h_px, w_px), np.float32)
    for c in range(3):
        np.add(lum, np.float32(base[c]), out=channel)
        if gain is not None:
            channel *= gain
        np.clip(channel, 0, 255, out=channel)
        img8[:, :, c] = channel
    if scene.door is not None:
        from wheelarm_sim.door import draw_door  # the door module builds on this one

        draw_door(rng, img8, tex, scene.door)
    else:
        _scuffs(rng, img8, tex, scene)
        _sign(rng, img8, tex, scene)
    tex.levels = pyramid(img8)
    return tex


def _chessboard(img: np.ndarray, tex: Texture) -> None:
    """8×6 squares of 12 mm left of the plate (7×5 inner corners), for geometry tests.

    Each texel holds the black fraction of its area (4×4 supersampled), so interpolated edges
    land where the squares really end.
    """
    square = 0.012
    u0, v0 = -0.20, 0.036
    x0, y0 = tex.texel(u0 - 0.01, v0 + 0.01)
    x1, y1 = tex.texel(u0 + 8 * square + 0.01, v0 - 6 * square - 0.01)
    cols = np.arange(int(x0), int(x1) + 1)
    rows = np.arange(int(y0), int(y1) + 1)
    sub = (np.arange(4) + 0.5) / 4 - 0.5
    u = tex.origin_uv_m[0] + (cols[None, :] + sub[:, None]) * tex.res_m  # (4, ncols)
    v = tex.origin_uv_m[1] - (rows[None, :] + sub[:, None]) * tex.res_m  # (4, nrows)
    cu = np.floor((u - u0) / square)
    cv_ = np.floor((v0 - v) / square)
    in_u = (cu >= 0) & (cu < 8)
    in_v = (cv_ >= 0) & (cv_ < 6)
    # black where (row + col) is even, inside the board
    black = (
        in_u[None, :, None, :]
        & in_v[:, None, :, None]
        & (((cu[None, :, None, :] + cv_[:, None, :, None]) % 2) == 0)
    )  # (4 sub-v, 4 sub-u, nrows, ncols)
    frac = black.mean(axis=(0, 1))
    patch = img[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1].astype(np.float32)
    patch = patch * (1.0 - frac[:, :, None]) + 20.0 * frac[:, :, None]
    img[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1] = np.round(patch).astype(np.uint8)


def chessboard_corners_wall() -> np.ndarray:
    """(35, 3) inner corners of the test-pattern chessboard in wall coordinates, row-major."""
    square = 0.012
    u0, v0 = -0.20, 0.036
    pts = [(u0 + c * square, v0 - r * square, 0.0) for r in range(1, 6) for c in range(1, 8)]
    return np.array(pts)


def _tiles(rng: np.random.Generator, lum: np.ndarray, tex: Texture) -> np.ndarray:
    """Add per-tile shades to ``lum``; return the brightness gain that darkens the grout."""
    size = float(rng.uniform(0.15, 0.30))
    grout_px = rng.uniform(0.002, 0.004) / tex.res_m
    h, w = lum.shape[:2]
    step = size / tex.res_m
    off_x, off_y = rng.uniform(0, step, 2)
    xs = np.arange(w, dtype=np.float32)
    ys = np.arange(h, dtype=np.float32)
    tile_x = np.floor((xs + off_x) / step).astype(int)
    tile_y = np.floor((ys + off_y) / step).astype(int)
    shades = rng.normal(0.0, 5.0, (tile_y.max() + 1, tile_x.max() + 1)).astype(np.float32)
    lum += shades[tile_y[:, None], tile_x[None, :]]
    gx = np.abs(((xs + off_x) % step) - step / 2) > step / 2 - grout_px
    gy = np.abs(((ys + off_y) % step) - step / 2) > step / 2 - grout_px
    gain = np.ones((h, w), np.float32)
    gain[gx[None, :] | gy[:, None]] = 0.72
    return gain


def _scuffs(rng: np.random.Generator, img: np.ndarray, tex: Texture, scene: Scene) -> None:
    hw, hh = 0.5 * scene.plate_size_m[0], 0.5 * scene.plate_size_m[1]
    for _ in range(int(rng.integers(12, 30))):
        u = float(rng.uniform(-0.45, 0.45))
        v = float(rng.uniform(-0.4, 0.4))
        if abs(u) < hw and abs(v) < hh:
            continue
        x, y = tex.texel(u, v)
        shade = int(rng.integers(60, 150))
        color = (shade, shade, shade)
        if rng.random() < 0.5:
            _circle(img, (float(x), float(y)), float(rng.uniform(1.0, 4.0)), color)
        else:
            ang = rng.uniform(0, np.pi)
            length = rng.uniform(10, 60)
            p0 = (float(x), float(y))
            p1 = (float(x + length * np.cos(ang)), float(y + length * np.sin(ang)))
            cv2.line(img, _pt(*p0), _pt(*p1), color, 1, cv2.LINE_AA, _SHIFT)


def _sign(rng: np.random.Generator, img: np.ndarray, tex: Texture, scene: Scene) -> None:
    lines = SIGNS[int(rng.integers(len(SIGNS)))]
    w, h = float(rng.uniform(0.07, 0.10)), float(rng.uniform(0.04, 0.055))
    hw, hh = 0.5 * scene.plate_size_m[0], 0.5 * scene.plate_size_m[1]
    gap = float(rng.uniform(0.03, 0.06))
    side = rng.integers(3)
    if side == 0:
        cu, cv_ = -hw - gap - w / 2, float(rng.uniform(-hh / 2, hh / 2))
    elif side == 1:
        cu, cv_ = hw + gap + w / 2, float(rng.uniform(-hh / 2, hh / 2))
    else:
        cu, cv_ = float(rng.uniform(-hw / 2, hw / 2)), hh + gap + h / 2
    x0, y0 = tex.texel(cu - w / 2, cv_ + h / 2)
    x1, y1 = tex.texel(cu + w / 2, cv_ - h / 2)
    paper = (235, 240, 242) if rng.random() < 0.6 else (40, 150, 40)
    ink = (25, 25, 25) if paper[0] > 200 else (245, 245, 245)
    cv2.rectangle(
        img, _pt(float(x0), float(y0)), _pt(float(x1), float(y1)), paper, -1, cv2.LINE_AA, _SHIFT
    )
    cv2.rectangle(
        img,
        _pt(float(x0) + 6, float(y0) + 6),
        _pt(float(x1) - 6, float(y1) - 6),
        ink,
        2,
        cv2.LINE_AA,
        _SHIFT,
    )
    cx = float(x0 + x1) / 2
    line_h = float(y1 - y0) * 0.16
    texts = [t for t in lines if t]
    for k, text in enumerate(texts):
        cy = float(y0) + float(y1 - y0) * (k + 1) / (len(texts) + 1)
        width_budget = float(x1 - x0) * 0.8
        size = min(line_h, width_budget / max(1, len(text)) * 1.3)
        _text_centered(img, text, (cx, cy), size, ink, weight=0.14)


def panel_texture(rng: np.random.Generator, scene: Scene) -> tuple[Texture, np.ndarray]:
    """The plate with its buttons, and a cap mask (button id + 1 per texel, 0 elsewhere)."""
    pw, ph = scene.plate_size_m
    w_px = round((pw + 2 * PANEL_MARGIN_M) / PANEL_RES_M) + 1
    h_px = round((ph + 2 * PANEL_MARGIN_M) / PANEL_RES_M) + 1
    origin = (-0.5 * pw - PANEL_MARGIN_M, 0.5 * ph + PANEL_MARGIN_M)
    tex = Texture([], origin, PANEL_RES_M)
    mask = np.zeros((h_px, w_px), np.uint8)
    if not scene.has_plate:
        tex.levels = [np.zeros((h_px, w_px, 3), np.uint8)]
        return tex, mask
    if scene.style == "test_pattern":
        img = np.full((h_px, w_px, 3), 40, np.uint8)
        for b in scene.buttons:
            x, y = tex.texel(*b.center_uv_m)
            r_px = b.radius_m / PANEL_RES_M
            _circle(img, (float(x), float(y)), r_px, (235, 235, 235))
            _circle(mask, (float(x), float(y)), r_px, (b.id + 1,))
        tex.levels = pyramid(img)
        return tex, mask
    cap_bgr: tuple[int, int, int] | None = None
    if scene.finish == "classic":
        img = brushed_metal(rng, (h_px, w_px), float(rng.uniform(150, 195)))
    else:
        from wheelarm_sim.dense_panel import finish_plate  # that module builds on this one

        img, cap_bgr = finish_plate(rng, (h_px, w_px), scene.finish)
    _plate_edges(img, tex, scene)
    _screws(rng, img, tex, scene)
    _plaque(rng, img, tex, scene)
    dark_caps = rng.random() < 0.4 if cap_bgr is None else scene.finish == "black"
    lit = rng.random() < 0.5
    for b in scene.buttons:
        _button(rng, img, mask, tex, b, dark_caps, lit, cap_bgr)
        _braille(img, tex, b)
    _smudges(rng, img, tex, scene)
    tex.levels = pyramid(img)
    return tex, mask


def brushed_metal(rng: np.random.Generator, shape: tuple[int, int], grey: float) -> np.ndarray:
    """Brushed metal: streaks along u over a slow mottle, a slight tint; BGR uint8."""
    h_px, w_px = shape
    tint = rng.normal(0.0, 4.0, 3)
    brushed = rng.normal(0.0, 1.0, (h_px, w_px)).astype(np.float32)
    streaks = cv2.GaussianBlur(brushed, (0, 0), sigmaX=30.0, sigmaY=0.7)
    fine = cv2.GaussianBlur(brushed, (0, 0), sigmaX=4.0, sigmaY=0.5)
    metal = grey + 9.0 * streaks / (streaks.std() + 1e-6) + 3.0 * fine / (fine.std() + 1e-6)
    metal += fractal_noise(rng, (h_px, w_px), [(150, 4.0), (600, 6.0)])
    return np.clip(metal[:, :, None] + tint[None, None, :], 0, 255).astype(np.uint8)


def _plate_edges(img: np.ndarray, tex: Texture, scene: Scene) -> None:
    hw, hh = 0.5 * scene.plate_size_m[0], 0.5 * scene.plate_size_m[1]
    x0, y0 = tex.texel(-hw, hh)
    x1, y1 = tex.texel(hw, -hh)
    bevel = 0.0012 / tex.res_m
    fx0, fy0, fx1, fy1 = float(x0), float(y0), float(x1), float(y1)
    light, dark = (235, 235, 235), (85, 85, 85)
    # Light from above-left: the top and left bevels catch it, the others are in shadow.
    cv2.line(
        img,
        _pt(fx0, fy0 + bevel / 2),
        _pt(fx1, fy0 + bevel / 2),
        light,
        round(bevel),
        cv2.LINE_AA,
        _SHIFT,
    )
    cv2.line(
        img,
        _pt(fx0 + bevel / 2, fy0),
        _pt(fx0 + bevel / 2, fy1),
        light,
        round(bevel),
        cv2.LINE_AA,
        _SHIFT,
    )
    cv2.line(
        img,
        _pt(fx0, fy1 - bevel / 2),
        _pt(fx1, fy1 - bevel / 2),
        dark,
        round(bevel),
        cv2.LINE_AA,
        _SHIFT,
    )
    cv2.line(
        img,
        _pt(fx1 - bevel / 2, fy0),
        _pt(fx1 - bevel / 2, fy1),
        dark,
        round(bevel),
        cv2.LINE_AA,
        _SHIFT,
    )


def _screws(rng: np.random.Generator, img: np.ndarray, tex: Texture, scene: Scene) -> None:
    hw, hh = 0.5 * scene.plate_size_m[0], 0.5 * scene.plate_size_m[1]
    inset = 0.009
    r = 0.0025 / tex.res_m
    for su, sv in ((-1, 1), (1, 1), (1, -1), (-1, -1)):
        x, y = tex.texel(su * (hw - inset), sv * (hh - inset))
        c = (float(x), float(y))
        _circle(img, c, r * 1.15, (70, 70, 70))
        _circle(img, c, r, (175, 178, 180))
        _circle(img, (c[0] - r * 0.3, c[1] - r * 0.3), r * 0.45, (215, 215, 215))
        ang = rng.uniform(0, np.pi)
        arms = 2 if rng.random() < 0.5 else 1
        for k in range(arms):
            a = ang + k * np.pi / 2
            dx, dy = 0.8 * r * np.cos(a), 0.8 * r * np.sin(a)
            cv2.line(
                img,
                _pt(c[0] - dx, c[1] - dy),
                _pt(c[0] + dx, c[1] + dy),
                (45, 45, 45),
                max(1, round(r * 0.22)),
                cv2.LINE_AA,
                _SHIFT,
            )


def _plaque(rng: np.random.Generator, img: np.ndarray, tex: Texture, scene: Scene) -> None:
    hw, hh = 0.5 * scene.plate_size_m[0], 0.5 * scene.plate_size_m[1]
    maker = MAKERS[int(rng.integers(len(MAKERS)))]
    model = (
        f"{rng.choice(list('ABCKMX'))}{rng.choice(list('ABCKMX'))}-{int(rng.integers(100, 9999))}"
    )
    x, y = tex.texel(0.0, hh - 0.016)
    width = (2 * hw - 0.03) / tex.res_m
    size = min(0.007 / tex.res_m, width / max(1, len(maker)) * 1.2)
    _text_centered(
        img,
        maker,
        (float(x), float(y)),
        size,
        (50, 50, 55),
        font=cv2.FONT_HERSHEY_DUPLEX,
        weight=0.13,
    )
    x2, y2 = tex.texel(0.0, hh - 0.026)
    _text_centered(
        img, model, (float(x2), float(y2)), 0.0028 / tex.res_m, (70, 70, 75), weight=0.12
    )


def _button(
    rng: np.random.Generator,
    img: np.ndarray,
    mask: np.ndarray,
    tex: Texture,
    b: Button,
    dark_caps: bool,
    lit: bool,
    cap_bgr: tuple[int, int, int] | None = None,
) -> None:
    x, y = tex.texel(*b.center_uv_m)
    c = (float(x), float(y))
    r = b.radius_m / tex.res_m
    ring = (b.radius_m + b.bezel_m) / tex.res_m
    _circle(img, c, ring + 2, (60, 60, 60))
    _circle(img, c, ring, (120, 122, 125))
    # Raised bezel: the upper-left half catches the light.
    cv2.ellipse(
        img,
        _pt(*c),
        (round((ring - 3) * _ONE), round((ring - 3) * _ONE)),
        0,
        180,
        270,
        (215, 215, 215),
        max(1, round(0.25 * (ring - r))),
        cv2.LINE_AA,
        _SHIFT,
    )
    cap = np.array(cap_bgr or ([45, 45, 48] if dark_caps else [200, 202, 205]), float)
    steps = 8
    for k in range(steps):
        frac = 1.0 - k / steps
        shade = cap * (0.85 + 0.25 * (1 - frac)) if not dark_caps else cap + 25 * (1 - frac)
        off = (1 - frac) * r * 0.25
        _circle(
            img, (c[0] - off, c[1] - off), r * frac, tuple(int(v) for v in np.clip(shade, 0, 255))
        )
    _circle(mask, c, r, (b.id + 1,))
    if lit:
        # Lit panels have an LED halo at the cap rim; the label keeps its contrast.
        cv2.circle(
            img,
            _pt(*c),
            round((r - 1.5) * _ONE),
            (60, 190, 255),
            max(1, round(r * 0.1)),
            cv2.LINE_AA,
            _SHIFT,
        )
    ink = (235, 235, 235) if dark_caps else (30, 30, 30)
    _symbol(img, b.label, c, r, ink)


def _symbol(
    img: np.ndarray, label: str, c: tuple[float, float], r: float, ink: tuple[int, int, int]
) -> None:
    s = r * 0.45
    if label in ("open", "close"):
        sign = 1 if label == "open" else -1
        cv2.line(
            img,
            _pt(c[0], c[1] - s),
            _pt(c[0], c[1] + s),
            ink,
            max(1, round(r * 0.08)),
            cv2.LINE_AA,
            _SHIFT,
        )
        for side in (-1, 1):
            tip = c[0] + side * (s * 1.1 if sign > 0 else s * 0.2)
            back = c[0] + side * (s * 0.2 if sign > 0 else s * 1.1)
            tri = np.array([_pt(tip, c[1]), _pt(back, c[1] - s * 0.6), _pt(back, c[1] + s * 0.6)])
            cv2.fillPoly(img, [tri], ink, cv2.LINE_AA, _SHIFT)
    elif label == "alarm":
        bell = (30, 190, 240)
        _circle(img, (c[0], c[1] - s * 0.2), s * 0.7, bell)
        cv2.rectangle(
            img,
            _pt(c[0] - s * 0.7, c[1] - s * 0.2),
            _pt(c[0] + s * 0.7, c[1] + s * 0.5),
            bell,
            -1,
            cv2.LINE_AA,
            _SHIFT,
        )
        cv2.line(
            img,
            _pt(c[0] - s, c[1] + s * 0.55),
            _pt(c[0] + s, c[1] + s * 0.55),
            bell,
            max(1, round(r * 0.1)),
            cv2.LINE_AA,
            _SHIFT,
        )
        _circle(img, (c[0], c[1] + s * 0.8), s * 0.2, bell)
    else:
        _text_centered(img, label, c, r * 0.8 if len(label) == 1 else r * 0.62, ink, weight=0.16)


def _braille(img: np.ndarray, tex: Texture, b: Button) -> None:
    spacing = 0.0024 / tex.res_m
    dot = 0.0007 / tex.res_m
    x, y = tex.texel(b.center_uv_m[0] + b.radius_m + b.bezel_m + 0.004, b.center_uv_m[1])
    for k, ch in enumerate(b.label[:3]):
        bits = (ord(ch) * 37 + 11 * k) % 63 + 1
        for i in range(6):
            if not bits >> i & 1:
                continue
            col, row = divmod(i, 3)
            px = float(x) + (k * 2.6 + col) * spacing
            py = float(y) + (row - 1) * spacing
            _circle(img, (px + 0.25 * dot, py + 0.25 * dot), dot, (90, 90, 90))
            _circle(img, (px, py), dot, (215, 215, 215))


def _smudges(rng: np.random.Generator, img: np.ndarray, tex: Texture, scene: Scene) -> None:
    hw, hh = 0.5 * scene.plate_size_m[0], 0.5 * scene.plate_size_m[1]
    for _ in range(int(rng.integers(3, 9))):
        x0, y0 = tex.texel(rng.uniform(-hw, hw), rng.uniform(-hh, hh))
        ang = rng.uniform(0, np.pi)
        length = rng.uniform(30, 200)
        p1 = (float(x0 + length * np.cos(ang)), float(y0 + length * np.sin(ang)))
        shade = int(rng.integers(120, 230))
        cv2.line(
            img, _pt(float(x0), float(y0)), _pt(*p1), (shade, shade, shade), 1, cv2.LINE_AA, _SHIFT
        )
