"""One command layer for REST and the WebSocket: the same rule, the same errors, no 500."""

from __future__ import annotations

import logging
from types import SimpleNamespace
from typing import Any

import numpy as np

from tests.web.conftest import TOKEN, Harness
from tests.web.test_ws import connect, next_json
from wheelarm.web.access_log import AccessLogger, redact_url
from wheelarm.web.log_guard import LogGuard
from wheelarm.web.server import CLIENT_HEADER

UP = {"linear": [0.0, -0.6, 0.0], "angular": [0.0, 0.0, 0.0]}


async def fingertip(harness: Harness) -> np.ndarray:
    return np.array((await harness.get_json("/api/sim/truth"))["fingertip_base_m"])


async def test_rest_moves_the_arm_only_for_the_controlling_gui_and_stops_for_anyone(
    harness: Harness,
) -> None:
    phone = await connect(harness)
    hello = await next_json(phone, "hello")
    assert hello["controller"] is True
    start = await fingertip(harness)

    resp = await harness.post("/api/jog", UP)  # the token alone: not the phone in control
    assert resp.status == 403 and "view only" in (await resp.json())["error"]
    for path, body in [("/api/power", {"on": False}), ("/api/cancel", {})]:
        assert (await harness.post(path, body)).status == 403, path
    await harness.clock.advance(0.3)
    assert np.linalg.norm(await fingertip(harness) - start) < 1e-4
    assert harness.app.powered()

    resp = await harness.post("/api/stop")  # STOP from anyone paired, always
    assert resp.status == 200 and harness.app.state == "stopped"

    as_phone = {**harness.auth, CLIENT_HEADER: hello["client_key"]}
    resp = await harness.client.post("/api/jog", json=UP, headers=as_phone)
    assert resp.status == 200, await resp.text()
    await harness.clock.advance(0.3)
    assert np.linalg.norm(await fingertip(harness) - start) > 1e-3
    guess = {**harness.auth, CLIENT_HEADER: "guess"}
    resp = await harness.client.post("/api/jog", json=UP, headers=guess)
    assert resp.status == 403

    await phone.close()
    await harness.clock.advance(0.1)
    # No GUI controls any more: a script with the token may move the arm again.
    assert (await harness.post("/api/stop")).status == 200
    assert (await harness.post("/api/jog", UP)).status == 200


async def test_power_during_a_bus_timeout_is_the_same_503_over_rest_and_websocket(
    harness: Harness,
) -> None:
    resp = await harness.post("/api/sim/fault", {"kind": "bus_timeout", "duration_s": 5.0})
    assert resp.status == 200
    await harness.clock.advance(0.2)
    rest = await harness.post("/api/power", {"on": False})
    assert rest.status == 503
    rest_error = (await rest.json())["error"]
    assert "could not switch the servos" in rest_error
    ws = await connect(harness)
    await next_json(ws, "hello")
    await ws.send_json({"type": "power", "on": False})
    err = await next_json(ws, "error")
    assert err["command"] == "power" and err["message"] == rest_error
    await ws.close()


class ListHandler(logging.Handler):
    def __init__(self) -> None:
        super().__init__()
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(self.format(record))


def test_the_token_is_redacted_from_logged_urls_and_every_log_line() -> None:
    assert redact_url(f"/ws?token={TOKEN}&x=1") == "/ws?token=REDACTED&x=1"
    assert redact_url(f"/#token={TOKEN}") == "/#token=REDACTED"
    logger = logging.getLogger("wheelarm.test.secret")
    handler = ListHandler()
    handler.addFilter(LogGuard(TOKEN))
    logger.addHandler(handler)
    try:
        logger.warning("bad token %s from %s", TOKEN, "phone")
        try:
            raise ValueError(f"token {TOKEN} rejected")
        except ValueError:
            logger.exception("failed")
    finally:
        logger.removeHandler(handler)
    records = handler.lines
    assert len(records) == 2 and all(TOKEN not in r for r in records), records
    assert "REDACTED" in records[0] and "REDACTED" in records[1]


def test_the_access_log_skips_routine_polls_and_redacts_the_rest() -> None:
    logger = logging.getLogger("wheelarm.test.access")
    handler = ListHandler()
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    access = AccessLogger(logger, "")

    def request(method: str, path_qs: str) -> Any:
        return SimpleNamespace(
            method=method, path_qs=path_qs, path=path_qs.split("?")[0], remote="10.0.0.7"
        )

    try:
        for method, path_qs, status in [
            ("GET", "/api/status", 200),
            ("GET", "/static/app.js", 200),
            ("GET", f"/api/status?token={TOKEN}", 401),
            ("POST", f"/api/jog?token={TOKEN}", 200),
            ("GET", "/ws", 101),
        ]:
            response = SimpleNamespace(status=status, body_length=9)
            access.log(request(method, path_qs), response, 0.01)
    finally:
        logger.removeHandler(handler)
    assert [line.split('"')[1] for line in handler.lines] == [
        "GET /api/status?token=REDACTED",
        "POST /api/jog?token=REDACTED",
        "GET /ws",
    ]
