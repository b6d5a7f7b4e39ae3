"""The real app on the simulator: a jog into the stretched-out arm is explained on the phone."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest
from app_server import AppServer, running_app
from gui_helpers import Phone

pytestmark = pytest.mark.browser

TOKEN = "gui-motion-test-token"
HALT_WORDS = "Arm stretched out: it will not go further that way — move back."
STATUS_TEXT = "document.querySelector('#status-main').innerText"


@pytest.fixture(scope="module")
def app() -> Iterator[AppServer]:
    # Its own server: the jog leaves the arm stretched out, which the other GUI tests must not
    # inherit. A faster jog reaches the singularity (~0.45 m straight up) in ~3 s.
    yield from running_app(TOKEN, ("control.jog_linear_speed_mps=0.2",))


def test_jogging_up_into_the_stretched_out_arm_says_move_back(
    new_phone: Callable[..., Phone], app: AppServer
) -> None:
    phone = new_phone()
    phone.page.goto(f"{app.url}/?token={TOKEN}")
    phone.wait_frames(3)
    phone.page.wait_for_function("document.body.dataset.controller === 'true'")
    phone.drag_stick("joystick-translate", 0.0, -1.0)  # full up, held
    phone.page.wait_for_function(f"{STATUS_TEXT}.includes('will not go further')", timeout=30000)
    status = app.status()
    assert status["state"] == "jogging" and status["motion"]["motion"] == "halt_singularity"
    assert abs(status["joints_rad"][2]) < 0.4  # the elbow nearly straight
    assert phone.page.inner_text("#status-main") == HALT_WORDS
    # Let go: the arm rests (stale command after the deadman) and the words go away.
    phone.touch("touchEnd", [])
    phone.page.wait_for_function(f"{STATUS_TEXT}.startsWith('Ready')")
    assert "stretched" not in phone.page.inner_text("[data-testid=status]")
    assert app.status()["motion"]["motion"] == "stale_command"
    assert phone.js_errors == []
