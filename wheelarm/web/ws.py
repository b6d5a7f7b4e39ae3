"""The WebSocket: one controlling client at a time, status and frames pushed, commands in."""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import json
import logging
import struct
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any
from urllib.parse import urlsplit

from aiohttp import WSMsgType, web
from pydantic import ValidationError

from wheelarm.errors import TargetRejectedError
from wheelarm.web.messages import JogRequest, PowerRequest, TargetRequest, describe

if TYPE_CHECKING:
    from wheelarm.app import App
    from wheelarm.web.stream import FrameEncoder

log = logging.getLogger(__name__)

FRAME_HEADER = struct.Struct("<II")  # frame_seq, reserved
STATUS_PERIOD_S = 0.2


@dataclass
class Client:
    """One connected GUI."""

    id: int
    ws: web.WebSocketResponse
    allowance: float
    last_refill_s: float
    jogging: bool = False
    tasks: list[asyncio.Task[None]] = field(default_factory=list)


class ControlRegistry:
    """Who may move the arm: the first client, until another one explicitly takes over."""

    def __init__(self) -> None:
        self.clients: dict[int, Client] = {}
        self.controller_id: int | None = None
        self._ids = itertools.count(1)

    def new_id(self) -> int:
        return next(self._ids)

    def add(self, client: Client) -> None:
        self.clients[client.id] = client
        if self.controller_id is None:
            self.controller_id = client.id

    def remove(self, client: Client) -> None:
        self.clients.pop(client.id, None)
        if self.controller_id == client.id:
            self.controller_id = None

    def take_over(self, client: Client) -> None:
        self.controller_id = client.id

    def is_controller(self, client: Client) -> bool:
        return self.controller_id == client.id


def origin_allowed(request: web.Request, allowed: list[str]) -> bool:
    """Browsers send Origin; it must be this server (as the browser reached it) or listed."""
    origin = request.headers.get("Origin")
    if origin is None:
        return True  # not a browser: the token alone decides
    if origin in allowed:
        return True
    return urlsplit(origin).netloc == request.host


class WebSocketHandler:
    """Serves /ws for every client; reads happen only in the handler task."""

    def __init__(self, app: App, encoder: FrameEncoder) -> None:
        self.app = app
        self.encoder = encoder
        self.registry = ControlRegistry()
        self.web = app.config.web

    async def handle(self, request: web.Request) -> web.StreamResponse:
        if not origin_allowed(request, self.web.allowed_origins):
            return web.json_response({"error": "WebSocket origin not allowed"}, status=403)
        ws = web.WebSocketResponse(heartbeat=5.0, max_msg_size=self.web.max_message_bytes)
        await ws.prepare(request)
        now = self.app.clock.now()
        client = Client(self.registry.new_id(), ws, self.web.max_messages_per_s, now)
        self.registry.add(client)
        await self._send(client, self._hello(client))
        client.tasks = [
            asyncio.create_task(self._push_status(client)),
            asyncio.create_task(self._push_frames(client)),
        ]
        try:
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    await self._on_text(client, msg.data)
                elif msg.type == WSMsgType.BINARY:
                    await self._error(client, "binary messages are not accepted")
                elif msg.type == WSMsgType.ERROR:
                    break
        finally:
            await self._disconnect(client)
        return ws

    def _hello(self, client: Client) -> dict[str, Any]:
        return {
            "type": "hello",
            "client_id": client.id,
            "controller": self.registry.is_controller(client),
            "controller_id": self.registry.controller_id,
            "width": self.app.config.camera_model.width,
            "height": self.app.config.camera_model.height,
        }

    async def _disconnect(self, client: Client) -> None:
        for task in client.tasks:
            task.cancel()
        await asyncio.gather(*client.tasks, return_exceptions=True)
        was_controller = self.registry.is_controller(client)
        self.registry.remove(client)
        if was_controller:
            self.app.client_disconnected(jogging=client.jogging)

    def _rate_ok(self, client: Client) -> bool:
        now = self.app.clock.now()
        rate = self.web.max_messages_per_s
        client.allowance = min(rate, client.allowance + (now - client.last_refill_s) * rate)
        client.last_refill_s = now
        if client.allowance < 1.0:
            return False
        client.allowance -= 1.0
        return True

    async def _on_text(self, client: Client, text: str) -> None:
        # The size limit is the socket's (max_msg_size); every message counts against the rate.
        rate_ok = self._rate_ok(client)
        try:
            message: Any = json.loads(text)
            parsed = True
        except json.JSONDecodeError:
            message, parsed = None, False
        is_stop = isinstance(message, dict) and message.get("type") == "stop"
        # STOP is never refused for speed: a client hammering the arm must still be able to stop it.
        if not rate_ok and not is_stop:
            await self._error(client, "too many messages: slow down")
            return
        if not parsed:
            await self._error(client, "message is not valid JSON")
            return
        if not isinstance(message, dict) or not isinstance(message.get("type"), str):
            await self._error(client, 'message must be an object with a "type"')
            return
        kind = message.pop("type")
        try:
            await self._dispatch(client, kind, message)
        except ValidationError as exc:
            await self._error(client, f"{kind}: {describe(exc)}", kind)
        except TargetRejectedError as exc:
            await self._error(client, str(exc), kind)

    async def _dispatch(self, client: Client, kind: str, body: dict[str, Any]) -> None:
        if kind == "ping":
            await self._send(client, {"type": "pong", **body})
            return
        if kind == "stop":
            self.app.stop_motion()  # from every paired client, always
            await self._send(client, {"type": "ack", "command": "stop"})
            return
        if kind == "takeover":
            self.registry.take_over(client)
            await self._broadcast_control()
            return
        if kind not in ("target", "cancel", "power", "jog"):
            await self._error(client, f"unknown message type {kind!r}")
            return
        if not self.registry.is_controller(client):
            await self._error(client, "view only: take over control first", kind)
            return
        if kind == "target":
            req = TargetRequest.model_validate(body)
            if req.confirm:
                result = await self.app.select_target(req.x, req.y, req.frame_seq)
                await self._send(client, {"type": "target_started", **result})
            else:
                preview = await self.app.preview_target(req.x, req.y, req.frame_seq)
                await self._send(client, {"type": "target_preview", **preview})
        elif kind == "cancel":
            self.app.cancel_task()
            await self._send(client, {"type": "ack", "command": "cancel"})
        elif kind == "power":
            await self.app.set_power(PowerRequest.model_validate(body).on)
            await self._send(client, {"type": "ack", "command": "power"})
        elif kind == "jog":
            jog = JogRequest.model_validate(body)
            client.jogging = any(jog.linear) or any(jog.angular)
            self.app.jog(jog.linear, jog.angular)

    async def _broadcast_control(self) -> None:
        for other in list(self.registry.clients.values()):
            await self._send(other, {**self._hello(other), "type": "control"})

    async def _error(self, client: Client, message: str, command: str | None = None) -> None:
        await self._send(client, {"type": "error", "message": message, "command": command})

    async def _send(self, client: Client, body: dict[str, Any]) -> None:
        if not client.ws.closed:
            with contextlib.suppress(ConnectionResetError):
                await client.ws.send_str(json.dumps(body))

    async def _push_status(self, client: Client) -> None:
        while not client.ws.closed:
            status = self.app.status()
            status["controller_id"] = self.registry.controller_id
            status["you"] = client.id
            await self._send(client, {"type": "status", **status})
            await asyncio.sleep(STATUS_PERIOD_S)

    async def _push_frames(self, client: Client) -> None:
        self.encoder.add_viewer()
        try:
            version = 0
            period_s = 1.0 / self.web.stream_fps
            while not client.ws.closed:
                version, encoded = await self.encoder.encoded.next(version)
                await client.ws.send_bytes(FRAME_HEADER.pack(encoded.seq, 0) + encoded.jpeg)
                # Wall-clock pacing: this limits network use per phone, not simulated time.
                await asyncio.sleep(period_s)
        except ConnectionResetError:
            pass
        finally:
            self.encoder.remove_viewer()
