"""Panel labels as OpenCV 5.1's putText draws them, from stored coverage: same pixels on 4.x."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

# OpenCV 5 replaced the Hershey stroke fonts behind cv2.putText with built-in outline fonts, so
# OpenCV 4 draws other glyphs and a synthetic panel is another scene. The fixtures' labels
# (FONT_HERSHEY_SIMPLEX, thickness 2, LINE_AA) are stored as OpenCV 5.1 drew them.
GLYPHS_PATH = Path(__file__).parent / "data" / "label_glyphs.npz"
TEXTS = "123456ABCDEF"
SCALES = (0.7, 0.9, 1.1)
_THICKNESS = 2


def _key(text: str, scale: float) -> str:
    return f"{text}@{scale:g}"


def render_coverage(text: str, scale: float) -> tuple[np.ndarray, tuple[int, int]]:
    """This OpenCV's putText coverage (0–255) of ``text`` and its top-left offset from the
    text origin (the glyphs' stored form)."""
    (w, h), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, _THICKNESS)
    pad = 4 * _THICKNESS
    canvas = np.zeros((h + base + 2 * pad, w + 2 * pad), np.uint8)
    org = (pad, pad + h)
    cv2.putText(canvas, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, 255, _THICKNESS, cv2.LINE_AA)
    ys, xs = np.nonzero(canvas)
    y0, x0 = int(ys.min()), int(xs.min())
    crop = canvas[y0 : int(ys.max()) + 1, x0 : int(xs.max()) + 1]
    return crop, (x0 - org[0], y0 - org[1])


def save_glyphs(path: Path = GLYPHS_PATH) -> None:
    """Store every fixture label's coverage (run on OpenCV 5.1)."""
    arrays: dict[str, np.ndarray] = {}
    for text in TEXTS:
        for scale in SCALES:
            crop, offset = render_coverage(text, scale)
            arrays[_key(text, scale)] = crop
            arrays[_key(text, scale) + ":offset"] = np.array(offset)
    np.savez_compressed(path, **arrays)


def put_label(
    img: np.ndarray, text: str, org: tuple[int, int], scale: float, color: tuple[int, ...]
) -> None:
    """``cv2.putText(img, text, org, FONT_HERSHEY_SIMPLEX, scale, color, 2, LINE_AA)`` with
    OpenCV 5.1's glyphs: its blend, round(bg + (color − bg)·coverage/255), on any OpenCV."""
    with np.load(GLYPHS_PATH) as glyphs:
        coverage = glyphs[_key(text, scale)]
        dx, dy = (int(v) for v in glyphs[_key(text, scale) + ":offset"])
    x0, y0 = org[0] + dx, org[1] + dy
    h, w = coverage.shape
    region = img[y0 : y0 + h, x0 : x0 + w]
    alpha = coverage[: region.shape[0], : region.shape[1]].astype(np.float64) / 255.0
    if region.ndim == 3:
        alpha = alpha[..., None]
    ink = np.asarray(color, dtype=np.float64)[: region.shape[-1] if region.ndim == 3 else 1]
    blended = region + (ink - region) * alpha
    region[...] = np.rint(blended).astype(img.dtype)
