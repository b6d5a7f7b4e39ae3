"""The aiohttp application: routes of the web API (docs/design.md §8) and its lifecycle."""

from __future__ import annotations

import asyncio
import json
import math
import time
from collections.abc import AsyncIterator
from functools import partial
from pathlib import Path
from typing import Any

from aiohttp import web

from wheelarm.app import App
from wheelarm.errors import TargetRejectedError
from wheelarm.extensions import load_extensions
from wheelarm.web.access_log import AccessLogger
from wheelarm.web.auth import make_auth_middleware
from wheelarm.web.commands import VIEW_ONLY, Caller, CommandError
from wheelarm.web.connections import BODY_TIMEOUT_S, IDLE_TIMEOUT_S
from wheelarm.web.json_input import MAX_BODY_BYTES, BadInputError, parse_object
from wheelarm.web.overlays import FingerPathOverlay
from wheelarm.web.rate_limits import RateLimits, make_rate_limit_middleware
from wheelarm.web.refusals import make_refusals_middleware, refusal
from wheelarm.web.stream import FrameEncoder, mjpeg_handler, snapshot_handler
from wheelarm.web.ws import WebSocketHandler

# In a checkout wheelarm/web/static links to the repository's static/; a wheel carries a copy.
PACKAGED_STATIC_DIR = Path(__file__).resolve().parent / "static"
SOURCE_STATIC_DIR = Path(__file__).resolve().parents[2] / "static"

APP_KEY = web.AppKey("wheelarm_app", App)
ENCODER_KEY = web.AppKey("encoder", FrameEncoder)
WS_KEY = web.AppKey("ws", WebSocketHandler)
LIMITS_KEY = web.AppKey("rate_limits", RateLimits)
CLIENT_HEADER = "X-Wheelarm-Client"  # a connected GUI's key (its hello): REST as that GUI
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
# Filled by `wheelarm run` once it listens (the link needs the port): {"link", "qr"}.
PAIRING_KEY = web.AppKey("pairing", dict)
NO_PAIRING = (
    "no link for another phone: this server listens on this machine only (wheelarm run "
    "--host 127.0.0.1), or it was not started by wheelarm run"
)


def static_dir() -> Path:
    """The GUI's files: the package's static/ (installed or linked), else the checkout's."""
    for candidate in (PACKAGED_STATIC_DIR, SOURCE_STATIC_DIR):
        if (candidate / "index.html").is_file():
            return candidate.resolve()
    return PACKAGED_STATIC_DIR


def error(message: str, status: int) -> web.Response:
    return refusal(message, status)


def _json_error(kind: type[web.HTTPError], message: str) -> web.HTTPError:
    return kind(text=json.dumps({"error": message}), content_type="application/json")


async def read_object(request: web.Request) -> dict[str, Any]:
    """The request's JSON object, bounded before parsing; a 4xx with one line when it is wrong."""
    too_large = f"body over the limit of {MAX_BODY_BYTES} bytes"
    if request.content_length is not None and request.content_length > MAX_BODY_BYTES:
        raise web.HTTPRequestEntityTooLarge(
            max_size=MAX_BODY_BYTES,
            actual_size=request.content_length,
            text=json.dumps({"error": too_large}),
            content_type="application/json",
        )
    try:
        async with asyncio.timeout(BODY_TIMEOUT_S):  # a body sent a byte a minute is no body
            raw = await request.read() if request.can_read_body else b""
    except TimeoutError:
        raise _json_error(web.HTTPRequestTimeout, "the body did not arrive in time") from None
    try:
        return parse_object(raw)
    except BadInputError as exc:
        raise web.HTTPBadRequest(
            text=json.dumps({"error": str(exc)}), content_type="application/json"
        ) from None


async def run_command(request: web.Request, kind: str) -> web.Response:
    """A REST command through the same layer as the WebSocket's."""
    commands = request.app[WS_KEY].commands
    body = await read_object(request)
    caller = Caller(commands.registry.by_key(request.headers.get(CLIENT_HEADER)))
    try:
        reply = await commands.run(kind, body, caller)
    except CommandError as exc:
        return error(exc.message, exc.status)
    return web.json_response(reply.body, status=reply.http_status)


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

    @routes.get("/api/buttons")
    async def buttons(request: web.Request) -> web.Response:
        seq_text = request.query.get("frame_seq")
        if seq_text is not None and not (seq_text.isdigit() and len(seq_text) <= 12):
            return error(f"frame_seq must be a frame number (got {seq_text[:20]!r})", 400)
        try:
            body = await request.app[APP_KEY].list_buttons(
                int(seq_text) if seq_text is not None else None
            )
        except TargetRejectedError as exc:
            return error(str(exc), exc.status)
        return web.json_response(body)

    @routes.get("/api/pairing")
    async def pairing(request: web.Request) -> web.Response:
        # A paired phone already holds the token: showing it to a second phone reveals nothing
        # new, and the second phone is as trusted as whoever holds the first.
        body = request.app[PAIRING_KEY]
        if not body:
            return error(NO_PAIRING, 404)
        return web.json_response(body, headers={"Cache-Control": "no-store"})

    for kind in ("target", "cancel", "stop", "power", "jog"):
        routes.post(f"/api/{kind}")(partial(run_command, kind=kind))

    @routes.get("/stream.mjpg")
    async def stream(request: web.Request) -> web.StreamResponse:
        return await mjpeg_handler(request, request.app[ENCODER_KEY])

    @routes.get("/snapshot.jpg")
    async def snapshot(request: web.Request) -> web.Response:
        return await snapshot_handler(request, request.app[ENCODER_KEY])

    @routes.get("/ws")
    async def websocket(request: web.Request) -> web.StreamResponse:
        return await request.app[WS_KEY].handle(request)

    web_app.add_routes(routes)
    for extension in load_extensions():
        web_app.add_routes(extension.web_routes(web_app[APP_KEY]))
    if static_dir().is_dir():
        web_app.router.add_static("/static/", static_dir(), show_index=False)


def controls(request: web.Request) -> bool:
    """The request may change the arm's state: the controlling GUI's, or a script's while no
    GUI controls (the rule of every command, docs/design.md §8.1)."""
    commands = request.app[WS_KEY].commands
    return commands.may_command(
        Caller(commands.registry.by_key(request.headers.get(CLIENT_HEADER)))
    )


def require_control(request: web.Request) -> None:
    """Raise the 403 ``view only`` refusal unless the request :func:`controls` the arm."""
    if not controls(request):
        raise _json_error(web.HTTPForbidden, VIEW_ONLY)


def _is_controller(request: web.Request) -> bool:
    if WS_KEY not in request.app:
        return False
    registry = request.app[WS_KEY].registry
    client = registry.by_key(request.headers.get(CLIENT_HEADER))
    return client is not None and registry.is_controller(client)


def make_runner(web_app: web.Application, shutdown_timeout_s: float) -> web.AppRunner:
    """The runner ``wheelarm run`` serves ``web_app`` with: the access log, idle timeouts."""
    return web.AppRunner(
        web_app,
        handle_signals=False,
        shutdown_timeout=shutdown_timeout_s,
        access_log_class=AccessLogger,
        keepalive_timeout=IDLE_TIMEOUT_S,
    )


def create_web_app(
    app: App, start_app: bool = True, rate_limits: RateLimits | None = None
) -> web.Application:
    """The aiohttp application around ``app``; it starts and stops ``app`` with itself."""
    limits = rate_limits if rate_limits is not None else RateLimits()
    web_app = web.Application(
        middlewares=[
            make_refusals_middleware(MAX_BODY_BYTES),
            make_rate_limit_middleware(limits, _is_controller),
            make_auth_middleware(app.token, app.config.web.allowed_origins),
        ],
        client_max_size=MAX_BODY_BYTES,
    )
    web_app[APP_KEY] = app
    web_app[LIMITS_KEY] = limits
    web_app[PAIRING_KEY] = {}
    # Drawn first, under the vision's overlay that app.start() adds.
    app.overlays.append(FingerPathOverlay(app))
    encoder = FrameEncoder(
        app.topics.frames,
        app.clock,
        app.config.web.jpeg_quality,
        app.overlays,
        give_way=app.give_way,
    )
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
