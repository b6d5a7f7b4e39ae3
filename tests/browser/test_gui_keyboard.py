"""Issue 18: the GUI with a keyboard only (or a switch or head array that types keys).

Tab reaches every control, each with a clear focus ring; a held key jogs like a held stick and
letting go (or the focus moving) stops it; Escape is STOP; switching off asks first.
"""

from __future__ import annotations

import pytest
from a11y import focus_ring_problem
from gui_helpers import Phone
from protocol_double import ProtocolDouble

pytestmark = pytest.mark.browser

TOKEN = "keyboard-token"
ACTIVE_STICKS = "document.querySelectorAll('.stick.active').length"


def focused(phone: Phone) -> str:
    """The focused element, by test id, else id, else its text; empty for none (the body)."""
    return str(
        phone.page.evaluate(
            "(() => { const el = document.activeElement; if (el === document.body) return '';"
            " return el.dataset.testid || el.id || el.textContent.trim(); })()"
        )
    )


def tab_to(phone: Phone, target: str, limit: int = 12) -> list[str]:
    """Press Tab until ``target`` has the focus; returns every stop on the way (with it)."""
    stops = []
    for _ in range(limit):
        phone.page.keyboard.press("Tab")
        stops.append(focused(phone))
        if stops[-1] == target:
            return stops
    raise AssertionError(f"Tab never reached {target}: {stops}")


def is_zero(jog: dict[str, list[float]]) -> bool:
    return all(v == 0 for v in jog["linear"]) and all(v == 0 for v in jog["angular"])


def wait_stopped(phone: Phone) -> None:
    """Wait until the last jog the page sent is the zero of a release."""
    phone.wait_until(lambda: is_zero(phone.sent_of("jog")[-1]), "the zero jog of a release")


def wait_commands(double: ProtocolDouble, kind: str, phone: Phone, count: int = 1) -> None:
    phone.wait_until(lambda: len(double.commands_of(kind)) >= count, f"{count} {kind!r} command")


def test_tab_reaches_every_control_once_each_with_a_clear_focus_ring(phone: Phone) -> None:
    stops = tab_to(phone, "stop")
    # The speed radio group is one stop, at the speed chosen (Med).
    expected = [
        *("pair", "power", "zoom", "scan"),
        *("joystick-translate", "Med", "joystick-rotate", "stop"),
    ]
    assert stops == expected, stops
    for _ in stops:
        phone.page.keyboard.press("Shift+Tab")
    for stop in stops:
        phone.page.keyboard.press("Tab")
        assert focused(phone) == stop
        assert focus_ring_problem(phone.page) == ""


def test_the_press_card_works_from_the_keyboard(phone: Phone, double: ProtocolDouble) -> None:
    phone.page.touchscreen.tap(*phone.video_point(320, 240, 640, 480))  # choosing takes a touch
    phone.page.wait_for_selector("[data-testid=confirm]:not([disabled])")
    # Tab goes on from where the touch was, the picture: to the card right under it.
    assert tab_to(phone, "confirm") == ["confirm"]
    assert focus_ring_problem(phone.page) == ""
    # Then the other actions (issue 26), each a stop of its own, then Cancel.
    assert tab_to(phone, "cancel") == ["confirm-hold", "confirm-knock", "cancel"]
    for _ in range(3):
        phone.page.keyboard.press("Shift+Tab")
    phone.page.keyboard.press("Enter")
    wait_commands(double, "target", phone, 2)
    assert double.commands_of("target")[-1]["confirm"] is True
    assert double.commands_of("target")[-1]["action"] == "press"


@pytest.mark.parametrize(
    ("testid", "key", "fields"),
    [
        ("confirm-hold", "Space", {"action": "hold", "hold_s": 4}),
        ("confirm-knock", "Enter", {"action": "knock", "knocks": 3}),
    ],
)
def test_hold_and_knock_are_chosen_from_the_keyboard(
    phone: Phone, double: ProtocolDouble, testid: str, key: str, fields: dict[str, object]
) -> None:
    phone.page.touchscreen.tap(*phone.video_point(320, 240, 640, 480))
    phone.page.wait_for_selector(f"[data-testid={testid}]:not([disabled])")
    labels = [
        phone.page.inner_text(f"[data-testid={t}]") for t in ("confirm-hold", "confirm-knock")
    ]
    # "Hold 4 s" holds together on its button (a no-break space).
    assert labels == ["Hold 4\u00a0s", "Knock 3×"]
    tab_to(phone, testid)
    assert focus_ring_problem(phone.page) == ""
    box = phone.page.locator(f"[data-testid={testid}]").bounding_box()
    assert box["height"] >= 44 and box["width"] >= 44, box
    size = phone.page.eval_on_selector(
        f"[data-testid={testid}]", "el => parseFloat(getComputedStyle(el).fontSize)"
    )
    assert size >= 16
    phone.page.keyboard.press(key)
    wait_commands(double, "target", phone, 2)
    sent = double.commands_of("target")[-1]
    assert sent["confirm"] is True and {k: sent[k] for k in fields} == fields


@pytest.mark.parametrize(
    ("key", "stick", "axis", "value"),
    [
        ("ArrowRight", "joystick-translate", ("linear", 0), 0.5),  # right: camera +x
        ("ArrowLeft", "joystick-translate", ("linear", 0), -0.5),
        ("ArrowUp", "joystick-translate", ("linear", 1), -0.5),  # up: camera -y
        ("ArrowDown", "joystick-translate", ("linear", 1), 0.5),
        ("PageUp", "joystick-rotate", ("linear", 2), 0.5),  # closer: camera +z
        ("w", "joystick-rotate", ("linear", 2), 0.5),
        ("PageDown", "joystick-rotate", ("linear", 2), -0.5),
        ("s", "joystick-rotate", ("linear", 2), -0.5),
        ("q", "joystick-rotate", ("angular", 1), -0.5),  # turn left
        ("e", "joystick-rotate", ("angular", 1), 0.5),
    ],
)
def test_a_held_key_jogs_at_the_chosen_speed_and_its_release_stops(
    phone: Phone, key: str, stick: str, axis: tuple[str, int], value: float
) -> None:
    tab_to(phone, stick)
    field, index = axis
    phone.page.keyboard.down(key)
    assert phone.page.evaluate(ACTIVE_STICKS) == 1
    phone.wait_jog(lambda j: j[field][index] == pytest.approx(value), f"a jog for {key}")
    # Held: the stream goes on (the server's deadman needs it), and the key's auto-repeat
    # neither adds nor breaks anything.
    phone.wait_jog(lambda j: j[field][index] == pytest.approx(value), "the stream going on")
    phone.page.keyboard.up(key)
    assert phone.page.evaluate(ACTIVE_STICKS) == 0
    wait_stopped(phone)
    jogs = phone.sent_of("jog")
    moving = [j for j in jogs if not is_zero(j)]
    assert all(j[field][index] == pytest.approx(value) for j in moving), moving
    count = len(jogs)
    phone.wait_frames(4)
    assert len(phone.sent_of("jog")) == count, "jog commands after the key was let go"


def test_keys_jog_with_the_focus_on_nothing_too(phone: Phone) -> None:
    assert focused(phone) == ""  # the page as loaded: the focus is on the body
    phone.page.keyboard.down("ArrowDown")
    phone.wait_jog(lambda j: j["linear"][1] > 0, "a jog down")
    phone.page.keyboard.up("ArrowDown")
    wait_stopped(phone)


def test_two_keys_make_a_diagonal_no_faster_than_one(phone: Phone) -> None:
    tab_to(phone, "joystick-translate")
    phone.page.keyboard.down("ArrowRight")
    phone.page.keyboard.down("ArrowUp")
    jog = phone.wait_jog(lambda j: j["linear"][0] > 0 and j["linear"][1] < 0, "a diagonal")
    assert jog["linear"][0] == pytest.approx(0.5 / 2**0.5, abs=0.002)
    phone.page.keyboard.up("ArrowRight")  # the other key still held: straight up now
    phone.wait_jog(lambda j: j["linear"] == [0, -0.5, 0], "up alone")
    phone.page.keyboard.up("ArrowUp")
    wait_stopped(phone)


def test_focus_moving_away_stops_a_held_key(phone: Phone) -> None:
    tab_to(phone, "joystick-translate")
    phone.page.keyboard.down("ArrowLeft")
    phone.wait_jog(lambda j: j["linear"][0] < 0, "a jog left")
    phone.page.keyboard.press("Tab")  # the key is still down
    assert focused(phone) == "Med"
    assert phone.page.evaluate(ACTIVE_STICKS) == 0
    wait_stopped(phone)
    count = len(phone.sent_of("jog"))
    phone.wait_frames(4)
    phone.page.keyboard.up("ArrowLeft")
    assert len(phone.sent_of("jog")) == count


def test_keys_on_a_control_do_that_control_s_work_not_a_jog(phone: Phone) -> None:
    tab_to(phone, "Med")
    phone.page.keyboard.press("ArrowUp")  # in the speed group: faster
    assert focused(phone) == "Fast"
    assert phone.page.get_attribute("[data-speed='1']", "aria-checked") == "true"
    assert phone.page.evaluate("localStorage.getItem('wheelarm.speed')") == "1"
    phone.page.keyboard.press("ArrowDown")
    phone.page.keyboard.press("ArrowDown")
    assert focused(phone) == "Slow"
    phone.page.keyboard.press("ArrowDown")  # already the slowest
    assert focused(phone) == "Slow"
    tab_to(phone, "stop")
    phone.page.keyboard.press("ArrowRight")
    assert phone.sent_of("jog") == []


def test_a_key_jog_is_refused_like_a_touch_while_the_arm_is_off(
    phone: Phone, double: ProtocolDouble
) -> None:
    double.s.powered = False
    phone.wait_attr("power", "data-powered", "false")
    tab_to(phone, "joystick-translate")
    phone.page.keyboard.down("ArrowRight")
    phone.page.wait_for_selector("[data-testid=notice]", state="visible")
    assert "Switch the arm on first" in phone.page.inner_text("[data-testid=notice]")
    double.s.powered = True  # switched on meanwhile: the key held since then does not count
    phone.wait_attr("power", "data-powered", "true")
    phone.wait_frames(3)
    phone.page.keyboard.up("ArrowRight")
    assert phone.sent_of("jog") == []


def test_escape_is_stop_from_anywhere(phone: Phone, double: ProtocolDouble) -> None:
    tab_to(phone, "joystick-translate")
    phone.page.keyboard.down("ArrowUp")
    phone.wait_jog(lambda j: j["linear"][1] < 0, "a jog up")
    phone.page.keyboard.press("Escape")
    wait_commands(double, "stop", phone)
    phone.wait_until(lambda: any(cmd == "stop" for cmd, _ in double.s.http), "STOP over HTTP")
    assert phone.page.evaluate(ACTIVE_STICKS) == 0
    wait_stopped(phone)
    phone.page.keyboard.up("ArrowUp")
    phone.wait_attr("status", "data-state", "stopped")


def test_space_on_stop_stops_at_once(phone: Phone, double: ProtocolDouble) -> None:
    tab_to(phone, "stop")
    phone.page.keyboard.down(" ")  # on the press, not (as a button's click) on the release
    wait_commands(double, "stop", phone)
    phone.page.keyboard.up(" ")


def test_switching_off_asks_first_and_no_keeps_it_on(phone: Phone, double: ProtocolDouble) -> None:
    tab_to(phone, "power")
    phone.page.keyboard.press("Enter")
    phone.page.wait_for_selector("[data-testid=power-off]", state="visible")
    text = phone.page.inner_text("[data-testid=power-off]")
    assert "Switch the arm off?" in text and "go limp" in text
    assert focused(phone) == "power-off-no"  # a stray Enter keeps the arm on
    assert focus_ring_problem(phone.page) == ""
    phone.page.keyboard.press("Enter")
    phone.page.wait_for_selector("[data-testid=power-off]", state="hidden")
    assert focused(phone) == "power"
    assert double.commands_of("power") == []
    # Asked again: Yes this time.
    phone.page.keyboard.press("Enter")
    phone.page.keyboard.press("Shift+Tab")
    assert focused(phone) == "power-off-yes"
    phone.page.keyboard.press("Enter")
    wait_commands(double, "power", phone)
    assert double.commands_of("power") == [{"type": "power", "on": False}]
    phone.wait_attr("power", "data-powered", "false")
    assert phone.page.is_hidden("[data-testid=power-off]")
    # Switching on never asks.
    phone.page.keyboard.press("Enter")
    wait_commands(double, "power", phone, 2)
    assert double.commands_of("power")[-1]["on"] is True
    assert phone.page.is_hidden("[data-testid=power-off]")


def test_stop_never_asks_and_closes_the_question(phone: Phone, double: ProtocolDouble) -> None:
    phone.page.click("[data-testid=power]")
    phone.page.wait_for_selector("[data-testid=power-off]", state="visible")
    phone.page.keyboard.press("Escape")
    wait_commands(double, "stop", phone)
    phone.page.wait_for_selector("[data-testid=power-off]", state="hidden")
    assert double.commands_of("power") == []
