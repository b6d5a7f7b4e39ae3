"""The stored label glyphs are OpenCV 5.1's putText, and the fixtures' warp is its bilinear."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tests.vision.label_glyphs import GLYPHS_PATH, SCALES, TEXTS, put_label, render_coverage
from tests.vision.test_sift_tracker import panel_texture, view, warp_bilinear

OPENCV_MAJOR = int(cv2.__version__.split(".")[0])
opencv5 = pytest.mark.skipif(OPENCV_MAJOR < 5, reason="OpenCV 4 draws other glyphs")


@opencv5
def test_stored_glyphs_are_this_opencv_s() -> None:
    with np.load(GLYPHS_PATH) as stored:
        for text in TEXTS:
            for scale in SCALES:
                coverage, offset = render_coverage(text, scale)
                np.testing.assert_array_equal(stored[f"{text}@{scale:g}"], coverage)
                assert tuple(stored[f"{text}@{scale:g}:offset"]) == offset


@opencv5
def test_a_stored_label_draws_what_put_text_draws() -> None:
    rng = np.random.default_rng(0)
    background = rng.integers(90, 230, (60, 80, 3)).astype(np.uint8)
    ours, theirs = background.copy(), background.copy()
    put_label(ours, "4", (20, 40), 1.1, (30, 30, 30))
    cv2.putText(theirs, "4", (20, 40), cv2.FONT_HERSHEY_SIMPLEX, 1.1, (30, 30, 30), 2, cv2.LINE_AA)
    assert np.count_nonzero(ours != background) > 50
    np.testing.assert_array_equal(ours, theirs)


def test_the_fixture_warp_is_bilinear_interpolation() -> None:
    """Against OpenCV's own warp: within rounding on OpenCV 5, within its 1/32 px source
    positions on OpenCV 4; and across the reflected border."""
    texture, _ = panel_texture(1)
    homography = view(40, -25, 0.45, 0.1, 2e-5, -1e-5)  # shows the texture's border
    ours = warp_bilinear(texture, homography, (640, 480)).astype(int)
    theirs = cv2.warpPerspective(
        texture, homography, (640, 480), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT
    ).astype(int)
    diff = np.abs(ours - theirs)
    assert diff.max() <= (1 if OPENCV_MAJOR >= 5 else 4)
    assert diff.mean() < (0.01 if OPENCV_MAJOR >= 5 else 0.2)
