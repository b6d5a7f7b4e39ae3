"""The WebSocket: pairing, one controller at a time, takeover, limits, frames with their seq."""

from __future__ import annotations

import asyncio
import json
from typing import Any

import cv2
import numpy as np
from aiohttp import ClientWebSocketResponse, WSMsgType

from tests.web.conftest import TOKEN, Harness
from wheelarm.web.auth import WS_PROTOCOL, ws_token_protocol
from wheelarm.web.ws import FRAME_HEADER


async def connect(harness: Harness, **headers: str) -> ClientWebSocketResponse:
    """A socket paired as the GUI pairs it: the token offered as a subprotocol."""
    return await harness.client.ws_connect(
        "/ws", protocols=(WS_PROTOCOL, ws_token_protocol(TOKEN)), headers=headers
    )


async def next_json(ws: ClientWebSocketResponse, kind: str) -> dict[str, Any]:
    """The next text message of ``kind``, skipping pushed status and frames."""
    while True:
        msg = await asyncio.wait_for(ws.receive(), 10)
        if msg.type == WSMsgType.TEXT:
            body = json.loads(msg.data)
            if body["type"] == kind:
                return body
        elif msg.type in (WSMsgType.CLOSE, WSMsgType.CLOSED, WSMsgType.ERROR):
            raise AssertionError(f"socket closed while waiting for {kind}")


async def test_first_client_controls_second_is_view_only_until_takeover(harness: Harness) -> None:
    first = await connect(harness)
    hello1 = await next_json(first, "hello")
    assert hello1["controller"] is True
    second = await connect(harness)
    hello2 = await next_json(second, "hello")
    assert hello2["controller"] is False and hello2["controller_id"] == hello1["client_id"]

    await second.send_json({"type": "power", "on": False})
    err = await next_json(second, "error")
    assert "view only" in err["message"]
    assert (await harness.get_json("/api/status"))["powered"] is True

    await second.send_json({"type": "stop"})  # STOP is accepted from every paired client
    await next_json(second, "ack")
    assert harness.app.state == "stopped"

    await second.send_json({"type": "takeover"})
    control2 = await next_json(second, "control")
    assert control2["controller"] is True
    control1 = await next_json(first, "control")
    assert control1["controller"] is False
    await first.send_json({"type": "power", "on": False})
    assert "view only" in (await next_json(first, "error"))["message"]
    await first.close()
    await second.close()


async def test_malformed_messages_get_an_error_reply_and_change_nothing(harness: Harness) -> None:
    ws = await connect(harness)
    await next_json(ws, "hello")
    for raw, fragment in [
        ("not json", "not valid JSON"),
        ("[1, 2]", '"type"'),
        ('{"type": "teleport"}', "unknown command 'teleport'"),
        ('{"type": "power", "on": 1}', "on: Input should be a valid boolean"),
        ('{"type": "jog", "linear": [0, 0, "fast"]}', "linear.2"),
        ('{"type": "target", "x": -4, "y": 3, "frame_seq": 1}', "outside"),
    ]:
        await ws.send_str(raw)
        err = await next_json(ws, "error")
        assert fragment in err["message"], (raw, err)
    assert harness.app.state == "idle"
    assert (await harness.get_json("/api/status"))["powered"] is True
    await ws.send_json({"type": "ping", "t": 12.5})
    assert (await next_json(ws, "pong"))["t"] == 12.5
    await ws.close()


async def test_oversized_message_closes_the_socket(harness: Harness) -> None:
    ws = await connect(harness)
    await next_json(ws, "hello")
    await ws.send_str(json.dumps({"type": "ping", "pad": "x" * 10000}))
    msg = await asyncio.wait_for(ws.receive(), 10)
    while msg.type in (WSMsgType.TEXT, WSMsgType.BINARY):
        msg = await asyncio.wait_for(ws.receive(), 10)
    assert msg.type in (WSMsgType.CLOSE, WSMsgType.CLOSED, WSMsgType.ERROR)


async def test_message_rate_limit(harness: Harness) -> None:
    ws = await connect(harness)
    await next_json(ws, "hello")
    limit = int(harness.app.config.web.max_messages_per_s)
    for i in range(limit + 20):
        await ws.send_json({"type": "ping", "i": i})
    err = await next_json(ws, "error")
    assert "too many messages" in err["message"]
    await ws.close()


async def replies(ws: ClientWebSocketResponse, count: int) -> list[dict[str, Any]]:
    """The next ``count`` answers to commands (pushed status and frames skipped)."""
    out: list[dict[str, Any]] = []
    while len(out) < count:
        msg = await asyncio.wait_for(ws.receive(), 10)
        if msg.type == WSMsgType.TEXT:
            body = json.loads(msg.data)
            if body["type"] in ("pong", "error", "ack"):
                out.append(body)
        elif msg.type in (WSMsgType.CLOSE, WSMsgType.CLOSED, WSMsgType.ERROR):
            raise AssertionError("socket closed while waiting for replies")
    return out


async def test_stop_gets_through_the_rate_limit(harness: Harness) -> None:
    ws = await connect(harness)
    await next_json(ws, "hello")
    limit = int(harness.app.config.web.max_messages_per_s)
    for i in range(limit + 5):
        await ws.send_json({"type": "ping", "i": i})
    await ws.send_json({"type": "stop"})
    await ws.send_json({"type": "ping", "i": -1})
    answers = await replies(ws, limit + 7)
    assert [a["type"] for a in answers[limit : limit + 5]] == ["error"] * 5  # over the limit
    assert answers[limit + 5]["type"] == "ack" and answers[limit + 5]["command"] == "stop"
    assert harness.app.state == "stopped"
    # Everything else stays limited.
    assert "too many messages" in answers[limit + 6]["message"]
    await ws.close()


async def test_foreign_origin_is_refused(harness: Harness) -> None:
    resp = await harness.client.get(
        f"/ws?token={TOKEN}",
        headers={
            "Origin": "http://evil.example",
            "Connection": "Upgrade",
            "Upgrade": "websocket",
            "Sec-WebSocket-Version": "13",
            "Sec-WebSocket-Key": "dGhlIHNhbXBsZSBub25jZQ==",
        },
    )
    assert resp.status == 403
    own = f"http://{harness.client.host}:{harness.client.port}"
    ws = await connect(harness, Origin=own)
    assert (await next_json(ws, "hello"))["type"] == "hello"
    await ws.close()


async def test_the_token_pairs_as_a_subprotocol_or_in_the_query_and_nothing_else(
    harness: Harness,
) -> None:
    ws = await connect(harness)
    assert ws.protocol == WS_PROTOCOL  # the server never echoes the token's protocol
    assert (await next_json(ws, "hello"))["client_key"]
    await ws.close()
    scripted = await harness.client.ws_connect(f"/ws?token={TOKEN}")
    assert (await next_json(scripted, "hello"))["type"] == "hello"
    await scripted.close()
    wrong = [(WS_PROTOCOL,), (WS_PROTOCOL, ws_token_protocol("wrong")), ("wheelarm.bearer.!!",)]
    for protocols in wrong:
        offered = {"Sec-WebSocket-Protocol": ",".join(protocols)}
        resp = await harness.client.get("/ws", headers=offered)
        assert resp.status == 401, protocols


async def test_frames_arrive_as_binary_with_their_sequence_number(harness: Harness) -> None:
    ws = await connect(harness)
    await next_json(ws, "hello")
    period_s = 1.0 / harness.app.config.sim.camera_fps
    await harness.clock.advance(period_s)
    while True:
        msg = await asyncio.wait_for(ws.receive(), 10)
        if msg.type == WSMsgType.BINARY:
            break
    seq, _ = FRAME_HEADER.unpack_from(msg.data)
    image = cv2.imdecode(np.frombuffer(msg.data[FRAME_HEADER.size :], np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (480, 640, 3)
    latest = harness.app.topics.frames.latest()
    assert latest is not None and seq <= latest.seq
    await ws.close()


async def test_status_is_pushed(harness: Harness) -> None:
    ws = await connect(harness)
    status = await next_json(ws, "status")
    assert status["state"] == "idle" and "controller_id" in status
    await ws.close()
