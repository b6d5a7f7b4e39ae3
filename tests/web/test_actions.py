"""Issue 26: a target's action (press, hold, knock) over REST and the WebSocket."""

from __future__ import annotations

from typing import Any

import pytest

from tests.web.conftest import Harness
from tests.web.test_buttons import WALL_PX, _lowest_left_button
from tests.web.test_ws import connect, next_json
from wheelarm.vision.button_choice import NO_BUTTON

REFUSED = [
    ({"action": "poke"}, "unknown action 'poke': say press, hold or knock"),
    ({"action": "hold", "hold_s": 0.2}, "a hold lasts 0.5 to 10 s (got 0.2 s)"),
    ({"action": "hold", "hold_s": 11}, "a hold lasts 0.5 to 10 s (got 11 s)"),
    ({"action": "knock", "knocks": 0}, "a knock is 1 to 5 taps (got 0)"),
    ({"action": "knock", "knocks": 6}, "a knock is 1 to 5 taps (got 6)"),
    ({"action": "press", "hold_s": 2.0}, "hold_s goes with the action hold, not press"),
    ({"action": "hold", "knocks": 2}, "knocks goes with the action knock, not hold"),
]


@pytest.mark.parametrize(("fields", "message"), REFUSED)
async def test_a_bad_action_gets_a_plain_422_and_starts_nothing(
    harness: Harness, fields: dict[str, Any], message: str
) -> None:
    for confirm in (False, True):
        body = {"x": 320.0, "y": 240.0, "confirm": confirm, **fields}
        resp = await harness.post("/api/target", body)
        assert resp.status == 422, (body, await resp.text())
        assert (await resp.json())["error"] == message
    assert not harness.app.task_running()
    assert (await harness.get_json("/api/status"))["task"] is None


async def test_the_websocket_refuses_a_bad_action_with_the_same_words(harness: Harness) -> None:
    phone = await connect(harness)
    await next_json(phone, "hello")
    knock = {"type": "target", "x": 320.0, "y": 240.0, "action": "knock", "knocks": 9}
    await phone.send_json(knock)
    error = await next_json(phone, "error")
    assert error == {
        "type": "error",
        "message": "a knock is 1 to 5 taps (got 9)",
        "command": "target",
    }
    assert not harness.app.task_running()


async def test_an_action_of_the_wrong_type_is_a_malformed_body(harness: Harness) -> None:
    for fields in ({"hold_s": "4", "action": "hold"}, {"knocks": 2.5, "action": "knock"}):
        resp = await harness.post("/api/target", {"x": 320.0, "y": 240.0, **fields})
        assert resp.status == 400, fields
    assert not harness.app.task_running()


async def test_a_bare_wall_offers_only_a_knock_and_a_button_every_action(
    harness: Harness,
) -> None:
    await harness.clock.advance(0.3)
    wall = {"x": WALL_PX[0], "y": WALL_PX[1], "confirm": False, "snap_radius_px": 50.0}
    resp = await harness.post("/api/target", wall)  # a press needs a button, as before
    assert resp.status == 422 and (await resp.json())["error"] == NO_BUTTON
    resp = await harness.post("/api/target", {**wall, "action": "knock"})
    assert resp.status == 200, await resp.text()
    preview = await resp.json()
    assert preview["actions"] == ["knock"] and preview["button"] is None
    assert (preview["x"], preview["y"]) == WALL_PX and preview["snapped"] is False

    button = await _lowest_left_button(harness)
    near = {**wall, "x": float(button[0]) + 5.0, "y": float(button[1])}
    for action in ("press", "knock"):
        resp = await harness.post("/api/target", {**near, "action": action})
        assert resp.status == 200, await resp.text()
        preview = await resp.json()
        assert preview["actions"] == ["press", "hold", "knock"], action
        assert preview["button"] is not None and preview["snapped"] is True


async def test_a_confirmed_knock_on_a_bare_wall_starts_and_the_status_says_so(
    harness: Harness,
) -> None:
    await harness.clock.advance(0.5)
    body = {"x": WALL_PX[0], "y": WALL_PX[1], "snap_radius_px": 50.0, "action": "knock"}
    resp = await harness.post("/api/target", {**body, "knocks": 2})
    assert resp.status == 202, await resp.text()
    started = await resp.json()
    assert started["action"] == "knock" and started["knocks"] == 2
    assert (started["x"], started["y"]) == WALL_PX
    await harness.clock.advance(0.2)
    status = await harness.get_json("/api/status")
    assert status["state"] == "approaching"
    expected = {"action": "knock", "hold_s": None, "knocks": 2, "label": "Knock 2×", "knocked": 0}
    assert {key: status["task"].get(key) for key in expected} == expected
    assert (await harness.post("/api/stop")).status == 200
    await harness.clock.advance(0.2)
    status = await harness.get_json("/api/status")
    assert status["state"] == "stopped" and status["task"] is None
    assert status["last_task"]["action"] == "knock" and status["last_task"]["label"] == "Knock 2×"


async def test_a_confirmed_hold_names_its_length(harness: Harness) -> None:
    button = await _lowest_left_button(harness)
    body = {"x": float(button[0]), "y": float(button[1]), "action": "hold", "hold_s": 4}
    resp = await harness.post("/api/target", body)
    assert resp.status == 202, await resp.text()
    assert (await resp.json())["hold_s"] == 4.0
    task = (await harness.get_json("/api/status"))["task"]
    assert task["action"] == "hold" and task["label"] == "Hold 4 s"
    assert (await harness.post("/api/cancel")).status == 200
