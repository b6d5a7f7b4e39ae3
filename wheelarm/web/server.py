"""The aiohttp application: routes of the web API (DESIGN.md §8) and its lifecycle."""

from __future__ import annotations

import asyncio
import json
import math
import time
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

from aiohttp import web
from pydantic import BaseModel, ValidationError

from wheelarm.app import App
from wheelarm.errors import TargetRejectedError
from wheelarm.web.auth import make_auth_middleware
from wheelarm.web.messages import FaultRequest, JogRequest, PowerRequest, TargetRequest, describe
from wheelarm.web.overlays import FingerPathOverlay
from wheelarm.web.stream import FrameEncoder, mjpeg_handler, snapshot_handler
from wheelarm.web.ws import WebSocketHandler

# In a checkout wheelarm/web/static links to the repository's static/; a wheel carries a copy.
PACKAGED_STATIC_DIR = Path(__file__).resolve().parent / "static"
SOURCE_STATIC_DIR = Path(__file__).resolve().parents[2] / "static"

APP_KEY = web.AppKey("wheelarm_app", App)
ENCODER_KEY = web.AppKey("encoder", FrameEncoder)
WS_KEY = web.AppKey("ws", WebSocketHandler)
STATUS_MAX_AGE_S = 0.05  # /api/status bodies are rebuilt at most this often


class StatusCache:
    """The /api/status body as JSON, built at most every ``STATUS_MAX_AGE_S``: fifty phones
    polling cost one status build per 50 ms, not fifty, on the loop the control path runs on."""

    def __init__(self, app: App, ws: WebSocketHandler) -> None:
        self.app = app
        self.ws = ws
        self._built_s = -math.inf
        self._body = b""

    def json(self) -> bytes:
        now = time.monotonic()
        # On the lockstep clock every request sees the state as it is (tests step it).
        if self.app.clock.lockstep or now - self._built_s >= STATUS_MAX_AGE_S:
            body = self.app.status()
            body["controller_id"] = self.ws.registry.controller_id
            self._body = json.dumps(body).encode()
            self._built_s = now
        return self._body


STATUS_KEY = web.AppKey("status", StatusCache)


def static_dir() -> Path:
    """The GUI's files: the package's static/ (installed or linked), else the checkout's."""
    for candidate in (PACKAGED_STATIC_DIR, SOURCE_STATIC_DIR):
        if (candidate / "index.html").is_file():
            return candidate.resolve()
    return PACKAGED_STATIC_DIR


def error(message: str, status: int) -> web.Response:
    return web.json_response({"error": message}, status=status)


async def read_body(request: web.Request, model: type[BaseModel]) -> Any:
    """Parse and validate a JSON body; raise a 400 with a plain message when it is wrong."""
    if request.content_length is not None and request.content_length > 16384:
        raise web.HTTPRequestEntityTooLarge(max_size=16384, actual_size=request.content_length)
    try:
        raw = await request.json() if request.can_read_body else {}
    except json.JSONDecodeError:
        raise web.HTTPBadRequest(
            text=json.dumps({"error": "body is not valid JSON"}), content_type="application/json"
        ) from None
    if not isinstance(raw, dict):
        raise web.HTTPBadRequest(
            text=json.dumps({"error": "body must be a JSON object"}),
            content_type="application/json",
        )
    try:
        return model.model_validate(raw)
    except ValidationError as exc:
        raise web.HTTPBadRequest(
            text=json.dumps({"error": describe(exc)}), content_type="application/json"
        ) from None


def build_routes(web_app: web.Application) -> None:
    routes = web.RouteTableDef()

    @routes.get("/")
    async def index(request: web.Request) -> web.StreamResponse:
        page = static_dir() / "index.html"
        if not page.exists():
            return web.Response(text="wheelarm: static/index.html is missing", status=500)
        return web.FileResponse(page, headers={"Cache-Control": "no-cache"})

    @routes.get("/api/status")
    async def status(request: web.Request) -> web.Response:
        return web.Response(body=request.app[STATUS_KEY].json(), content_type="application/json")

    @routes.post("/api/target")
    async def target(request: web.Request) -> web.Response:
        req: TargetRequest = await read_body(request, TargetRequest)
        app = request.app[APP_KEY]
        try:
            if not req.confirm:
                return web.json_response(await app.preview_target(req.x, req.y, req.frame_seq))
            return web.json_response(
                await app.select_target(req.x, req.y, req.frame_seq), status=202
            )
        except TargetRejectedError as exc:
            return error(str(exc), getattr(exc, "status", 409))

    @routes.post("/api/cancel")
    async def cancel(request: web.Request) -> web.Response:
        request.app[APP_KEY].cancel_task()
        return web.json_response({"ok": True})

    @routes.post("/api/stop")
    async def stop(request: web.Request) -> web.Response:
        request.app[APP_KEY].stop_motion()
        return web.json_response({"ok": True, "state": request.app[APP_KEY].state})

    @routes.post("/api/power")
    async def power(request: web.Request) -> web.Response:
        req: PowerRequest = await read_body(request, PowerRequest)
        await request.app[APP_KEY].set_power(req.on)
        return web.json_response({"ok": True, "on": req.on})

    @routes.post("/api/jog")
    async def jog(request: web.Request) -> web.Response:
        req: JogRequest = await read_body(request, JogRequest)
        try:
            request.app[APP_KEY].jog(req.linear, req.angular)
        except TargetRejectedError as exc:
            return error(str(exc), 409)
        return web.json_response({"ok": True})

    @routes.get("/stream.mjpg")
    async def stream(request: web.Request) -> web.StreamResponse:
        return await mjpeg_handler(request, request.app[ENCODER_KEY])

    @routes.get("/snapshot.jpg")
    async def snapshot(request: web.Request) -> web.Response:
        return await snapshot_handler(request, request.app[ENCODER_KEY])

    @routes.get("/ws")
    async def websocket(request: web.Request) -> web.StreamResponse:
        return await request.app[WS_KEY].handle(request)

    @routes.get("/api/sim/truth")
    async def sim_truth(request: web.Request) -> web.Response:
        world = request.app[APP_KEY].sim_world()
        if world is None:
            return error("no simulator: the configured drivers are real hardware", 404)
        return web.json_response(world.truth())

    @routes.post("/api/sim/fault")
    async def sim_fault(request: web.Request) -> web.Response:
        world = request.app[APP_KEY].sim_world()
        if world is None:
            return error("no simulator: the configured drivers are real hardware", 404)
        req: FaultRequest = await read_body(request, FaultRequest)
        try:
            world.inject_fault(req.kind, req.duration_s)
        except ValueError as exc:
            return error(str(exc), 400)
        return web.json_response({"ok": True, "kind": req.kind, "duration_s": req.duration_s})

    @routes.delete("/api/sim/fault")
    async def sim_clear(request: web.Request) -> web.Response:
        world = request.app[APP_KEY].sim_world()
        if world is None:
            return error("no simulator: the configured drivers are real hardware", 404)
        world.clear_faults()
        return web.json_response({"ok": True})

    web_app.add_routes(routes)
    if static_dir().is_dir():
        web_app.router.add_static("/static/", static_dir(), show_index=False)


def create_web_app(app: App, start_app: bool = True) -> web.Application:
    """The aiohttp application around ``app``; it starts and stops ``app`` with itself."""
    web_app = web.Application(
        middlewares=[make_auth_middleware(app.token)], client_max_size=64 * 1024
    )
    web_app[APP_KEY] = app
    # Drawn first, under the vision's overlay that app.start() adds.
    app.overlays.append(FingerPathOverlay(app))
    encoder = FrameEncoder(app.topics.frames, app.clock, app.config.web.jpeg_quality, app.overlays)
    web_app[ENCODER_KEY] = encoder
    web_app[WS_KEY] = WebSocketHandler(app, encoder)
    web_app[STATUS_KEY] = StatusCache(app, web_app[WS_KEY])
    build_routes(web_app)

    async def lifecycle(_: web.Application) -> AsyncIterator[None]:
        if start_app:
            await app.start()
        task = asyncio.create_task(encoder.run(), name="jpeg encoder")
        yield
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        if start_app:
            await app.stop()

    async def end_long_requests(_: web.Application) -> None:
        # Runs before the server waits for handlers: streams and sockets never finish alone.
        app.halt("server shutting down")
        encoder.end_streams()
        for client in list(web_app[WS_KEY].registry.clients.values()):
            await client.ws.close(code=1001, message=b"server shutting down")

    web_app.on_shutdown.append(end_long_requests)
    web_app.cleanup_ctx.append(lifecycle)
    return web_app
