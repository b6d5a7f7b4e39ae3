"""Issue 18: choosing a button with a hand that shakes: a tap near a button chooses it, a tap on
the bare wall offers only a knock (issue 26), at any zoom; the zoom itself; the close-up."""

from __future__ import annotations

import pytest
from gui_helpers import Phone

pytestmark = pytest.mark.browser

TOKEN = "choosing-token"
MISS_CSS_PX = 25.0  # how far a shaking finger lands from the button's centre
BUTTON_PX = (320.0, 240.0)  # a button of the double, in sight at 1× and 2× around the centre
WALL_PX = (400.0, 300.0)  # frame pixels ~100 px from every button of the double
Step = tuple[str, int, float, float, str]  # a pointer event on the element of that test id

# Pointer events at once, in one task of the page: a double tap or a pinch as the page sees it,
# whatever the machine's speed (a double tap is two taps within 350 ms).
GESTURE_JS = """
([steps]) => {
  const canvas = document.querySelector('[data-testid=video]');
  for (const [type, id, x, y, testid] of steps) {
    const target = testid ? document.querySelector(`[data-testid=${testid}]`) : canvas;
    target.dispatchEvent(new PointerEvent(type, {
      pointerId: id, isPrimary: id === 1, clientX: x, clientY: y, bubbles: true,
      pointerType: 'touch',
    }));
  }
}
"""


def tap_beside(phone: Phone, u: float, v: float, dx_css: float) -> None:
    x, y = phone.video_point(u, v, 640, 480)
    phone.page.touchscreen.tap(x + dx_css, y)


def check_near_and_far(phone: Phone, button: tuple[float, float]) -> None:
    """A tap 25 CSS px off ``button`` chooses it; one on the bare wall offers only a knock."""
    sent_before = len(phone.sent_of("target"))
    tap_beside(phone, *button, -MISS_CSS_PX)
    phone.page.wait_for_selector("[data-testid=confirm]:not([disabled])")
    assert phone.attr("video", "data-marker") == f"preview {button[0]:g} {button[1]:g}"
    asked = phone.sent_of("target")[sent_before]
    reach_css = asked["snap_radius_px"] / phone.image_px_per_css_px()
    assert reach_css == pytest.approx(32.0, abs=0.5), "the reach is the same on screen at any zoom"
    phone.page.touchscreen.tap(*phone.video_point(*WALL_PX, 640, 480))
    phone.page.wait_for_selector("[data-testid=confirm-knock]:not([disabled])")
    assert phone.attr("video", "data-marker") == f"preview {WALL_PX[0]:g} {WALL_PX[1]:g}"
    assert phone.page.is_hidden("[data-testid=confirm]")
    assert phone.page.is_hidden("[data-testid=confirm-hold]")
    assert phone.page.inner_text("#task-title") == "Knock here? (no button there)"
    phone.page.click("[data-testid=cancel]")
    phone.page.wait_for_selector("[data-testid=joystick-translate]", state="visible")


def gesture(phone: Phone, steps: list[tuple[str, int, float, float]] | list[Step]) -> None:
    phone.page.evaluate(GESTURE_JS, [steps])


def closeup_centre_rgb(phone: Phone) -> list[int]:
    return list(
        phone.page.evaluate(
            "(() => { const c = document.querySelector('[data-testid=confirm-crop]');"
            " return [...c.getContext('2d').getImageData(c.width / 2, c.height / 2, 1, 1).data]"
            ".slice(0, 3); })()"
        )
    )


def test_near_a_button_chooses_it_a_bare_wall_offers_a_knock_at_1x_and_2x(phone: Phone) -> None:
    check_near_and_far(phone, BUTTON_PX)
    phone.page.touchscreen.tap(*phone.center("zoom"))
    phone.wait_attr("video", "data-zoom", "2 160 120")  # around the picture's centre
    assert phone.page.inner_text("[data-testid=zoom]") == "Zoom 2×"
    assert phone.attr("zoom", "aria-pressed") == "true"
    check_near_and_far(phone, BUTTON_PX)
    assert phone.js_errors == []


def test_the_confirm_card_shows_a_close_up_of_the_chosen_button(phone: Phone) -> None:
    tap_beside(phone, *BUTTON_PX, MISS_CSS_PX)
    phone.page.wait_for_selector("[data-testid=confirm-crop]", state="visible")
    centre = (phone.attr("confirm-crop", "data-centre") or "").split()
    assert (float(centre[0]), float(centre[1])) == BUTTON_PX
    r, g, b = closeup_centre_rgb(phone)
    assert r > 150 and g < 100 and b < 100, "the close-up's middle is the (red) button"
    crop = phone.page.locator("[data-testid=confirm-crop]").bounding_box()
    assert crop is not None and min(crop["width"], crop["height"]) >= 80
    phone.page.click("[data-testid=cancel]")
    phone.page.wait_for_selector("[data-testid=confirm-crop]", state="hidden")


def test_double_tap_pinch_and_drag_zoom_and_move_the_picture(phone: Phone) -> None:
    x, y = phone.video_point(480.0, 360.0, 640, 480)
    double_tap = [("pointerdown", 1, x, y), ("pointerup", 1, x, y)] * 2
    gesture(phone, double_tap)
    phone.wait_attr("video", "data-zoom", "2 320 240")  # around the tapped point, in the frame
    assert phone.page.is_hidden("[data-testid=confirm]"), "the double tap chose nothing"
    # Drag the enlarged picture 40 CSS px to the left: the window moves right, to the frame's edge.
    k = phone.image_px_per_css_px()
    x, y = phone.video_point(400.0, 300.0, 640, 480)
    gesture(
        phone,
        [("pointerdown", 1, x, y), ("pointermove", 1, x - 30, y), ("pointerup", 1, x - 30, y)],
    )
    assert phone.zoom()[1] == pytest.approx(320.0, abs=0.2), "the window stays inside the frame"
    gesture(
        phone,
        [("pointerdown", 1, x, y), ("pointermove", 1, x + 40, y), ("pointerup", 1, x + 40, y)],
    )
    assert phone.zoom()[1] == pytest.approx(320.0 - 40 * k + 0, abs=0.5)
    gesture(phone, double_tap[:2] * 2)  # a double tap on the enlarged picture shows all of it
    phone.wait_attr("video", "data-zoom", "1 0 0")
    # Two fingers spreading from 40 to 100 CSS px apart: 2.5×.
    cx, cy = phone.video_point(320.0, 240.0, 640, 480)
    gesture(
        phone,
        [
            ("pointerdown", 1, cx - 20, cy),
            ("pointerdown", 2, cx + 20, cy),
            ("pointermove", 1, cx - 50, cy),
            ("pointermove", 2, cx + 50, cy),
            ("pointerup", 1, cx - 50, cy),
            ("pointerup", 2, cx + 50, cy),
        ],
    )
    assert phone.zoom()[0] == pytest.approx(2.5, abs=0.05)
    assert phone.page.is_hidden("[data-testid=confirm]"), "a pinch chose nothing"
    assert phone.sent_of("target") == [] or all(not t["confirm"] for t in phone.sent_of("target"))
    assert phone.js_errors == []


def test_two_quick_taps_with_a_touch_elsewhere_between_are_two_choices(phone: Phone) -> None:
    """A tap on the picture, one on the status (or any control), one on the picture again, all
    within the double tap's 350 ms: the second is a choice, not the end of a double tap."""
    x, y = phone.video_point(*BUTTON_PX, 640, 480)
    tap = [("pointerdown", 1, x, y, ""), ("pointerup", 1, x, y, "")]
    elsewhere = [("pointerdown", 1, 10.0, 10.0, "status"), ("pointerup", 1, 10.0, 10.0, "status")]
    gesture(phone, tap + elsewhere + tap)
    phone.page.wait_for_selector("[data-testid=confirm]:not([disabled])")
    assert phone.zoom()[0] == 1.0, "no zoom"
    assert len(phone.sent_of("target")) == 2
