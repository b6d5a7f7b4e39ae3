"""Issue 18: scanning for switch users, against the protocol double: the buttons are offered in
turn at the dwell the user set, Space takes the one on offer and Space again presses it."""

from __future__ import annotations

from collections.abc import Callable

import pytest
from gui_helpers import Phone
from protocol_double import ProtocolDouble

pytestmark = pytest.mark.browser

TOKEN = "scanning-token"
DWELL_S = "0.75"  # the shortest choice: the test sees the offer move without long waits


@pytest.fixture
def phone(new_phone: Callable[..., Phone], double: ProtocolDouble) -> Phone:
    p = new_phone("phone_tall")
    # Before the page's own scripts, on the first load only: a reload keeps what the user set.
    p.page.add_init_script(
        "if (localStorage.getItem('wheelarm.scanDwellS') === null)"
        f" localStorage.setItem('wheelarm.scanDwellS', '{DWELL_S}')"
    )
    p.page.goto(f"{double.url}/#token={TOKEN}")
    p.wait_frames(2)
    p.page.wait_for_function("document.body.dataset.controller === 'true'")
    return p


def focused(phone: Phone) -> str:
    return str(phone.page.evaluate("document.activeElement.dataset.testid || ''"))


def scan_text(phone: Phone) -> str:
    return str(phone.page.evaluate("document.getElementById('scan-text').textContent"))


def test_switch_presses_alone_scan_choose_and_press_a_button(
    phone: Phone, double: ProtocolDouble
) -> None:
    for _ in range(4):  # Pair, Arm power, Zoom, Scan
        phone.page.keyboard.press("Tab")
    assert focused(phone) == "scan"
    phone.page.keyboard.press("Space")
    phone.wait_attr("video", "data-highlight", "160 120")  # reading order: top left first
    assert phone.attr("scan", "aria-pressed") == "true"
    # Named as the done message names it: by its place among the buttons found.
    assert scan_text(phone) == "The button at the top (1 of 3): Space or Enter chooses it."
    assert phone.page.is_hidden("[data-testid=joystick-translate]")  # the scan card instead
    assert phone.page.input_value("[data-testid=scan-dwell]") == DWELL_S
    phone.wait_attr("video", "data-highlight", "320 240")  # the dwell is up: the next one
    assert scan_text(phone) == "The button in the middle (2 of 3): Space or Enter chooses it."

    phone.wait_attr("video", "data-highlight", "480 360")
    phone.page.keyboard.press("Space")
    phone.page.wait_for_selector("[data-testid=confirm]:not([disabled])")
    asked = phone.sent_of("target")[-1]
    assert (asked["x"], asked["y"], asked["confirm"]) == (480, 360, False)
    assert phone.page.is_visible("[data-testid=confirm-crop]")
    assert phone.attr("video", "data-highlight") == ""  # the offer holds still while asked
    assert focused(phone) == "scan"  # the switch stays where it was

    phone.page.keyboard.press("Space")
    phone.wait_attr("status", "data-state", "approaching")
    confirmed = [m for m in double.commands_of("target") if m.get("confirm")]
    assert len(confirmed) == 1 and (confirmed[0]["x"], confirmed[0]["y"]) == (480, 360)
    assert phone.attr("scan", "aria-pressed") == "false", "the scan ends with the press"
    assert phone.js_errors == []


def test_the_dwell_is_remembered_and_escape_stops_the_scan(
    phone: Phone, double: ProtocolDouble
) -> None:
    phone.page.click("[data-testid=scan]")
    phone.page.wait_for_selector("[data-testid=scan-dwell]", state="visible")
    phone.page.select_option("[data-testid=scan-dwell]", "3")
    assert phone.page.evaluate("localStorage.getItem('wheelarm.scanDwellS')") == "3"
    phone.page.keyboard.press("Escape")
    phone.wait_attr("scan", "aria-pressed", "false")
    assert phone.attr("video", "data-highlight") == ""
    phone.wait_attr("status", "data-state", "stopped")
    phone.page.reload()
    phone.wait_frames(2)
    assert phone.page.evaluate("localStorage.getItem('wheelarm.scanDwellS')") == "3"
    phone.page.click("[data-testid=scan]")
    assert phone.page.input_value("[data-testid=scan-dwell]") == "3"
