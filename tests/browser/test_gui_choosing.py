"""Issue 18: choosing a button with a hand that shakes: a tap near a button chooses it, a tap on
the bare wall is refused with a hint, at any zoom."""

from __future__ import annotations

from collections.abc import Callable

import pytest
from gui_helpers import Phone
from protocol_double import NO_BUTTON, ProtocolDouble

pytestmark = pytest.mark.browser

TOKEN = "choosing-token"
MISS_CSS_PX = 25.0  # how far a shaking finger lands from the button's centre
WALL_PX = (560.0, 80.0)  # frame pixels far from every button of the double


@pytest.fixture
def phone(new_phone: Callable[..., Phone], double: ProtocolDouble) -> Phone:
    p = new_phone("phone_tall")
    p.page.goto(f"{double.url}/#token={TOKEN}")
    p.wait_frames(2)
    p.page.wait_for_function("document.body.dataset.controller === 'true'")
    return p


def tap_beside(phone: Phone, u: float, v: float, dx_css: float) -> None:
    x, y = phone.video_point(u, v, 640, 480)
    phone.page.touchscreen.tap(x + dx_css, y)


def check_near_and_far(phone: Phone, button: tuple[float, float]) -> None:
    """A tap 25 CSS px off ``button`` chooses it; one on the bare wall is refused."""
    sent_before = len(phone.sent_of("target"))
    tap_beside(phone, *button, -MISS_CSS_PX)
    phone.page.wait_for_selector("[data-testid=confirm]:not([disabled])")
    assert phone.attr("video", "data-marker") == f"preview {button[0]:g} {button[1]:g}"
    asked = phone.sent_of("target")[sent_before]
    reach_css = asked["snap_radius_px"] / phone.image_px_per_css_px()
    assert reach_css == pytest.approx(32.0, abs=0.5), "the reach is the same on screen at any zoom"
    phone.page.touchscreen.tap(*phone.video_point(*WALL_PX, 640, 480))
    phone.page.wait_for_function(
        "t => document.querySelector('[data-testid=notice]').textContent === t", arg=NO_BUTTON
    )
    assert phone.attr("video", "data-marker") == ""  # no marker on the bare wall
    assert phone.page.is_hidden("[data-testid=confirm]")
    assert phone.page.is_visible("[data-testid=joystick-translate]")


def test_a_tap_near_a_button_chooses_it_and_a_bare_wall_is_refused(phone: Phone) -> None:
    check_near_and_far(phone, (320.0, 240.0))
    assert phone.js_errors == []
