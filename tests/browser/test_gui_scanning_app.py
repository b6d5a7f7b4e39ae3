"""Issue 18: with Tab and Space alone, a switch user scans to a button of the real app on the
simulator, chooses it, confirms it, and the simulated panel registers that button's press."""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest
from app_server import AppServer, running_app
from gui_helpers import Phone

pytestmark = pytest.mark.browser

TOKEN = "scanning-app-token"
PRESS_WAIT_S = 180.0  # a lockstep press takes 20–40 s of wall time on a busy 2-core machine


@pytest.fixture(scope="module")
def app() -> Iterator[AppServer]:
    # Lockstep: the press waits for the vision however busy the machine is. Half the camera's
    # frames (as on a loaded Pi) and a third of the stream's halve the press's wall time.
    overrides = ("sim.clock=lockstep", "sim.camera_fps=15", "web.stream_fps=5")
    yield from running_app(TOKEN, overrides)


def nearest_button(truth: dict[str, Any], pixel: tuple[float, float]) -> dict[str, Any]:
    seen = [b for b in truth["buttons"] if b["pixel"] is not None]
    return min(
        seen, key=lambda b: float(np.hypot(b["pixel"][0] - pixel[0], b["pixel"][1] - pixel[1]))
    )


def wait_for_press(app: AppServer) -> dict[str, Any]:
    """The simulator's truth once it registers a press (polled gently: the app needs the CPU)."""
    deadline = time.monotonic() + PRESS_WAIT_S
    while True:
        truth = app.truth()
        if any(p["registered"] for p in truth["presses"]):
            return truth
        assert time.monotonic() < deadline, f"no press registered: {app.status()['last_task']}"
        time.sleep(0.5)


def test_tab_and_space_alone_scan_choose_and_press_a_button(
    new_phone: Callable[..., Phone], app: AppServer
) -> None:
    if not app.status()["powered"]:
        app.post("/api/power", {"on": True})
    phone = new_phone("phone_tall")
    phone.page.goto(f"{app.url}/#token={TOKEN}")
    phone.wait_frames(3)
    phone.page.wait_for_function("document.body.dataset.controller === 'true'")
    phone.wait_attr("power", "data-powered", "true")
    keys = phone.page.keyboard
    for _ in range(4):  # Pair, Arm power, Zoom, Scan
        keys.press("Tab")
    assert phone.page.evaluate("document.activeElement.dataset.testid") == "scan"
    keys.press("Space")
    phone.page.wait_for_function("document.querySelector('[data-testid=video]').dataset.highlight")
    keys.press("Space")  # take the button on offer, whichever it is now
    phone.page.wait_for_selector("[data-testid=confirm]:not([disabled])")
    asked = phone.sent_of("target")[-1]
    preview = phone.received_of("target_preview")[-1]
    chosen = (preview["x"], preview["y"])
    truth = app.truth()
    button = nearest_button(truth, chosen)
    assert float(np.hypot(button["pixel"][0] - chosen[0], button["pixel"][1] - chosen[1])) < 3.0
    assert asked["confirm"] is False and "snap_radius_px" in asked
    assert phone.page.is_visible("[data-testid=confirm-crop]")
    # The scan named the button it offered by its place, as the server's list names it (the
    # app reads no simulator truth: it has no label, only where the button is among the others).
    offered = re.fullmatch(
        r"The button (.+) \((\d+) of (\d+)\): Space or Enter chooses it\.",
        phone.page.inner_text("[data-testid=scan-text]"),
    )
    assert offered, phone.page.inner_text("[data-testid=scan-text]")
    name = offered.group(1)
    listed = app.get(f"/api/buttons?frame_seq={asked['frame_seq']}")["buttons"]
    assert listed[int(offered.group(2)) - 1]["name"] == name

    keys.press("Space")  # and press it
    truth = wait_for_press(app)
    hits = [p for p in truth["presses"] if p["registered"]]
    assert [p["button"] for p in hits] == [button["id"]], truth["presses"]
    assert not truth["collisions"], truth["collisions"]
    assert phone.js_errors == []
    # The done message names the same button.
    phone.wait_attr("status", "data-state", "done", int(PRESS_WAIT_S * 1000))
    done = phone.page.inner_text("#status-main")
    assert re.fullmatch(rf"Done: pressed the button {re.escape(name)} in \d+ s\.", done), done
    assert phone.js_errors == []
