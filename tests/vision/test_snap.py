"""Tap snapping on synthetic panels: button centres are found, far taps stay put."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tests.vision.label_glyphs import put_label
from wheelarm.vision.snap import find_buttons, snap_to_button


def panel(
    rng: np.random.Generator, tilt: float = 0.0
) -> tuple[np.ndarray, list[tuple[float, float]], list[tuple[float, float]]]:
    """A plate with ringed, labelled buttons (optionally foreshortened horizontally).

    Returns the BGR image, the true button centres and the label positions.
    """
    h, w = 480, 640
    wall = cv2.GaussianBlur(rng.normal(0, 1, (h, w)), (0, 0), 2) * 30 + 140
    img = np.clip(np.dstack([wall] * 3), 0, 255).astype(np.uint8)
    brushed = cv2.blur(rng.normal(0, 1, (300, 420)), (31, 1)) * 35 + 185
    img[90:390, 110:530] = np.clip(brushed, 0, 255).astype(np.uint8)[..., None]
    centres, labels = [], []
    squash = np.cos(tilt)
    for i in range(6):
        cx, cy = 190 + (i % 3) * 130, 170 + (i // 3) * 140
        r = 24 + 3 * (i % 2)
        axes = (round((r + 6) * squash), r + 6)
        cv2.ellipse(img, (cx, cy), axes, 0, 0, 360, (55, 55, 55), -1, cv2.LINE_AA)
        cv2.ellipse(
            img, (cx, cy), (round(r * squash), r), 0, 0, 360, (220, 220, 215), -1, cv2.LINE_AA
        )
        cv2.ellipse(
            img,
            (cx, cy),
            (round((r - 5) * squash), r - 5),
            0,
            0,
            360,
            (160, 160, 160),
            2,
            cv2.LINE_AA,
        )
        put_label(img, "ABCDEF"[i], (cx - 8, cy + 8), 0.7, (40, 40, 40))
        put_label(img, str(i + 1), (cx + 38, cy + 10), 0.9, (30, 30, 30))
        centres.append((float(cx), float(cy)))
        labels.append((float(cx + 48), float(cy)))
    noisy = img + rng.normal(0, 2.0, img.shape)
    return np.clip(noisy, 0, 255).astype(np.uint8), centres, labels


@pytest.mark.parametrize("tilt", [0.0, 0.6])
def test_find_buttons_locates_every_button(tilt: float) -> None:
    img, centres, _ = panel(np.random.default_rng(0), tilt)
    blobs = find_buttons(img)
    for c in centres:
        dists = [np.hypot(b.center_px[0] - c[0], b.center_px[1] - c[1]) for b in blobs]
        assert min(dists) < 1.0
        match = blobs[int(np.argmin(dists))]
        assert match.support >= 2  # face edge, ring and bezel are one blob


@pytest.mark.parametrize("seed", range(4))
def test_trembling_taps_snap_to_the_button_centre(seed: int) -> None:
    rng = np.random.default_rng(seed)
    img, centres, _ = panel(rng, tilt=0.3 * seed)
    for c in centres:
        for _ in range(3):
            offset = rng.uniform(-20, 20, 2)  # tremor: up to ~28 px off
            tap = (c[0] + offset[0], c[1] + offset[1])
            snapped = snap_to_button(img, tap, radius_px=30.0)
            assert np.hypot(snapped[0] - c[0], snapped[1] - c[1]) < 1.0


def test_taps_far_from_buttons_are_unchanged() -> None:
    img, centres, labels = panel(np.random.default_rng(5))
    for tap in [(40.0, 40.0), (600.0, 450.0), (255.0, 240.0), *labels]:
        assert snap_to_button(img, tap, radius_px=30.0) == tap
    # Just outside the snap radius and outside the button: the user meant something else.
    c = centres[0]
    tap = (c[0], c[1] - 45.0)
    assert snap_to_button(img, tap, radius_px=10.0) == tap


def test_a_tap_inside_a_large_button_snaps_even_beyond_the_radius() -> None:
    img = np.full((480, 640, 3), 150, np.uint8)
    cv2.circle(img, (300, 200), 70, (40, 40, 40), 6, cv2.LINE_AA)
    assert np.allclose(snap_to_button(img, (340.0, 230.0), radius_px=20.0), (300, 200), atol=1.0)


def test_snap_handles_edges_and_zero_radius() -> None:
    img, centres, _ = panel(np.random.default_rng(6))
    assert snap_to_button(img, (0.0, 0.0), radius_px=30.0) == (0.0, 0.0)
    assert snap_to_button(img, (639.0, 479.0), radius_px=30.0) == (639.0, 479.0)
    c = centres[2]
    assert snap_to_button(img, (c[0] + 5, c[1]), radius_px=0.0) == (c[0] + 5, c[1])
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    snapped = snap_to_button(grey, (c[0] + 5, c[1] + 5), radius_px=30.0)
    assert np.hypot(snapped[0] - c[0], snapped[1] - c[1]) < 1.0


def test_a_tap_two_radii_beside_a_small_button_stays_where_it_is() -> None:
    # A dense grid's button the outline search misses (a blank cap, no ring) and its ringed
    # neighbour one pitch below, within the snap radius: the tap is on the blank one.
    img = np.full((480, 640, 3), 150, np.uint8)
    cv2.circle(img, (300, 200), 10, (175, 175, 175), -1, cv2.LINE_AA)
    cv2.circle(img, (300, 227), 10, (40, 40, 40), 3, cv2.LINE_AA)
    tap = (300.0, 201.0)
    assert snap_to_button(img, tap, radius_px=30.0) == tap
    near = (300.0, 212.0)  # just outside the ringed one's rim: still meant for it
    assert np.allclose(snap_to_button(img, near, radius_px=30.0), (300, 227), atol=1.0)
