"""A stand-in for the wheelarm server that speaks the web API contract and records what it is told.

It lets the GUI's own behaviour (pixel mapping, joystick messages, confirm flow, reconnects,
staleness) be checked exactly and quickly, independent of the simulator; the real app is
exercised by test_gui_app.py.
"""

from __future__ import annotations

import asyncio
import json
import struct
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from aiohttp import WSMsgType, web

from wheelarm.button_names import button_names
from wheelarm.web.auth import WS_PROTOCOL, request_token
from wheelarm.web.pairing_qr import image_qr

STATIC_DIR = Path(__file__).resolve().parents[2] / "static"
FRAME_HEADER = struct.Struct("<II")
BUTTON_RADIUS_PX = 18  # the drawn buttons' radius (frame px)
MAX_REACH_PX = 160.0  # the server's ceiling on a client's snap_radius_px
NO_BUTTON = "No button there: tap on a button in the picture, or zoom in."


@dataclass
class DoubleState:
    """What the double reports and what it was told."""

    width: int = 640
    height: int = 480
    state: str = "idle"
    powered: bool = True
    fault: str | None = None
    last_task: dict[str, Any] | None = None
    task: dict[str, Any] | None = None  # the running task's action and pace (null: none)
    range_status: str = "ok"
    camera_m: list[float] | None = None
    scale_samples: int = 9
    scale_converged: bool = True
    # The motion layer's last cycle (/api/status motion.motion); None: no cycle yet (null).
    motion: str | None = "ok"
    motion_mode: str = "hold"
    vision_fps: float | None = 15.0
    setup: list[dict[str, str]] = field(default_factory=list)  # /api/status setup: steps left
    pairing_link: str | None = None  # GET /api/pairing's link (None: 404, loopback only)
    buttons_px: list[tuple[float, float]] = field(
        default_factory=lambda: [(160.0, 120.0), (320.0, 240.0), (480.0, 360.0)]
    )
    # The server's vision.snap_radius_px, the least reach of a tap; 0: an old server that never
    # snaps nor refuses (the preview echoes the tap).
    snap_radius_px: float = 30.0
    hold_previews: bool = False  # keep preview answers back until release_previews()
    frames_on: bool = True
    frame_period_s: float = 0.05
    seq: int = 0
    controller_id: int | None = None
    next_id: int = 1
    commands: list[tuple[int, dict[str, Any]]] = field(default_factory=list)
    http: list[tuple[str, dict[str, Any]]] = field(default_factory=list)
    connects: int = 0


class ProtocolDouble:
    """Runs on its own event loop in a thread, so sync Playwright can drive the browser."""

    def __init__(self, token: str) -> None:
        self.token = token
        self.s = DoubleState()
        self.clients: dict[int, web.WebSocketResponse] = {}
        self.held_previews: list[tuple[web.WebSocketResponse, dict[str, Any]]] = []
        self.loop = asyncio.new_event_loop()
        self.port = 0
        self._runner: web.AppRunner | None = None
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, name="protocol double", daemon=True)

    # lifecycle ----------------------------------------------------------------------------

    def start(self) -> ProtocolDouble:
        self._thread.start()
        if not self._ready.wait(10):
            raise RuntimeError("protocol double did not start")
        return self

    def stop(self) -> None:
        asyncio.run_coroutine_threadsafe(self._shutdown(), self.loop).result(10)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(10)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def _run(self) -> None:
        asyncio.set_event_loop(self.loop)
        self.loop.run_until_complete(self._serve())
        self._ready.set()
        self.loop.run_forever()

    async def _serve(self) -> None:
        app = web.Application(middlewares=[self._auth])
        app.add_routes(
            [
                web.get("/", self._index),
                web.get("/api/status", self._status_route),
                web.get("/api/buttons", self._buttons_route),
                web.get("/api/pairing", self._pairing_route),
                web.post("/api/{command}", self._post_route),
                web.get("/ws", self._ws),
            ]
        )
        app.router.add_static("/static/", STATIC_DIR)
        self._runner = web.AppRunner(app, shutdown_timeout=1.0)
        await self._runner.setup()
        site = web.TCPSite(self._runner, "127.0.0.1", 0)
        await site.start()
        self.port = self._runner.addresses[0][1]

    async def _shutdown(self) -> None:
        for ws in list(self.clients.values()):
            await ws.close()
        if self._runner is not None:
            await self._runner.cleanup()

    def call(self, fn: Any, *args: Any) -> Any:
        """Run a coroutine function on the double's loop from the test thread."""
        return asyncio.run_coroutine_threadsafe(fn(*args), self.loop).result(10)

    # controls for tests -------------------------------------------------------------------

    async def drop_all(self) -> None:
        """Close every socket, as a server restart or Wi-Fi loss would."""
        for ws in list(self.clients.values()):
            await ws.close(code=1001, message=b"going away")

    async def release_previews(self) -> None:
        """Send the preview answers held back, as a slow server finally would."""
        held, self.held_previews = self.held_previews, []
        for ws, body in held:
            await self._send(ws, body)

    def commands_of(self, kind: str) -> list[dict[str, Any]]:
        return [msg for _, msg in list(self.s.commands) if msg.get("type") == kind]

    # HTTP ----------------------------------------------------------------------------------

    @web.middleware
    async def _auth(self, request: web.Request, handler: Any) -> web.StreamResponse:
        protected = request.path.startswith(("/api/", "/ws", "/stream.mjpg"))
        if protected and request_token(request) != self.token:
            return web.json_response({"error": "pairing token missing or wrong"}, status=401)
        return await handler(request)

    async def _index(self, request: web.Request) -> web.StreamResponse:
        return web.FileResponse(STATIC_DIR / "index.html")

    def _status(self) -> dict[str, Any]:
        s = self.s
        return {
            "state": s.state,
            "powered": s.powered,
            "joints_rad": [0.0, 1.755, -2.41, 0.655, 0.0],
            "target": {"pixel": None, "camera_m": s.camera_m, "tracking": s.camera_m is not None},
            "map": {"quality": "good", "keyframes": 3, "points": 200},
            # As the real server: a value appears before the estimate has converged.
            "scale": {
                "value": 0.25,
                "samples": s.scale_samples,
                "converged": s.scale_converged,
            },
            "range_m": 0.65,
            "range_status": s.range_status,
            "contact": {"force": 0.0, "force_n": 0.0, "contact": False},
            "fault": s.fault,
            "motion": self._motion(),
            "vision": {"fps": s.vision_fps, "latency_s": None},
            "task": s.task,
            "last_task": s.last_task,
            "frame_seq": s.seq,
            "controller_id": s.controller_id,
            "setup": s.setup,
        }

    def _motion(self) -> dict[str, Any] | None:
        s = self.s
        if s.motion is None:
            return None
        halted = s.motion in ("halt_singularity", "stale_command", "unpowered")
        return {
            "mode": s.motion_mode,
            "motion": s.motion,
            "limited_by": {
                "decelerate_singularity": "singularity",
                "joint_bound": "joint_margin",
            }.get(s.motion, "halt" if halted else "none"),
        }

    async def _status_route(self, request: web.Request) -> web.Response:
        return web.json_response(self._status())

    async def _pairing_route(self, request: web.Request) -> web.Response:
        link = self.s.pairing_link
        if link is None:
            return web.json_response({"error": "no link for another phone"}, status=404)
        return web.json_response({"link": link, "qr": image_qr(link)})

    async def _buttons_route(self, request: web.Request) -> web.Response:
        s = self.s
        s.http.append(("buttons", dict(request.query)))
        ordered = sorted(s.buttons_px, key=lambda b: (b[1], b[0]))  # rows apart: reading order
        buttons = [{"x": x, "y": y, "radius_px": float(BUTTON_RADIUS_PX)} for x, y in ordered]
        # As the server: each named by its place among the buttons found.
        for button, name in zip(buttons, button_names(buttons), strict=True):
            button["name"] = name
        body = {"frame_seq": s.seq, "width": s.width, "height": s.height, "buttons": buttons}
        return web.json_response(body)

    async def _post_route(self, request: web.Request) -> web.Response:
        body = await request.json()
        command = request.match_info["command"]
        self.s.http.append((command, body))
        if command == "stop":
            self.s.state = "stopped"
        return web.json_response({"ok": True})

    # WebSocket -----------------------------------------------------------------------------

    async def _ws(self, request: web.Request) -> web.StreamResponse:
        ws = web.WebSocketResponse(heartbeat=5.0, protocols=(WS_PROTOCOL,))
        await ws.prepare(request)
        s = self.s
        cid = s.next_id
        s.next_id += 1
        s.connects += 1
        self.clients[cid] = ws
        if s.controller_id is None:
            s.controller_id = cid
        await ws.send_str(json.dumps(self._hello(cid, "hello")))
        pusher = asyncio.create_task(self._push(cid, ws))
        try:
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    await self._on_command(cid, ws, json.loads(msg.data))
        finally:
            pusher.cancel()
            self.clients.pop(cid, None)
            if s.controller_id == cid:
                s.controller_id = None
        return ws

    def _hello(self, cid: int, kind: str) -> dict[str, Any]:
        s = self.s
        return {
            "type": kind,
            "client_id": cid,
            "controller": s.controller_id == cid,
            "controller_id": s.controller_id,
            "width": s.width,
            "height": s.height,
        }

    async def _push(self, cid: int, ws: web.WebSocketResponse) -> None:
        while not ws.closed:
            if self.s.frames_on:
                self.s.seq += 1
                await ws.send_bytes(FRAME_HEADER.pack(self.s.seq, 0) + self._jpeg(self.s.seq))
            await ws.send_str(json.dumps({"type": "status", **self._status(), "you": cid}))
            await asyncio.sleep(self.s.frame_period_s)

    def _jpeg(self, seq: int) -> bytes:
        s = self.s
        image = np.full((s.height, s.width, 3), 60, np.uint8)
        for x, y in s.buttons_px:
            cv2.circle(image, (int(x), int(y)), BUTTON_RADIUS_PX, (40, 40, 220), -1)
        cv2.putText(image, str(seq), (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 1.0, (255, 255, 255), 2)
        ok, buf = cv2.imencode(".jpg", image)
        assert ok
        return buf.tobytes()

    async def _send(self, ws: web.WebSocketResponse, body: dict[str, Any]) -> None:
        if not ws.closed:
            await ws.send_str(json.dumps(body))

    async def _on_command(self, cid: int, ws: web.WebSocketResponse, msg: dict[str, Any]) -> None:
        s = self.s
        s.commands.append((cid, msg))
        kind = msg.get("type")
        if kind == "ping":
            await self._send(ws, {**msg, "type": "pong"})
        elif kind == "stop":
            s.state = "stopped"
        elif kind == "takeover":
            s.controller_id = cid
            for other, other_ws in list(self.clients.items()):
                await self._send(other_ws, self._hello(other, "control"))
        elif s.controller_id != cid:
            await self._send(
                ws, {"type": "error", "message": "view only: take over first", "command": kind}
            )
        elif kind == "power":
            s.powered = bool(msg["on"])
        elif kind == "cancel":
            s.state = "aborted"
        elif kind == "target":
            if msg.get("confirm"):
                s.state = "approaching"
                await self._send(ws, {"type": "target_started", "x": msg["x"], "y": msg["y"]})
                return
            x, y = float(msg["x"]), float(msg["y"])
            answer = self._preview(x, y, msg.get("snap_radius_px"), msg.get("action", "press"))
            answer.update(type="target_preview", frame_seq=msg.get("frame_seq"), tap=[x, y])
            if "error" in answer:
                answer = {"type": "error", "message": answer["error"], "command": "target"}
            if s.hold_previews:
                self.held_previews.append((ws, answer))
            else:
                await self._send(ws, answer)

    def _preview(self, x: float, y: float, reach_px: float | None, action: str) -> dict[str, Any]:
        """As the server: the nearest button within the tap's reach, else a refusal (when the
        client sent a reach for a press) or the bare tap (when it did not, or asked a knock,
        which then is all the tap allows)."""
        s = self.s
        if s.snap_radius_px <= 0:
            return {"x": x, "y": y, "snapped": False}
        reach = (
            s.snap_radius_px
            if reach_px is None
            else min(max(reach_px, s.snap_radius_px), MAX_REACH_PX)
        )
        near = min(s.buttons_px, key=lambda b: (b[0] - x) ** 2 + (b[1] - y) ** 2)
        distance = ((near[0] - x) ** 2 + (near[1] - y) ** 2) ** 0.5
        if distance <= max(reach, BUTTON_RADIUS_PX):
            button = {"x": near[0], "y": near[1], "radius_px": float(BUTTON_RADIUS_PX)}
            return {
                "x": near[0],
                "y": near[1],
                "snapped": True,
                "button": button,
                "snap_radius_px": reach,
                "actions": ["press", "hold", "knock"],
            }
        if reach_px is not None and action == "knock":
            return {"x": x, "y": y, "snapped": False, "button": None, "actions": ["knock"]}
        if reach_px is not None:
            return {"error": NO_BUTTON}
        return {"x": x, "y": y, "snapped": False, "snap_radius_px": reach}
