"""Issue 18: the GUI passes axe-core's WCAG 2.2 AA rules in every state, on phones and a tablet.

Each state is reached the way a user gets there (a tap, the power button), with the protocol
double reporting what the arm does; in each, every target is at least 44 CSS px, all text at
least 16 px, and nothing is cut off or off the screen.
"""

from __future__ import annotations

from collections.abc import Callable

import pytest
from a11y import problems_in_every_viewport
from gui_helpers import VIEWPORTS as GUI_VIEWPORTS
from gui_helpers import Phone
from protocol_double import ProtocolDouble

pytestmark = pytest.mark.browser

TOKEN = "a11y-token"
VIEWPORTS = ["phone_tall", "phone_landscape", "tablet_tall"]
LONG_REASON = (
    "the distance sensor gets no echo from the panel: check that nothing covers it, "
    "and that the panel is 20–50 cm away"
)


def open_phone(new_phone: Callable[..., Phone], double: ProtocolDouble, viewport: str) -> Phone:
    phone = new_phone(viewport)
    phone.page.goto(f"{double.url}/#token={TOKEN}")
    phone.wait_frames(2)
    return phone


def main_text_is(phone: Phone, fragment: str) -> None:
    phone.page.wait_for_function(
        "f => document.getElementById('status-main').textContent.includes(f)", arg=fragment
    )


def ready(phone: Phone, double: ProtocolDouble) -> None:
    main_text_is(phone, "Ready: tap a button in the picture.")


def confirming(phone: Phone, double: ProtocolDouble) -> None:
    phone.page.touchscreen.tap(*phone.video_point(320, 240, 640, 480))
    phone.page.wait_for_selector("[data-testid=confirm]:not([disabled])")


def zoomed_confirming(phone: Phone, double: ProtocolDouble) -> None:
    """Zoomed in 2×, a button chosen: the card asks, the close-up shows the button."""
    phone.page.click("[data-testid=zoom]")
    phone.wait_attr("video", "data-zoom", "2 160 120")
    confirming(phone, double)
    phone.page.wait_for_selector("[data-testid=confirm-crop]", state="visible")


def scanning(phone: Phone, double: ProtocolDouble) -> None:
    """Scanning: a button on offer, the scan card with its words and its dwell in place of the
    sticks."""
    phone.page.click("[data-testid=scan]")
    phone.page.wait_for_function("document.querySelector('[data-testid=video]').dataset.highlight")
    phone.page.wait_for_selector("[data-testid=scan-dwell]", state="visible")


def pressing(phone: Phone, double: ProtocolDouble) -> None:
    double.s.state, double.s.camera_m = "pressing", [0.0, 0.01, 0.09]
    phone.page.wait_for_selector("#task-steps li.current")


def failed(phone: Phone, double: ProtocolDouble) -> None:
    double.s.state = "aborted"
    double.s.last_task = {"outcome": "aborted", "reason": LONG_REASON, "duration_s": 31.0}
    main_text_is(phone, "Gave up on the press")


def arm_off(phone: Phone, double: ProtocolDouble) -> None:
    double.s.powered = False
    phone.wait_attr("power", "data-powered", "false")


def asking_to_switch_off(phone: Phone, double: ProtocolDouble) -> None:
    phone.page.click("[data-testid=power]")
    phone.page.wait_for_selector("[data-testid=power-off]", state="visible")


def a_notice(phone: Phone, double: ProtocolDouble) -> None:
    arm_off(phone, double)
    phone.page.touchscreen.tap(*phone.video_point(320, 240, 640, 480))
    phone.page.wait_for_selector("[data-testid=notice]", state="visible")


def waiting_for_vision(phone: Phone, double: ProtocolDouble) -> None:
    double.s.state, double.s.camera_m = "approaching", [0.0, 0.01, 0.2]
    double.s.motion_mode, double.s.motion = "pbvs", "waiting_for_vision"
    phone.page.get_by_text("Slowed by the camera").wait_for()


def no_image(phone: Phone, double: ProtocolDouble) -> None:
    double.s.frames_on = False
    phone.wait_attr("video", "data-live", "false")


STATES: dict[str, Callable[[Phone, ProtocolDouble], None]] = {
    "ready": ready,
    "confirming": confirming,
    "zoomed, confirming with a close-up": zoomed_confirming,
    "scanning": scanning,
    "pressing": pressing,
    "failed": failed,
    "arm off": arm_off,
    "asking to switch off": asking_to_switch_off,
    "a notice": a_notice,
    "waiting for vision": waiting_for_vision,
    "no image": no_image,
}


def problems_of(phone: Phone) -> list[str]:
    return problems_in_every_viewport(phone.page, {name: GUI_VIEWPORTS[name] for name in VIEWPORTS})


@pytest.mark.parametrize("state", list(STATES))
def test_no_accessibility_problem(
    new_phone: Callable[..., Phone], double: ProtocolDouble, state: str
) -> None:
    phone = open_phone(new_phone, double, VIEWPORTS[0])
    STATES[state](phone, double)
    problems = problems_of(phone)
    assert problems == [], "\n".join(problems)
    assert phone.js_errors == []


def test_view_only_phone_has_no_accessibility_problem(
    new_phone: Callable[..., Phone], double: ProtocolDouble
) -> None:
    open_phone(new_phone, double, "phone_tall")  # the phone in control
    second = open_phone(new_phone, double, VIEWPORTS[0])
    second.page.wait_for_selector("[data-testid=takeover]", state="visible")
    problems = problems_of(second)
    assert problems == [], "\n".join(problems)


def test_pairing_screen_has_no_accessibility_problem(
    new_phone: Callable[..., Phone], double: ProtocolDouble
) -> None:
    phone = new_phone(VIEWPORTS[0])
    phone.page.goto(f"{double.url}/")
    phone.page.wait_for_selector("#pairing", state="visible")
    problems = problems_of(phone)
    assert problems == [], "\n".join(problems)


def test_the_status_is_a_live_region_and_every_control_has_a_name(
    new_phone: Callable[..., Phone], double: ProtocolDouble
) -> None:
    phone = open_phone(new_phone, double, "phone_tall")
    main = phone.page.locator("#status-main")
    assert main.get_attribute("role") == "status" and main.get_attribute("aria-live") == "polite"
    assert phone.page.get_attribute("[data-testid=notice]", "role") == "alert"
    # What a screen reader is told, as an accessibility tree: each control with its name.
    tree = phone.page.locator("#app").aria_snapshot()
    for line in [
        'button "Arm: ON" [pressed]',
        'application "Move the camera up, down, left and right"',
        'radiogroup "Joystick speed"',
        'radio "Med" [checked]',
        'application "Move the camera closer or away, turn it left or right"',
        'button "STOP"',
        'img "Live camera picture: tap a button in it to choose it"',
        'status: "Ready: tap a button in the picture."',
    ]:
        assert line in tree, f"{line!r} not in\n{tree}"
    confirming(phone, double)
    tree = phone.page.locator("#app").aria_snapshot()
    assert 'button "Press it"' in tree and 'button "Cancel"' in tree, tree
