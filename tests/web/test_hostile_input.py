"""Hostile requests over REST and the WebSocket: each refused with a 4xx reason, nothing moves."""

from __future__ import annotations

import asyncio
import json
from typing import Any

import numpy as np
from aiohttp import WSMsgType

from tests.web.conftest import TOKEN, Harness
from tests.web.test_ws import connect, next_json
from wheelarm.web.json_input import MAX_BODY_BYTES, MAX_DEPTH, BadInputError, parse_json

JSON = {"Content-Type": "application/json"}
COMMANDS = ("/api/target", "/api/jog", "/api/power", "/api/cancel", "/api/stop")


def deep(levels: int) -> str:
    return "[" * levels + "]" * levels


def hostile_bodies() -> list[tuple[str, bytes]]:
    """(why, body): bodies no command may accept, sent to every command route."""
    return [
        ("nested 5000 deep", ('{"on": ' + deep(5000) + "}").encode()),
        ("nested objects", ('{"a":' * 3000 + "1" + "}" * 3000).encode()),
        ("a 400-digit integer", b'{"x": ' + b"9" * 400 + b', "y": 3}'),
        ("a 400-digit float", b'{"x": 1.' + b"5" * 400 + b', "y": 3}'),
        ("an exponent past float", b'{"x": 1e999, "y": 3}'),
        ("NaN", b'{"x": NaN, "y": 3}'),
        ("Infinity", b'{"linear": [Infinity, 0, 0]}'),
        ("-Infinity", b'{"linear": [-Infinity, 0, 0]}'),
        ("not UTF-8", b'{"on": "\xff\xfe"}'),
        ("Latin-1 text", '{"on": "café"}'.encode("latin-1")),
        ("truncated", b'{"on": tr'),
        ("not JSON", b"on=true"),
        ("a bare string", b'"stop"'),
        ("an array", b"[true]"),
        ("a number", b"1"),
        ("null", b"null"),
        ("a duplicated field", b'{"on": false, "on": true}'),
        ("an unknown field", b'{"on": true, "force": 99}'),
        ("a wrong type", b'{"on": "true", "x": "10", "linear": "fast"}'),
        ("a lone surrogate", b'{"on": "\\ud800"}'),
        ("NUL bytes", b'{"on": true}\x00\x00'),
        ("trailing garbage", b'{"on": true} {"on": false}'),
        ("oversize", b'{"pad": "' + b"x" * (MAX_BODY_BYTES + 10) + b'"}'),
    ]


def hostile_messages() -> list[tuple[str, str]]:
    """(why, text) over the WebSocket."""
    return [
        ("a 500-digit x", '{"type": "target", "x": ' + "5" * 500 + ', "y": 3}'),
        ("nested 1000 deep", '{"type": "jog", "linear": ' + deep(1000) + "}"),
        ("NaN", '{"type": "jog", "linear": [NaN, 0, 0]}'),
        ("Infinity", '{"type": "target", "x": Infinity, "y": 1}'),
        ("1e999", '{"type": "target", "x": 1e999, "y": 1}'),
        ("huge jog", '{"type": "jog", "linear": [1e300, 0, 0]}'),
        ("bool as number", '{"type": "target", "x": true, "y": 1}'),
        ("string as number", '{"type": "target", "x": "5", "y": 1}'),
        ("no type", '{"x": 1}'),
        ("type not a string", '{"type": 7}'),
        ("unknown command", '{"type": "teleport"}'),
        ("dunder command", '{"type": "__class__"}'),
        ("unknown field", '{"type": "power", "on": true, "sudo": true}'),
        ("stop with a field", '{"type": "cancel", "now": true}'),
        ("duplicate type", '{"type": "ping", "type": "power", "on": false}'),
        ("not JSON", "power on"),
        ("an array", '["power", true]'),
        ("null", "null"),
        ("a lone surrogate", '{"type": "power", "on": "\\udc00"}'),
        ("jog of four axes", '{"type": "jog", "linear": [0.1, 0, 0, 0]}'),
    ]


async def fingertip(harness: Harness) -> np.ndarray:
    truth = await harness.get_json("/api/sim/truth")
    return np.array(truth["fingertip_base_m"])


async def test_the_json_reader_bounds_depth_numbers_and_encoding() -> None:
    assert parse_json(deep(MAX_DEPTH)) == parse_json(deep(MAX_DEPTH))
    for text in (deep(MAX_DEPTH + 1), "9" * 40, "NaN", "1e400", b"\xff", '{"a":1,"a":2}'):
        try:
            parse_json(text)
        except BadInputError as exc:
            assert "\n" not in str(exc)
        else:
            raise AssertionError(f"accepted {text!r}")
    # A bracket inside a string is text, not nesting.
    assert parse_json('{"s": "' + "[" * 100 + '"}') == {"s": "[" * 100}


async def test_hostile_rest_bodies_get_a_4xx_reason_and_nothing_moves(harness: Harness) -> None:
    start = await fingertip(harness)
    refused = 0
    for why, body in hostile_bodies():
        for path in COMMANDS:
            headers = {**harness.auth, **JSON}
            resp = await harness.client.post(path, data=body, headers=headers)
            text = await resp.text()
            assert 400 <= resp.status < 500, (why, path, resp.status, text)
            reason = json.loads(text)["error"]
            assert reason and "\n" not in reason, (why, path, reason)
            refused += 1
    assert refused >= 100
    await harness.clock.advance(0.5)
    assert np.linalg.norm(await fingertip(harness) - start) < 1e-4
    status = await harness.get_json("/api/status")
    assert status["state"] == "idle" and status["powered"] is True


async def test_requests_a_cross_site_page_could_send_are_refused(harness: Harness) -> None:
    cases: list[tuple[str, dict[str, str], bytes, int]] = [
        ("/api/stop", {"Content-Type": "text/plain"}, b"{}", 415),
        ("/api/power", {"Content-Type": "text/plain"}, b'{"on": false}', 415),
        ("/api/power", {"Content-Type": "application/x-www-form-urlencoded"}, b"on=0", 415),
        ("/api/power", {"Content-Type": "multipart/form-data; boundary=x"}, b"--x--", 415),
        ("/api/power", {}, b"", 415),
        ("/api/power", {**JSON, "Origin": "http://evil.example"}, b'{"on": false}', 403),
        ("/api/stop", {**JSON, "Origin": "null"}, b"{}", 403),
    ]
    for path, headers, body, status in cases:
        resp = await harness.client.post(f"{path}?token={TOKEN}", data=body, headers=headers)
        assert resp.status == status, (path, headers, await resp.text())
    assert harness.app.state == "idle" and harness.app.powered()
    own = f"http://{harness.client.host}:{harness.client.port}"
    resp = await harness.client.post(
        "/api/power", json={"on": False}, headers={**harness.auth, "Origin": own}
    )
    assert resp.status == 200


async def test_wrong_methods_paths_and_sizes_are_4xx(harness: Harness) -> None:
    for method, path in [("GET", "/api/jog"), ("PUT", "/api/power"), ("POST", "/api/teleport")]:
        resp = await harness.client.request(method, path, json={}, headers=harness.auth)
        assert 400 <= resp.status < 500, (method, path, resp.status)
    resp = await harness.client.post(
        "/api/stop",
        data=b"{}",
        headers={**harness.auth, **JSON, "Content-Length": str(10**12)},
    )
    assert 400 <= resp.status < 500


async def test_hostile_websocket_messages_get_an_error_and_the_socket_stays(
    harness: Harness,
) -> None:
    start = await fingertip(harness)
    ws = await connect(harness)
    await next_json(ws, "hello")
    cases = hostile_messages()
    for _, text in cases:
        await ws.send_str(text)
    errors: list[dict[str, Any]] = []
    while len(errors) < len(cases):
        msg = await asyncio.wait_for(ws.receive(), 10)
        assert msg.type in (WSMsgType.TEXT, WSMsgType.BINARY), f"socket dropped after {errors}"
        if msg.type == WSMsgType.TEXT:
            body = json.loads(msg.data)
            assert body["type"] not in ("ack", "target_started", "target_preview", "pong"), body
            if body["type"] == "error":
                errors.append(body)
    assert all(e["message"] and "\n" not in e["message"] for e in errors)
    await ws.send_json({"type": "ping", "t": 1})
    assert (await next_json(ws, "pong"))["t"] == 1  # still serving this client
    await ws.close()
    await harness.clock.advance(0.5)
    assert np.linalg.norm(await fingertip(harness) - start) < 1e-4
    assert harness.app.state == "idle" and harness.app.powered()
