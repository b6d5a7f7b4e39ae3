"""The phone GUI against a protocol double: pixel mapping, confirm flow, joysticks, connection."""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable

import pytest
from gui_helpers import VIEWPORTS, Phone
from protocol_double import ProtocolDouble

from tests.test_pairing_links import decode, svg_light_modules

pytestmark = pytest.mark.browser

TOKEN = "test-token-123"
TESTIDS = ["video", "joystick-translate", "joystick-rotate", "stop", "power", "status"]


@pytest.fixture
def phone(new_phone: Callable[..., Phone], double: ProtocolDouble) -> Phone:
    """A paired phone in portrait with a live picture."""
    p = new_phone()
    p.page.goto(f"{double.url}/?token={TOKEN}")
    p.wait_frames(2)
    return p


def wait_commands(
    double: ProtocolDouble, kind: str, count: int = 1, timeout_s: float = 5.0
) -> None:
    """Wait (polling the double) until it has received ``count`` commands of ``kind``."""
    deadline = time.monotonic() + timeout_s
    while len(double.commands_of(kind)) < count:
        assert time.monotonic() < deadline, f"no {kind!r} command arrived: {double.s.commands[-5:]}"
        time.sleep(0.02)


def last_jog(phone: Phone) -> dict[str, list[float]]:
    jogs = phone.sent_of("jog")
    assert jogs, "no jog command was sent"
    return jogs[-1]


def is_zero(jog: dict[str, list[float]]) -> bool:
    return all(v == 0 for v in jog["linear"]) and all(v == 0 for v in jog["angular"])


# pairing -------------------------------------------------------------------------------------


@pytest.mark.parametrize("link", ["/#token=", "/?token="])
def test_token_is_stored_then_removed_from_the_address_bar(
    new_phone: Callable[..., Phone], double: ProtocolDouble, link: str
) -> None:
    p = new_phone()
    p.page.goto(f"{double.url}{link}{TOKEN}")  # as printed (a fragment), or an older link
    p.wait_frames(2)
    assert "token" not in p.page.url
    assert p.sockets and all(TOKEN not in ws.url for ws in p.sockets)  # a subprotocol carries it
    assert p.page.evaluate("localStorage.getItem('wheelarm.token')") == TOKEN
    p.page.goto(f"{double.url}/")  # a later visit from the home-screen icon: no token in the URL
    p.wait_frames(2)
    assert p.page.is_hidden("#pairing")


def test_without_token_no_image_no_socket_and_a_pairing_message(
    new_phone: Callable[..., Phone], double: ProtocolDouble
) -> None:
    p = new_phone()
    p.page.goto(f"{double.url}/")
    p.page.wait_for_selector("#pairing", state="visible")
    assert "QR code" in p.page.inner_text("#pairing")
    assert p.sockets == []
    assert p.attr("video", "data-frame-seq") == ""
    assert double.s.connects == 0


def test_wrong_token_is_rejected_and_forgotten(
    new_phone: Callable[..., Phone], double: ProtocolDouble
) -> None:
    p = new_phone()
    p.page.goto(f"{double.url}/?token=not-the-token")
    p.page.wait_for_selector("#pairing", state="visible")
    assert "not accepted" in p.page.inner_text("#pairing-reason")
    assert p.page.evaluate("localStorage.getItem('wheelarm.token')") is None
    assert p.attr("video", "data-frame-seq") == ""
    assert double.s.connects == 0


def test_pasted_link_pairs_the_phone(
    new_phone: Callable[..., Phone], double: ProtocolDouble
) -> None:
    p = new_phone()
    p.page.goto(f"{double.url}/")
    p.page.fill("#pairing-input", f"http://192.168.1.20:8080/?token={TOKEN}")
    p.page.click("#pairing-form button")
    p.wait_frames(2)
    assert p.page.is_hidden("#pairing")


# layout and pixel mapping ----------------------------------------------------------------------


@pytest.mark.parametrize(
    "viewport", ["phone_portrait", "phone_landscape", "tablet_portrait", "tablet_landscape"]
)
def test_layout_shows_every_control_big_and_the_whole_frame(
    new_phone: Callable[..., Phone], double: ProtocolDouble, viewport: str
) -> None:
    p = new_phone(viewport)
    p.page.goto(f"{double.url}/?token={TOKEN}")
    p.wait_frames(2)
    vw, vh = p.page.viewport_size["width"], p.page.viewport_size["height"]
    boxes = {}
    for testid in TESTIDS:
        box = p.page.locator(f"[data-testid={testid}]").bounding_box()
        assert box is not None and p.page.is_visible(f"[data-testid={testid}]"), testid
        assert box["x"] >= 0 and box["y"] >= 0, testid
        assert box["x"] + box["width"] <= vw + 0.5 and box["y"] + box["height"] <= vh + 0.5, testid
        assert min(box["width"], box["height"]) >= 48, f"{testid} is a small touch target: {box}"
        boxes[testid] = box
    for a in TESTIDS:  # no control hides another
        for b in TESTIDS:
            if a < b and not (a == "status" or b == "status"):
                ba, bb = boxes[a], boxes[b]
                overlap_x = min(ba["x"] + ba["width"], bb["x"] + bb["width"]) - max(
                    ba["x"], bb["x"]
                )
                overlap_y = min(ba["y"] + ba["height"], bb["y"] + bb["height"]) - max(
                    ba["y"], bb["y"]
                )
                assert overlap_x <= 0 or overlap_y <= 0, f"{a} overlaps {b}"
    video = boxes["video"]
    assert video["width"] / video["height"] == pytest.approx(640 / 480, rel=0.01)  # never cropped
    view = p.page.locator("#view").bounding_box()
    assert view is not None
    fills_w = video["width"] >= view["width"] - 1
    fills_h = video["height"] >= view["height"] - 1
    assert fills_w or fills_h, "the picture is smaller than its area allows"


@pytest.mark.parametrize("viewport", ["phone_portrait", "phone_landscape", "tablet_landscape"])
def test_tap_maps_linearly_to_the_pixel_of_the_frame_on_screen(
    new_phone: Callable[..., Phone], double: ProtocolDouble, viewport: str
) -> None:
    double.s.snap_radius_px = 0.0  # no snapping: the preview echoes the tapped pixel
    p = new_phone(viewport)
    p.page.goto(f"{double.url}/?token={TOKEN}")
    p.wait_frames(2)
    scale = 640 / p.video_box()["width"]  # frame pixels per CSS pixel
    # Note the frame number on screen at the instant the finger comes down.
    p.page.evaluate(
        "() => document.addEventListener('pointerdown', () => { window.seqAtTouch ="
        " Number(document.querySelector('[data-testid=video]').dataset.frameSeq); }, true)"
    )
    # Not under the Zoom button (top right): a touch there is the button's.
    for u, v in [(40.0, 30.0), (600.0, 150.0), (333.0, 444.0)]:
        before = len(p.sent_of("target"))
        p.page.touchscreen.tap(*p.video_point(u, v, 640, 480))
        p.page.wait_for_selector("[data-testid=confirm]:not([disabled])")
        sent = p.sent_of("target")[before:]
        assert len(sent) == 1 and sent[0]["confirm"] is False
        assert sent[0]["x"] == pytest.approx(u, abs=scale + 0.1)
        assert sent[0]["y"] == pytest.approx(v, abs=scale + 0.1)
        # The seq sent is the one that was on screen when the finger came down.
        assert sent[0]["frame_seq"] == p.page.evaluate("window.seqAtTouch")
        p.page.click("[data-testid=cancel]")
        p.page.wait_for_selector("[data-testid=confirm]", state="hidden")


def test_tap_on_the_letterbox_bars_selects_nothing(
    new_phone: Callable[..., Phone], double: ProtocolDouble
) -> None:
    double.s.width, double.s.height = 400, 480  # a tall frame: bars on any phone layout
    p = new_phone("phone_landscape")
    p.page.goto(f"{double.url}/?token={TOKEN}")
    p.wait_frames(2)
    view = p.page.locator("#view").bounding_box()
    video = p.video_box()
    assert view is not None and video["x"] - view["x"] > 4, "expected bars beside the picture"
    p.page.touchscreen.tap(view["x"] + 2, view["y"] + view["height"] / 2)
    p.wait_frames(3)
    assert p.sent_of("target") == []


def test_tap_maps_to_a_wide_frame_too(
    new_phone: Callable[..., Phone], double: ProtocolDouble
) -> None:
    double.s.width, double.s.height = 800, 450
    double.s.snap_radius_px = 0.0
    p = new_phone("phone_landscape")
    p.page.goto(f"{double.url}/?token={TOKEN}")
    p.wait_frames(2)
    box = p.video_box()
    assert box["width"] / box["height"] == pytest.approx(800 / 450, rel=0.01)
    p.page.touchscreen.tap(*p.video_point(700, 100, 800, 450))
    wait_commands(double, "target")
    # The double's record, not the page's: the page's frame events reach this thread only when
    # it next calls the browser.
    sent = double.commands_of("target")[-1]
    assert sent["x"] == pytest.approx(700, abs=2) and sent["y"] == pytest.approx(100, abs=2)


# one touch to press ----------------------------------------------------------------------------


def test_tap_preview_snaps_then_confirm_sends_the_snapped_point(
    phone: Phone, double: ProtocolDouble
) -> None:
    phone.page.touchscreen.tap(*phone.video_point(330, 228, 640, 480))  # near the (320, 240) button
    phone.page.wait_for_selector("[data-testid=confirm]:not([disabled])")
    assert phone.page.is_hidden("[data-testid=joystick-translate]")  # the card replaces the sticks
    asked = phone.sent_of("target")[-1]
    phone.page.click("[data-testid=confirm]")
    wait_commands(double, "target", 2)
    confirmed = double.commands_of("target")[-1]
    assert confirmed["confirm"] is True
    assert (confirmed["x"], confirmed["y"]) == (320.0, 240.0)
    assert confirmed["frame_seq"] == asked["frame_seq"]
    phone.wait_attr("status", "data-state", "approaching")
    assert phone.page.is_visible("[data-testid=cancel]")
    assert phone.page.is_visible("#task-steps li.current")
    phone.page.click("[data-testid=cancel]")
    wait_commands(double, "cancel")


def task_title(phone: Phone) -> str:
    return str(phone.page.evaluate("document.getElementById('task-title').textContent"))


def test_a_late_snapped_answer_still_moves_the_open_choice(
    new_phone: Callable[..., Phone], double: ProtocolDouble
) -> None:
    double.s.hold_previews = True  # a server busy with vision work answers late
    p = new_phone()
    p.page.clock.install()
    p.page.goto(f"{double.url}/?token={TOKEN}")
    p.wait_frames(2)
    p.page.clock.pause_at(p.page.evaluate("Date.now()") / 1000 + 0.1)  # seconds
    p.page.touchscreen.tap(*p.video_point(330, 228, 640, 480))  # near the (320, 240) button
    wait_commands(double, "target")
    p.page.clock.run_for(2100)  # past the GUI's wait for an answer
    assert task_title(p) == "Press here? (still looking…)"
    assert p.attr("video", "data-marker") == "preview 330 228"
    p.page.clock.resume()
    double.call(double.release_previews)
    p.page.wait_for_function(
        "document.getElementById('task-title').textContent === 'Press this button?'"
    )
    assert p.attr("video", "data-marker") == "preview 320 240"
    p.page.click("[data-testid=confirm]")
    wait_commands(double, "target", 2)
    confirmed = double.commands_of("target")[-1]
    assert confirmed["confirm"] is True and (confirmed["x"], confirmed["y"]) == (320.0, 240.0)


def test_a_late_answer_to_an_earlier_tap_is_ignored(phone: Phone, double: ProtocolDouble) -> None:
    double.s.hold_previews = True
    phone.page.touchscreen.tap(*phone.video_point(170, 130, 640, 480))  # near (160, 120)
    wait_commands(double, "target")
    phone.page.click("[data-testid=cancel]")
    phone.page.touchscreen.tap(*phone.video_point(470, 350, 640, 480))  # near (480, 360)
    wait_commands(double, "target", 2)
    double.call(double.release_previews)  # both answers arrive now, the stale one first
    phone.page.wait_for_function(
        "document.getElementById('task-title').textContent === 'Press this button?'"
    )
    phone.wait_until(lambda: len(phone.received_of("target_preview")) == 2, "both answers")
    assert phone.attr("video", "data-marker") == "preview 480 360"


def test_cancel_on_the_preview_sends_nothing_and_brings_the_sticks_back(
    phone: Phone, double: ProtocolDouble
) -> None:
    phone.page.touchscreen.tap(*phone.video_point(160, 120, 640, 480))
    phone.page.wait_for_selector("[data-testid=confirm]:not([disabled])")
    phone.page.click("[data-testid=cancel]")
    phone.page.wait_for_selector("[data-testid=joystick-translate]", state="visible")
    assert [m["confirm"] for m in double.commands_of("target")] == [False]
    assert double.commands_of("cancel") == []


def test_stop_goes_over_socket_and_http_and_clears_a_preview(
    phone: Phone, double: ProtocolDouble
) -> None:
    phone.page.touchscreen.tap(*phone.video_point(160, 120, 640, 480))
    phone.page.wait_for_selector("[data-testid=confirm]:not([disabled])")
    phone.page.touchscreen.tap(*phone.center("stop"))
    wait_commands(double, "stop")
    phone.page.wait_for_selector("[data-testid=confirm]", state="hidden")
    assert any(cmd == "stop" for cmd, _ in double.s.http)
    phone.wait_attr("status", "data-state", "stopped")


def test_no_target_is_sent_while_the_picture_is_stale(phone: Phone, double: ProtocolDouble) -> None:
    double.s.frames_on = False
    phone.wait_attr("video", "data-live", "false", 4000)
    assert phone.page.is_visible("#no-image")
    assert "No image" in phone.page.inner_text("#no-image")
    assert "stale" in (phone.attr("video", "class") or "")
    phone.page.touchscreen.tap(*phone.video_point(320, 240, 640, 480))
    phone.page.wait_for_selector("[data-testid=notice]", state="visible")
    assert phone.sent_of("target") == []
    double.s.frames_on = True
    phone.wait_attr("video", "data-live", "true", 4000)
    assert phone.page.is_hidden("#no-image")


# joysticks -------------------------------------------------------------------------------------


def test_both_sticks_at_once_proportional_then_zero_on_release(phone: Phone) -> None:
    tx, ty, tr = phone.stick("joystick-translate")
    rx, ry, rr = phone.stick("joystick-rotate")
    phone.touch("touchStart", [(tx, ty), (rx, ry)])
    phone.touch("touchMove", [(tx + 0.5 * tr, ty), (rx, ry - 0.9 * rr)])
    phone.page.wait_for_function("document.querySelectorAll('.stick.active').length === 2")
    half = phone.wait_jog(lambda j: j["linear"][0] > 0 and j["linear"][2] > 0, "both axes")
    phone.touch("touchMove", [(tx + 0.95 * tr, ty), (rx, ry - 0.9 * rr)])
    full = phone.wait_jog(lambda j: j["linear"][0] > half["linear"][0], "more deflection")
    # translate right = camera +x; rotate stick up = forward, camera +z; speed "Med" = 0.5
    assert half["linear"][0] > 0 and half["linear"][1] == 0 and half["linear"][2] > 0
    assert full["linear"][0] > half["linear"][0] * 1.5  # proportional, not on/off
    assert full["linear"][0] <= 0.5 and full["linear"][2] <= 0.5
    assert full["angular"] == [0, 0, 0]
    phone.touch("touchEnd", [])
    phone.page.wait_for_function("document.querySelectorAll('.stick.active').length === 0")
    assert is_zero(last_jog(phone))


def test_one_finger_up_keeps_the_other_stick_going(phone: Phone) -> None:
    tx, ty, tr = phone.stick("joystick-translate")
    rx, ry, rr = phone.stick("joystick-rotate")
    phone.touch("touchStart", [(tx, ty), (rx, ry)])
    phone.touch("touchMove", [(tx, ty + 0.9 * tr), (rx + 0.9 * rr, ry)])
    # stick down = camera down (+y); rotate stick right = turn right (+ about camera y)
    phone.wait_jog(lambda j: j["linear"][1] > 0 and j["angular"][1] > 0, "both sticks")
    # Lift the rotate finger only (finger id 1; a touchEnd lists the fingers that lift).
    phone.touch("touchEnd", [(rx + 0.9 * rr, ry)], first_id=1)
    phone.wait_jog(
        lambda j: j["angular"] == [0, 0, 0] and j["linear"][1] > 0, "translation goes on alone"
    )
    phone.wait_jog(lambda j: j["linear"][1] > 0, "still streaming")
    phone.touch("touchEnd", [])


def test_dead_zone_ignores_small_deflection(phone: Phone) -> None:
    phone.drag_stick("joystick-translate", 0.1, -0.08)
    phone.wait_until(lambda: len(phone.sent_of("jog")) >= 3, "jog stream")
    assert all(is_zero(j) for j in phone.sent_of("jog"))
    phone.touch("touchEnd", [])


def test_speed_selector_scales_full_deflection(phone: Phone) -> None:
    phone.page.click("button.speed-btn[data-speed='0.25']")
    phone.drag_stick("joystick-translate", 0.0, -1.0)
    # up = camera -y; full deflection at "Slow" is a quarter of the configured jog speed
    phone.wait_jog(lambda j: j["linear"][1] == pytest.approx(-0.25, abs=0.01), "slow jog")
    phone.touch("touchEnd", [])
    assert min(j["linear"][1] for j in phone.sent_of("jog")) >= -0.26
    phone.page.click("button.speed-btn[data-speed='1']")
    phone.drag_stick("joystick-translate", 0.0, -1.0)
    phone.wait_jog(lambda j: j["linear"][1] == pytest.approx(-1.0, abs=0.01), "fast jog")
    phone.touch("touchEnd", [])
    assert phone.page.evaluate("localStorage.getItem('wheelarm.speed')") == "1"


def test_pointercancel_sends_zero(phone: Phone) -> None:
    phone.drag_stick("joystick-rotate", 0.9, 0.0)
    phone.wait_jog(lambda j: j["angular"][1] > 0, "a turn")
    phone.touch("touchCancel", [])
    phone.page.wait_for_function("document.querySelectorAll('.stick.active').length === 0")
    assert is_zero(last_jog(phone))


def test_page_hide_sends_zero_on_both_paths(phone: Phone, double: ProtocolDouble) -> None:
    phone.drag_stick("joystick-translate", 0.9, 0.0)
    phone.wait_jog(lambda j: j["linear"][0] > 0, "a move right")
    phone.page.evaluate(
        "Object.defineProperty(document, 'visibilityState', {value: 'hidden', configurable: true});"
        "document.dispatchEvent(new Event('visibilitychange'))"
    )
    phone.page.wait_for_function("document.querySelectorAll('.stick.active').length === 0")
    assert is_zero(last_jog(phone))
    phone.wait_until(lambda: any(cmd == "jog" for cmd, _ in double.s.http), "HTTP zero jog")
    jog_http = [body for cmd, body in double.s.http if cmd == "jog"]
    assert jog_http and is_zero(jog_http[-1])


def test_no_jog_after_release(phone: Phone) -> None:
    phone.drag_stick("joystick-translate", -0.9, 0.0)
    phone.wait_jog(lambda j: j["linear"][0] < 0, "a move left")
    phone.touch("touchEnd", [])
    phone.page.wait_for_function("document.querySelectorAll('.stick.active').length === 0")
    count = len(phone.sent_of("jog"))
    phone.wait_frames(4)  # a few frames later the stream of commands has stopped
    assert len(phone.sent_of("jog")) == count


# Records every JSON message the page sends with the page's own clock (faked by page.clock).
SEND_LOG_SCRIPT = """
(() => {
  const send = WebSocket.prototype.send;
  window.sentLog = [];
  WebSocket.prototype.send = function (data) {
    if (typeof data === "string") {
      window.sentLog.push({ t: performance.now(), msg: JSON.parse(data) });
    }
    return send.call(this, data);
  };
})();
"""


def test_a_held_stick_streams_at_least_10_hz_of_page_time(
    new_phone: Callable[..., Phone], double: ProtocolDouble
) -> None:
    p = new_phone()
    p.page.add_init_script(SEND_LOG_SCRIPT)
    p.page.clock.install()
    p.page.goto(f"{double.url}/?token={TOKEN}")
    p.wait_frames(2)
    # Page time stands still from here on except when the test moves it.
    p.page.clock.pause_at(p.page.evaluate("Date.now()") / 1000 + 0.1)  # seconds
    cx, cy, r = p.stick("joystick-translate")
    p.touch("touchStart", [(cx + 0.9 * r, cy)])  # held off centre from the first instant
    # (wait_for_function polls on animation frames, which the paused clock holds too)
    assert p.page.evaluate("document.querySelectorAll('.stick.active').length") == 1
    held_from = p.page.evaluate("performance.now()")
    p.page.clock.run_for(1000)
    jogs = p.page.evaluate("window.sentLog.filter(m => m.msg.type === 'jog')")
    held = [j for j in jogs if held_from <= j["t"] <= held_from + 1000]
    assert all(j["msg"]["linear"][0] > 0 for j in held), [(j["t"], j["msg"]) for j in held]
    assert len(held) >= 10, f"{len(held)} jog commands in 1 s of holding the stick"
    times = [j["t"] for j in held]
    # The first jog goes out in the touch's own event, before any page time passes: the GUI
    # adds nothing to the joystick's response (`wheelarm bench jog` times the rest).
    assert times[0] == held_from
    gaps = [b - a for a, b in itertools.pairwise(times)]
    assert max(gaps) <= 100, f"a {max(gaps):.0f} ms gap between jog commands"
    assert times[-1] >= held_from + 900  # still streaming at the end of the second
    p.touch("touchEnd", [])
    assert p.page.evaluate("document.querySelectorAll('.stick.active').length") == 0
    p.page.clock.run_for(1000)
    after = p.page.evaluate("window.sentLog.filter(m => m.msg.type === 'jog')")[len(jogs) :]
    assert len(after) == 1 and is_zero(after[0]["msg"]), after  # one zero, then silence


def test_socket_drop_while_a_stick_is_held_sends_the_zero_jog_over_http(
    phone: Phone, double: ProtocolDouble
) -> None:
    phone.drag_stick("joystick-translate", 0.9, 0.0)
    phone.wait_jog(lambda j: j["linear"][0] > 0, "a move right")
    assert not any(cmd == "jog" for cmd, _ in double.s.http)  # the socket carries the stream
    double.call(double.drop_all)
    phone.page.wait_for_function("document.querySelectorAll('.stick.active').length === 0")
    phone.wait_until(lambda: any(cmd == "jog" for cmd, _ in double.s.http), "HTTP zero jog")
    jog_http = [body for cmd, body in double.s.http if cmd == "jog"]
    assert jog_http == [{"linear": [0, 0, 0], "angular": [0, 0, 0]}]
    phone.touch("touchEnd", [])


# connection, control, power --------------------------------------------------------------------


def test_heartbeat_shows_latency(phone: Phone) -> None:
    phone.page.wait_for_function("/\\d+ ms/.test(document.getElementById('conn-text').textContent)")
    assert phone.received_of("pong")


def test_reconnects_and_releases_the_sticks(phone: Phone, double: ProtocolDouble) -> None:
    phone.drag_stick("joystick-translate", 0.9, 0.0)
    phone.wait_jog(lambda j: j["linear"][0] > 0, "a move right")
    double.call(double.drop_all)
    phone.page.wait_for_function("document.querySelectorAll('.stick.active').length === 0")
    phone.page.wait_for_function("document.body.dataset.connection === 'open'")
    phone.wait_frames(2)
    assert double.s.connects == 2
    phone.touch("touchEnd", [])


def test_second_phone_is_view_only_until_it_takes_over(
    new_phone: Callable[..., Phone], double: ProtocolDouble, phone: Phone
) -> None:
    second = new_phone()
    second.page.goto(f"{double.url}/?token={TOKEN}")
    second.wait_frames(2)
    second.page.wait_for_function("document.body.dataset.controller === 'false'")
    assert second.page.is_visible("[data-testid=takeover]")
    assert phone.page.is_hidden("[data-testid=takeover]")
    # View only: the sticks give way to the take-over banner, a tap selects nothing.
    assert second.page.is_hidden("[data-testid=joystick-translate]")
    assert second.page.is_hidden("[data-testid=joystick-rotate]")
    second.page.touchscreen.tap(*second.video_point(320, 240, 640, 480))
    second.page.wait_for_selector("[data-testid=notice]", state="visible")
    assert second.sent_of("target") == [] and second.sent_of("jog") == []
    assert "View only" in second.page.inner_text("[data-testid=notice]")

    second.page.click("[data-testid=takeover]")
    second.page.wait_for_function("document.body.dataset.controller === 'true'")
    phone.page.wait_for_function("document.body.dataset.controller === 'false'")
    assert phone.page.is_visible("[data-testid=takeover]")
    assert second.page.is_visible("[data-testid=joystick-translate]")
    # STOP works from the phone that is now view-only.
    phone.page.click("[data-testid=stop]")
    wait_commands(double, "stop")


def test_power_button_shows_the_reported_state_not_the_wish(
    phone: Phone, double: ProtocolDouble
) -> None:
    double.s.powered = False
    phone.wait_attr("power", "data-powered", "false")
    assert "OFF" in phone.page.inner_text("[data-testid=power]")
    double.s.powered = True
    phone.wait_attr("power", "data-powered", "true")
    # An arm that ignores the command: the button must keep showing what the arm reports.
    original = double._on_command

    async def ignore_power(cid: int, ws: object, msg: dict) -> None:  # type: ignore[type-arg]
        if msg.get("type") == "power":
            double.s.commands.append((cid, msg))
            return
        await original(cid, ws, msg)  # type: ignore[arg-type]

    double._on_command = ignore_power  # type: ignore[method-assign]
    phone.page.click("[data-testid=power]")
    phone.page.click("[data-testid=power-off-yes]")  # switching off asks first
    wait_commands(double, "power")
    assert double.commands_of("power")[-1]["on"] is False
    phone.wait_frames(5)
    assert phone.attr("power", "data-powered") == "true"
    assert "switching off" in phone.page.inner_text("[data-testid=power]")


def test_status_line_says_what_happens_in_plain_words(phone: Phone, double: ProtocolDouble) -> None:
    status = "[data-testid=status]"
    double.s.state, double.s.camera_m = "approaching", [0.01, -0.02, 0.22]
    phone.wait_attr("status", "data-state", "approaching")
    phone.page.wait_for_function(
        "document.querySelector('[data-testid=status]').innerText.includes('Button 22 cm away')"
    )
    text = phone.page.inner_text(status)
    assert "Moving to the button" in text
    # No jargon: a good map, a trusted scale and no force yet are no news once the arm moves.
    for jargon in ("Map", "Scale", "Target", "Force"):
        assert jargon not in text, text
    double.s.state = "pressing"
    _status_text(phone, "Force 0.0 N")
    double.s.state, double.s.camera_m = "done", None
    double.s.last_task = {"outcome": "done", "reason": None, "duration_s": 14.2}
    phone.wait_attr("status", "data-state", "done")
    assert "Done: pressed the button in 14 s." in phone.page.inner_text(status)
    double.s.state = "idle"
    _status_text(phone, "Ready")
    double.s.state = "done"
    double.s.last_task = {
        "outcome": "done",
        "reason": None,
        "duration_s": 46.4,
        "button": "second from the top on the left",
    }
    main = _status_text(phone, "Done")
    assert main == "Done: pressed the button second from the top on the left in 46 s."
    double.s.state, double.s.fault = "fault", "arm bus timeout"
    double.s.range_status = "no_echo"
    phone.wait_attr("status", "data-state", "fault")
    assert "Problem: arm bus timeout" in _status_text(phone, "Problem")
    assert "fault" in (phone.attr("status", "class") or "")


def test_scale_is_measuring_until_the_server_says_converged(
    phone: Phone, double: ProtocolDouble
) -> None:
    double.s.state = "mapping"
    double.s.scale_samples, double.s.scale_converged = 3, False  # a value, not yet trusted
    _status_text(phone, "Measuring distance: 3 readings")
    assert "Distance measured" not in phone.page.inner_text("[data-testid=status]")
    double.s.scale_samples, double.s.scale_converged = 8, True
    _status_text(phone, "Distance measured")
    # Outside a press the map and its scale are no news at all.
    double.s.state = "idle"
    _status_text(phone, "Ready")
    assert "Distance" not in phone.page.inner_text("[data-testid=status]")


def _status_text(phone: Phone, fragment: str) -> str:
    """Wait until the status line contains ``fragment``; returns its main line."""
    phone.page.wait_for_function(
        "f => document.querySelector('[data-testid=status]').innerText.includes(f)", arg=fragment
    )
    return phone.page.inner_text("#status-main")


def test_status_line_says_why_a_jog_slows_or_stops(phone: Phone, double: ProtocolDouble) -> None:
    double.s.state, double.s.motion_mode, double.s.motion = "jogging", "jog", "ok"
    assert _status_text(phone, "Moving the camera") == "Moving the camera."
    double.s.motion = "decelerate_singularity"
    assert _status_text(phone, "slowing down") == "Arm nearly stretched out: slowing down."
    double.s.motion = "halt_singularity"
    main = _status_text(phone, "will not go further")
    assert main == "Arm stretched out: it will not go further that way — move back."
    double.s.motion = "joint_bound"
    assert _status_text(phone, "joint is at its limit").startswith("A joint is at its limit")
    # Released: the deadman's stale command is the normal rest, nothing to explain.
    double.s.state, double.s.motion = "idle", "stale_command"
    assert _status_text(phone, "Ready") == "Ready: tap a button in the picture."
    text = phone.page.inner_text("[data-testid=status]")
    assert "limit" not in text and "stretched" not in text and "Arm is off" not in text


def test_motion_limits_during_a_press_and_power_loss_are_said_once(
    phone: Phone, double: ProtocolDouble
) -> None:
    double.s.state, double.s.motion_mode = "approaching", "pbvs"
    double.s.motion = "decelerate_singularity"
    # The task keeps the headline; why it slows is a fact beside it.
    assert _status_text(phone, "slowing down") == "Moving to the button…"
    double.s.motion = "unpowered"
    _status_text(phone, "Arm is off (power)")
    # Off at rest: the headline says so already, no second "off" beside it.
    double.s.state, double.s.powered, double.s.motion_mode = "idle", False, "hold"
    main = _status_text(phone, "tap “Arm” to switch it on")
    assert "Arm is off (power)" not in phone.page.inner_text("[data-testid=status]"), main
    # Before the control loop's first cycle motion is null: no words, no script error.
    double.s.powered, double.s.motion = True, None
    assert _status_text(phone, "Ready") == "Ready: tap a button in the picture."
    assert phone.js_errors == []


def test_no_script_errors(phone: Phone) -> None:
    phone.page.touchscreen.tap(*phone.video_point(320, 240, 640, 480))
    phone.page.wait_for_selector("[data-testid=confirm]:not([disabled])")
    phone.page.click("[data-testid=cancel]")
    assert phone.js_errors == []


# issue 18: words that cannot be misread, notices that cover nothing --------------------------


def test_a_new_choice_clears_the_last_failure(phone: Phone, double: ProtocolDouble) -> None:
    double.s.state = "aborted"
    double.s.last_task = {"outcome": "aborted", "reason": "the button moved", "duration_s": 9.0}
    assert _status_text(phone, "Gave up") == "Gave up on the press: the button moved."
    phone.page.touchscreen.tap(*phone.video_point(330, 228, 640, 480))
    phone.page.wait_for_selector("[data-testid=confirm]:not([disabled])")
    assert _status_text(phone, "ring") == "The ring shows the button you chose."
    phone.page.click("[data-testid=cancel]")
    # The server still reports that old outcome; the page no longer shows it as news.
    assert _status_text(phone, "Ready") == "Ready: tap a button in the picture."
    phone.wait_frames(3)
    assert "Gave up" not in phone.page.inner_text("[data-testid=status]")
    # A new outcome is news again.
    double.s.last_task = {"outcome": "aborted", "reason": "no echo", "duration_s": 4.0}
    assert _status_text(phone, "Gave up") == "Gave up on the press: no echo."


def test_a_set_up_step_left_is_said_in_full_once_and_stays_as_a_fact_between_tasks(
    new_phone: Callable[..., Phone], double: ProtocolDouble
) -> None:
    double.s.setup = [
        {
            "name": "calibrate_finger",
            "text": "The finger tip has not been calibrated yet: run wheelarm calibrate finger.",
            "short": "Finger not calibrated",
        }
    ]
    p = new_phone()
    p.page.goto(f"{double.url}/?token={TOKEN}")
    p.page.wait_for_selector("[data-testid=notice]", state="visible")
    assert "wheelarm calibrate finger" in p.page.inner_text("[data-testid=notice]")
    # The chip is there under the notice, and shows once the notice has gone.
    p.page.wait_for_selector("[data-testid=notice]", state="hidden", timeout=10000)
    assert "Finger not calibrated" in p.page.inner_text("#status-details")
    # During a task the press's own facts take the line.
    double.s.state = "approaching"
    _status_text(p, "Moving to the button")
    p.wait_frames(3)
    assert "Finger not calibrated" not in p.page.inner_text("#status-details")


def test_a_new_choice_clears_a_notice(phone: Phone, double: ProtocolDouble) -> None:
    double.s.frames_on = False
    phone.wait_attr("video", "data-live", "false", 4000)
    phone.page.touchscreen.tap(*phone.video_point(320, 240, 640, 480))
    phone.page.wait_for_selector("[data-testid=notice]", state="visible")
    double.s.frames_on = True
    phone.wait_attr("video", "data-live", "true", 4000)
    phone.page.touchscreen.tap(*phone.video_point(320, 240, 640, 480))
    phone.page.wait_for_selector("[data-testid=notice]", state="hidden")


@pytest.mark.parametrize("viewport", ["phone_portrait", "phone_landscape", "tablet_landscape"])
def test_a_notice_stands_in_the_status_box_and_covers_no_control(
    new_phone: Callable[..., Phone], double: ProtocolDouble, viewport: str
) -> None:
    double.s.powered = False
    p = new_phone(viewport)
    p.page.goto(f"{double.url}/?token={TOKEN}")
    p.wait_frames(2)
    p.wait_attr("power", "data-powered", "false")
    p.page.touchscreen.tap(*p.video_point(320, 240, 640, 480))
    p.page.wait_for_selector("[data-testid=notice]", state="visible")
    assert "Switch the arm on first" in p.page.inner_text("[data-testid=notice]")
    notice = _box(p, "[data-testid=notice]")
    status = _box(p, "[data-testid=status]")
    assert status["x"] <= notice["x"] and _right(notice) <= _right(status)
    assert status["y"] <= notice["y"] and _bottom(notice) <= _bottom(status)
    for testid in TESTIDS:
        if testid != "status":
            assert _apart(notice, _box(p, f"[data-testid={testid}]")), f"the notice covers {testid}"


def _box(phone: Phone, selector: str) -> dict[str, float]:
    box = phone.page.locator(selector).bounding_box()
    assert box is not None, f"{selector} is not laid out"
    return box


def _right(box: dict[str, float]) -> float:
    return box["x"] + box["width"]


def _bottom(box: dict[str, float]) -> float:
    return box["y"] + box["height"]


def _apart(a: dict[str, float], b: dict[str, float]) -> bool:
    """Whether two boxes do not overlap (touching edges is apart)."""
    apart_x = b["x"] >= _right(a) or a["x"] >= _right(b)
    apart_y = b["y"] >= _bottom(a) or a["y"] >= _bottom(b)
    return apart_x or apart_y


@pytest.mark.parametrize("viewport", ["phone_portrait", "phone_landscape"])
def test_pair_shows_the_code_for_another_phone_over_the_picture_only(
    new_phone: Callable[..., Phone], double: ProtocolDouble, viewport: str
) -> None:
    link = f"http://192.168.1.37:8080/#token={TOKEN}"
    double.s.pairing_link = link
    p = new_phone(viewport)
    p.page.goto(f"{double.url}/?token={TOKEN}")
    p.wait_frames(2)
    p.page.click("[data-testid=pair]")
    p.page.wait_for_selector("[data-testid=pair-qr]", state="visible")
    assert "other phone's camera" in p.page.inner_text("[data-testid=pair-card]")
    for part in ["pair-title", "pair-text", "pair-close"]:
        box = _box(p, f"#{part}")
        inside = _box(p, "[data-testid=pair-card]")
        assert inside["y"] <= box["y"] and _bottom(box) <= _bottom(inside), f"{part} overflows"
    text, close = _box(p, "#pair-text"), _box(p, "#pair-close")
    assert _bottom(_box(p, "#pair-title")) <= text["y"] and _bottom(text) <= close["y"], (
        "the card's words overlap"
    )
    shown = p.page.get_attribute("[data-testid=pair-qr]", "src")
    assert shown is not None and decode(svg_light_modules(shown)) == link
    card = _box(p, "[data-testid=pair-card]")
    for testid in ["stop", "status", "joystick-translate", "power"]:
        assert _apart(card, _box(p, f"[data-testid={testid}]")), f"the card covers {testid}"
    qr = _box(p, "[data-testid=pair-qr]")
    assert qr["width"] >= 120, "a code this small is hard to scan from another phone"
    p.page.click("[data-testid=pair-close]")
    p.page.wait_for_selector("[data-testid=pair-card]", state="hidden")
    assert p.page.evaluate("document.activeElement.id") == "pair"


def test_pair_says_why_there_is_no_code(phone: Phone, double: ProtocolDouble) -> None:
    double.s.pairing_link = None
    phone.page.click("[data-testid=pair]")
    phone.page.wait_for_function(
        "document.getElementById('pair-text').textContent.startsWith('No code to show')"
    )
    assert not phone.page.is_visible("[data-testid=pair-qr]")


TASK_CARD = ["task-title", "confirm", "confirm-hold", "confirm-knock", "cancel"]


@pytest.mark.parametrize("viewport", list(VIEWPORTS))
def test_the_confirm_card_fits_its_place_and_covers_nothing(
    new_phone: Callable[..., Phone], double: ProtocolDouble, viewport: str
) -> None:
    p = new_phone(viewport)
    p.page.goto(f"{double.url}/?token={TOKEN}")
    p.wait_frames(2)
    p.page.touchscreen.tap(*p.video_point(330, 228, 640, 480))
    p.page.wait_for_selector("[data-testid=confirm]:not([disabled])")
    controls = _box(p, "#controls")
    outside = ["stop", "status", "video"]
    for part in TASK_CARD:
        box = _box(p, f"#{part}")
        assert controls["y"] <= box["y"] and _bottom(box) <= _bottom(controls) + 0.5, (
            f"{part} sticks out of the controls' place"
        )
        assert box["height"] >= 44 or part == "task-title", f"{part} is too small to hit"
        for testid in outside:
            assert _apart(box, _box(p, f"[data-testid={testid}]")), f"{part} covers {testid}"


@pytest.mark.parametrize("viewport", ["phone_portrait", "phone_landscape"])
def test_a_long_reason_wraps_and_shows_whole_with_stop_on_screen(
    new_phone: Callable[..., Phone], double: ProtocolDouble, viewport: str
) -> None:
    reason = (
        "the distance sensor gets no echo from the panel: check that nothing covers it, "
        "and that the panel is 20–50 cm away"
    )
    double.s.state = "aborted"
    double.s.last_task = {"outcome": "aborted", "reason": reason, "duration_s": 31.0}
    p = new_phone(viewport)
    p.page.goto(f"{double.url}/?token={TOKEN}")
    p.wait_frames(2)
    main = _status_text(p, "Gave up")
    assert main == f"Gave up on the press: {reason}."
    assert p.page.locator("#status").evaluate("el => el.scrollHeight <= el.clientHeight + 1")
    stop = _box(p, "[data-testid=stop]")
    assert _bottom(stop) <= p.page.viewport_size["height"] + 0.5
    assert min(stop["width"], stop["height"]) >= 48


def test_the_status_says_when_the_arm_waits_instead_of_moving(
    phone: Phone, double: ProtocolDouble
) -> None:
    double.s.state, double.s.camera_m = "approaching", [0.01, -0.02, 0.22]
    double.s.motion_mode, double.s.motion = "pbvs", "waiting_for_vision"
    # The headline stays the step; the vision holding the arm back is one steady fact below.
    assert _status_text(phone, "Slowed by the camera") == "Moving to the button…"
    double.s.motion, double.s.vision_fps = "slow_vision", 6.2
    phone.wait_frames(5)
    assert _status_text(phone, "Slowed by the camera") == "Moving to the button…"
    double.s.motion = "ok"
    phone.wait_frames(5)  # a cycle at the usual pace does not take the fact away at once
    assert phone.page.inner_text("[data-testid=status]").count("Slowed by the camera") == 1
    # A computer too busy for the usual pace says so, steadily, once that has held a moment.
    double.s.task = {"action": "press", "label": "Press", "knocked": 0, "busy": True}
    assert _status_text(phone, "busy") == "The computer is busy: going slowly…"
    double.s.motion = "waiting_for_vision"
    phone.wait_frames(5)
    assert phone.page.inner_text("#status-main") == "The computer is busy: going slowly…"
    assert "Slowed by the camera" not in phone.page.inner_text("[data-testid=status]")
    double.s.task = None
    double.s.motion = "ok"
    assert _status_text(phone, "Moving") == "Moving to the button…"
    # Mapping waits for the distance sensor: its trouble, or the scale it still measures.
    double.s.state, double.s.motion_mode, double.s.motion = "mapping", "guarded", "ok"
    double.s.range_status = "no_echo"
    assert _status_text(phone, "sensor") == "Waiting for the distance sensor: no echo…"
    assert phone.page.inner_text("[data-testid=status]").count("echo") == 1
    double.s.range_status = "ok"
    double.s.scale_samples, double.s.scale_converged = 2, False
    main = _status_text(phone, "measure the wall")
    assert main == "Waiting for the distance sensor to measure the wall…"
    double.s.scale_samples, double.s.scale_converged = 9, True
    phone.page.wait_for_function(
        "document.getElementById('status-main').textContent === 'Measuring the wall…'"
    )
