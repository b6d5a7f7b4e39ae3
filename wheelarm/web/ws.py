"""The WebSocket: one controlling client at a time, status and frames pushed, commands in."""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import struct
from typing import TYPE_CHECKING, Any

from aiohttp import WSMsgType, web

from wheelarm.web.auth import WS_PROTOCOL
from wheelarm.web.commands import Caller, CommandError, CommandLayer
from wheelarm.web.control_registry import Client, ControlRegistry
from wheelarm.web.json_input import BadInputError, parse_json

if TYPE_CHECKING:
    from wheelarm.app import App
    from wheelarm.web.stream import FrameEncoder

log = logging.getLogger(__name__)

FRAME_HEADER = struct.Struct("<II")  # frame_seq, reserved
STATUS_PERIOD_S = 0.2


class WebSocketHandler:
    """Serves /ws for every client; reads happen only in the handler task."""

    def __init__(self, app: App, encoder: FrameEncoder) -> None:
        self.app = app
        self.encoder = encoder
        self.registry = ControlRegistry()
        self.commands = CommandLayer(app, self.registry, self._broadcast_control)
        self.web = app.config.web

    async def handle(self, request: web.Request) -> web.StreamResponse:
        # The auth middleware has checked the token and the Origin.
        ws = web.WebSocketResponse(
            heartbeat=5.0, max_msg_size=self.web.max_message_bytes, protocols=(WS_PROTOCOL,)
        )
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
            "client_key": client.key,
            "width": self.app.config.camera_model.width,
            "height": self.app.config.camera_model.height,
        }

    async def _disconnect(self, client: Client) -> None:
        # The bookkeeping and the halt come before any await: the handler itself may be
        # cancelled while it waits below, and a cancelled wait must not keep the client.
        was_controller = self.registry.is_controller(client)
        self.registry.remove(client)
        if was_controller:
            self.app.client_disconnected(jogging=client.jogging)
        for task in client.tasks:
            task.cancel()
        await asyncio.gather(*client.tasks, return_exceptions=True)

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
        message: Any = None
        reason: str | None = None
        try:
            message = parse_json(text)
        except BadInputError as exc:
            reason = str(exc)
        is_stop = isinstance(message, dict) and message.get("type") == "stop"
        # STOP is never refused for speed: a client hammering the arm must still be able to stop it.
        if not rate_ok and not is_stop:
            await self._error(client, "too many messages: slow down")
            return
        if reason is not None:
            await self._error(client, f"message is not valid JSON: {reason}")
            return
        if not isinstance(message, dict) or not isinstance(message.get("type"), str):
            await self._error(client, 'message must be an object with a "type"')
            return
        kind = message.pop("type")
        if kind == "ping":
            await self._send(client, {"type": "pong", **message})
            return
        try:
            reply = await self.commands.run(kind, message, Caller(client))
        except CommandError as exc:
            await self._error(client, exc.message, kind)
            return
        if reply.ws_type is not None:
            await self._send(client, {"type": reply.ws_type, **reply.body})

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
