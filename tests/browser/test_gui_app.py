"""The phone GUI against the real app on the simulator: issue 5's "Must show" list."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest
from a11y import problems_in_every_viewport
from app_server import AppServer, button_radius_px, camera_pose, running_app
from gui_helpers import VIEWPORTS, Phone

pytestmark = pytest.mark.browser

TOKEN = "gui-app-test-token"
TASK_STATES = {"selecting", "mapping", "approaching", "pressing", "retracting"}
FOCAL_PX = 500.0  # config.yaml camera_model.fx (nominal; the sim's true focal differs by ~1 %)
A11Y_VIEWPORTS = ("phone_tall", "phone_landscape", "tablet_tall")


@pytest.fixture(scope="module")
def app() -> Iterator[AppServer]:
    yield from running_app(TOKEN)


@pytest.fixture
def ready(app: AppServer) -> AppServer:
    """No task running, arm powered: every test starts from the same place."""
    status = app.status()
    if status["state"] in TASK_STATES or status["state"] == "jogging":
        app.post("/api/stop")
    if not status["powered"]:
        app.post("/api/power", {"on": True})
    return app


def open_phone(new_phone: Callable[..., Phone], app: AppServer, viewport: str = "") -> Phone:
    phone = new_phone(viewport) if viewport else new_phone()
    phone.page.goto(f"{app.url}/?token={TOKEN}")
    phone.wait_frames(3)
    phone.page.wait_for_function("document.body.dataset.controller !== 'unknown'")
    return phone


def skip_if_not_built(phone: Phone, command: str) -> None:
    """The server answers 'not built yet' while its side of a feature is missing."""
    for msg in phone.received_of("error"):
        if msg.get("command") == command and "not built" in str(msg.get("message")):
            pytest.skip(f"server: {msg['message']}")


def visible_button(truth: dict[str, Any], margin_px: float = 60.0) -> dict[str, Any]:
    """The visible button nearest the image centre, well inside the frame."""
    inside = [
        b
        for b in truth["buttons"]
        if b["pixel"] is not None
        and margin_px < b["pixel"][0] < 640 - margin_px
        and margin_px < b["pixel"][1] < 480 - margin_px
    ]
    assert inside, "no button is in view at the home pose"
    return min(inside, key=lambda b: (b["pixel"][0] - 320) ** 2 + (b["pixel"][1] - 240) ** 2)


def nearest_button(truth: dict[str, Any], pixel: list[float]) -> dict[str, Any]:
    seen = [b for b in truth["buttons"] if b["pixel"] is not None]
    return min(
        seen, key=lambda b: (b["pixel"][0] - pixel[0]) ** 2 + (b["pixel"][1] - pixel[1]) ** 2
    )


def wait_still(app: AppServer, sim_s: float = 0.5) -> float:
    """Camera travel (m) over ``sim_s`` of simulated time, measured after the call."""
    before = camera_pose(app.truth())[:3, 3]
    after = camera_pose(app.wait_sim_time(sim_s))[:3, 3]
    return float(np.linalg.norm(after - before))


# pairing and the live picture ------------------------------------------------------------------


def test_page_loads_with_the_token_and_the_image_is_live(
    new_phone: Callable[..., Phone], ready: AppServer
) -> None:
    phone = open_phone(new_phone, ready)
    assert "token" not in phone.page.url
    first = int(phone.attr("video", "data-frame-seq") or -1)
    later = phone.wait_frames(10)
    assert later >= first + 10
    # The number on screen is a real camera frame number, close to the server's newest.
    assert abs(ready.status()["frame_seq"] - later) < 60
    assert phone.attr("power", "data-powered") == "true"
    assert phone.page.inner_text("[data-testid=status]").strip()
    assert phone.js_errors == []


def test_without_the_token_no_image_and_no_control(
    new_phone: Callable[..., Phone], ready: AppServer
) -> None:
    phone = new_phone()
    phone.page.goto(f"{ready.url}/")
    phone.page.wait_for_selector("#pairing", state="visible")
    assert "QR code" in phone.page.inner_text("#pairing")
    assert phone.sockets == [] and phone.attr("video", "data-frame-seq") == ""
    for method, path in [
        ("GET", "/api/status"),
        ("GET", "/snapshot.jpg"),
        ("GET", "/stream.mjpg"),
        ("GET", "/ws"),
        ("POST", "/api/power"),
        ("POST", "/api/jog"),
        ("POST", "/api/target"),
    ]:
        body = None if method == "GET" else {}
        status, _ = ready.request(method, path, body, token=None)
        assert status == 401, f"{method} {path} without token: {status}"
        status, _ = ready.request(method, path, body, token="wrong")
        assert status == 401, f"{method} {path} with a wrong token: {status}"


def test_camera_freeze_is_shown_as_no_image_not_as_a_live_picture(
    new_phone: Callable[..., Phone], ready: AppServer
) -> None:
    phone = open_phone(new_phone, ready)
    # The simulator's faults are the controller's to inject: the test speaks for its phone.
    key = phone.received_of("hello")[-1]["client_key"]
    fault = {"kind": "camera_freeze", "duration_s": 3.0}
    status, body = ready.post("/api/sim/fault", fault, client_key=key)
    assert status == 200, body
    phone.wait_attr("video", "data-live", "false", 5000)
    assert "No image" in phone.page.inner_text("#no-image")
    phone.wait_attr("video", "data-live", "true", 15000)


# one touch to press ----------------------------------------------------------------------------


def test_tap_on_a_button_previews_that_button(
    new_phone: Callable[..., Phone], ready: AppServer
) -> None:
    phone = open_phone(new_phone, ready)
    truth = ready.truth()
    button = visible_button(truth)
    radius_px = button_radius_px(truth, button, FOCAL_PX)
    u, v = button["pixel"]
    # A tremor-sized miss: 60 % of the radius off centre still selects the button.
    phone.page.touchscreen.tap(*phone.video_point(u + 0.6 * radius_px, v, 640, 480))
    phone.wait_until(lambda: phone.received_of("target_preview"), "the server's preview", 10)
    preview = phone.received_of("target_preview")[-1]
    assert preview["snapped"] is True, preview
    miss = np.hypot(preview["x"] - u, preview["y"] - v)
    assert miss < 3.0, f"snapped {miss:.1f} px from the button centre (radius {radius_px:.1f})"
    phone.page.wait_for_function(
        "document.getElementById('task-title').textContent === 'Press this button?'"
    )
    marker = (phone.attr("video", "data-marker") or "").split()
    assert marker[0] == "preview"
    assert np.hypot(float(marker[1]) - u, float(marker[2]) - v) < 3.0
    phone.page.click("[data-testid=cancel]")


def test_confirmed_tap_starts_a_task_aimed_at_that_button(
    new_phone: Callable[..., Phone], ready: AppServer
) -> None:
    phone = open_phone(new_phone, ready)
    truth = ready.truth()
    button = visible_button(truth)
    phone.page.touchscreen.tap(*phone.video_point(*button["pixel"], 640, 480))
    phone.page.wait_for_selector("[data-testid=confirm]:not([disabled])")
    phone.page.click("[data-testid=confirm]")
    phone.wait_until(
        lambda: phone.received_of("target_started") or phone.received_of("error"),
        "the server's answer to the confirm",
        10,
    )
    skip_if_not_built(phone, "target")
    assert not phone.received_of("error"), phone.received_of("error")
    phone.page.wait_for_function(
        "['selecting','mapping','approaching','pressing','retracting']"
        ".includes(document.querySelector('[data-testid=status]').dataset.state)"
    )
    assert phone.page.is_visible("[data-testid=cancel]")
    # Aimed at that button: the tracked target pixel is on it in the current frame (the
    # tracker reports a pixel once it has locked on, a moment after the task starts).
    status: dict[str, Any] = {}

    def tracked() -> bool:
        nonlocal status
        status = ready.status()
        return status["target"]["pixel"] is not None

    phone.wait_until(tracked, "the task's tracked target pixel", 20)
    truth = ready.truth()
    assert nearest_button(truth, status["target"]["pixel"])["id"] == button["id"]
    ready.post("/api/stop")


def test_stop_halts_a_running_task(new_phone: Callable[..., Phone], ready: AppServer) -> None:
    phone = open_phone(new_phone, ready)
    button = visible_button(ready.truth())
    phone.page.touchscreen.tap(*phone.video_point(*button["pixel"], 640, 480))
    phone.page.wait_for_selector("[data-testid=confirm]:not([disabled])")
    phone.page.click("[data-testid=confirm]")
    phone.wait_until(
        lambda: phone.received_of("target_started") or phone.received_of("error"),
        "the server's answer to the confirm",
        10,
    )
    skip_if_not_built(phone, "target")
    phone.page.wait_for_function(
        "['mapping','approaching','pressing'].includes("
        "document.querySelector('[data-testid=status]').dataset.state)",
        timeout=30000,
    )
    phone.page.touchscreen.tap(*phone.center("stop"))
    phone.wait_attr("status", "data-state", "stopped")
    assert ready.status()["state"] == "stopped"
    assert wait_still(ready) < 0.001, "the arm still moves after STOP"


# joysticks -------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("testid", "fx", "fy", "axis", "sign"),
    [
        ("joystick-translate", 0.9, 0.0, 0, 1.0),  # right: camera +x
        ("joystick-translate", 0.0, -0.9, 1, -1.0),  # up: camera -y
        ("joystick-rotate", 0.0, -0.9, 2, 1.0),  # up: forward, camera +z
    ],
)
def test_dragging_a_joystick_moves_the_camera_that_way_and_release_stops_it(
    new_phone: Callable[..., Phone],
    ready: AppServer,
    testid: str,
    fx: float,
    fy: float,
    axis: int,
    sign: float,
) -> None:
    phone = open_phone(new_phone, ready)
    start = camera_pose(ready.truth())
    phone.drag_stick(testid, fx, fy)
    phone.wait_jog(lambda j: any(j["linear"]) or any(j["angular"]), "a jog command")

    def moved() -> bool:
        skip_if_not_built(phone, "jog")
        now = camera_pose(ready.truth())
        return bool(np.linalg.norm(now[:3, 3] - start[:3, 3]) > 0.01)

    phone.wait_until(moved, "the camera to move 1 cm", 15)
    phone.touch("touchEnd", [])
    phone.page.wait_for_function("document.querySelectorAll('.stick.active').length === 0")
    travel_start = camera_pose(ready.truth())[:3, 3] - start[:3, 3]
    in_camera = start[:3, :3].T @ travel_start
    assert sign * in_camera[axis] > 0.8 * np.linalg.norm(in_camera), (
        f"camera moved {in_camera} (camera frame) for {testid} ({fx}, {fy})"
    )
    # Released: the jog deadman and the zero command leave the camera still.
    ready.wait_sim_time(0.4)
    assert wait_still(ready) < 0.001, "the arm still moves after the stick was released"


def test_rotate_stick_sideways_turns_the_view(
    new_phone: Callable[..., Phone], ready: AppServer
) -> None:
    phone = open_phone(new_phone, ready)
    start = camera_pose(ready.truth())
    phone.drag_stick("joystick-rotate", 0.9, 0.0)

    def optical_axis_in_start_frame() -> np.ndarray:
        skip_if_not_built(phone, "jog")
        now = camera_pose(ready.truth())
        return start[:3, :3].T @ now[:3, 2]

    # Turn right: the optical axis swings towards the start view's +x (its right).
    phone.wait_until(lambda: optical_axis_in_start_frame()[0] > 0.02, "the view to turn right", 15)
    phone.touch("touchEnd", [])
    axis = optical_axis_in_start_frame()
    assert axis[0] > 3 * abs(axis[1]), f"turned about the wrong axis: {axis}"
    ready.wait_sim_time(0.4)
    before = camera_pose(ready.truth())[:3, 2]
    after = camera_pose(ready.wait_sim_time(0.5))[:3, 2]
    assert float(np.linalg.norm(after - before)) < 0.002, "still turning after release"


def test_stop_halts_a_jog(new_phone: Callable[..., Phone], ready: AppServer) -> None:
    phone = open_phone(new_phone, ready)
    start = camera_pose(ready.truth())[:3, 3]
    phone.drag_stick("joystick-translate", 0.9, 0.0)

    def moved() -> bool:
        skip_if_not_built(phone, "jog")
        return bool(np.linalg.norm(camera_pose(ready.truth())[:3, 3] - start) > 0.005)

    phone.wait_until(moved, "the camera to move", 15)
    phone.page.click("[data-testid=stop]")  # another finger, while the stick is still held
    phone.wait_attr("status", "data-state", "stopped")
    assert wait_still(ready) < 0.001
    phone.touch("touchEnd", [])


def test_a_held_arrow_key_moves_the_camera_and_its_release_stops_it(
    new_phone: Callable[..., Phone], ready: AppServer
) -> None:
    phone = open_phone(new_phone, ready)
    start = camera_pose(ready.truth())
    phone.page.focus("[data-testid=joystick-translate]")
    phone.page.keyboard.down("ArrowRight")

    def moved() -> bool:
        skip_if_not_built(phone, "jog")
        return bool(np.linalg.norm(camera_pose(ready.truth())[:3, 3] - start[:3, 3]) > 0.01)

    phone.wait_until(moved, "the camera to move 1 cm", 15)
    phone.page.keyboard.up("ArrowRight")
    phone.page.wait_for_function("document.querySelectorAll('.stick.active').length === 0")
    travel = start[:3, :3].T @ (camera_pose(ready.truth())[:3, 3] - start[:3, 3])
    assert travel[0] > 0.8 * np.linalg.norm(travel), f"camera moved {travel} (camera frame)"
    ready.wait_sim_time(0.4)
    assert wait_still(ready) < 0.001, "the arm still moves after the key was let go"


# control and power -----------------------------------------------------------------------------


def test_second_phone_is_view_only_until_it_takes_over(
    new_phone: Callable[..., Phone], ready: AppServer
) -> None:
    first = open_phone(new_phone, ready)
    second = open_phone(new_phone, ready)
    assert first.page.evaluate("document.body.dataset.controller") == "true"
    assert second.page.evaluate("document.body.dataset.controller") == "false"
    assert second.page.is_visible("[data-testid=takeover]")
    button = visible_button(ready.truth())
    second.page.touchscreen.tap(*second.video_point(*button["pixel"], 640, 480))
    second.page.wait_for_selector("[data-testid=notice]", state="visible")
    assert "View only" in second.page.inner_text("[data-testid=notice]")
    assert second.sent_of("target") == [] and second.page.is_hidden("[data-testid=confirm]")
    # The server refuses a view-only command even if a client sends it anyway.
    second.page.evaluate(
        "new Promise(done => {"
        f" const ws = new WebSocket(`ws://${{location.host}}/ws?token={TOKEN}`);"
        " ws.onmessage = e => { const m = JSON.parse(e.data);"
        "  if (m.type === 'hello') ws.send(JSON.stringify({type: 'power', on: false}));"
        "  if (m.type === 'error') { ws.close(); done(m.message); } }; })"
    )
    assert ready.status()["powered"] is True

    second.page.click("[data-testid=takeover]")
    second.page.wait_for_function("document.body.dataset.controller === 'true'")
    first.page.wait_for_function("document.body.dataset.controller === 'false'")
    assert first.page.is_visible("[data-testid=takeover]")
    second.page.touchscreen.tap(*second.video_point(*button["pixel"], 640, 480))
    second.page.wait_for_selector("[data-testid=confirm]:not([disabled])")
    second.page.click("[data-testid=cancel]")
    # STOP is taken from every paired phone, in control or not.
    first.page.click("[data-testid=stop]")
    first.wait_attr("status", "data-state", "stopped")


def test_power_button_follows_the_arm(new_phone: Callable[..., Phone], ready: AppServer) -> None:
    phone = open_phone(new_phone, ready)
    phone.wait_attr("power", "data-powered", "true")
    # Switched off by a script speaking for this phone: the button must follow the arm.
    key = phone.received_of("hello")[-1]["client_key"]
    assert ready.post("/api/power", {"on": False})[0] == 403  # not for a script on its own
    assert ready.post("/api/power", {"on": False}, client_key=key)[0] == 200
    phone.wait_attr("power", "data-powered", "false")
    assert "OFF" in phone.page.inner_text("[data-testid=power]")
    phone.page.click("[data-testid=power]")
    phone.wait_attr("power", "data-powered", "true")
    assert ready.status()["powered"] is True


def test_the_real_status_has_no_accessibility_problem(
    new_phone: Callable[..., Phone], ready: AppServer
) -> None:
    """The simulator's status carries more facts (health, warnings) than the protocol double's.

    One page at each size in turn (the phone turned, a tablet): the same browser context
    resized, so the page is loaded once, not once per size."""
    phone = open_phone(new_phone, ready, A11Y_VIEWPORTS[0])
    phone.page.wait_for_function("document.getElementById('status-details').children.length > 0")
    problems = problems_in_every_viewport(
        phone.page, {name: VIEWPORTS[name] for name in A11Y_VIEWPORTS}
    )
    assert problems == [], "\n".join(problems)


def test_the_pairing_token_is_nowhere_in_the_log_after_a_gui_session(
    new_phone: Callable[..., Phone], ready: AppServer
) -> None:
    phone = open_phone(new_phone, ready)  # the pairing link, with the token in it
    button = visible_button(ready.truth())
    phone.page.touchscreen.tap(*phone.video_point(*button["pixel"], 640, 480))
    phone.wait_until(lambda: phone.received_of("target_preview"), "the server's preview", 10)
    phone.page.click("[data-testid=cancel]")
    phone.page.click("[data-testid=power]")  # the socket's commands and REST's second path
    phone.page.click("[data-testid=power-off-yes]")
    phone.wait_attr("power", "data-powered", "false")
    phone.page.click("[data-testid=stop]")
    phone.page.reload()  # a second socket, from storage this time
    phone.wait_frames(2)
    phone.page.click("[data-testid=power]")
    phone.wait_attr("power", "data-powered", "true")
    log = "".join(ready.output)
    assert "GET /ws" in log and "POST /api/stop" in log  # the access log is in there
    assert ready.token not in log
    # Nothing the page asks for is missing (a browser asks for /favicon.ico without an icon).
    assert '" 404 ' not in log, [line for line in ready.output if '" 404 ' in line]
    assert "token=" not in phone.page.url  # nor in the address bar for the next screenshot
