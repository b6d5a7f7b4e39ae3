"""Who may call the API: the pairing token, a same-origin browser, a JSON body for every change."""

from __future__ import annotations

import base64
import binascii
import secrets
from collections.abc import Awaitable, Callable
from urllib.parse import urlsplit

from aiohttp import web
from aiohttp.typedefs import Middleware

from wheelarm.web.connections import mark_paired
from wheelarm.web.log_guard import printable
from wheelarm.web.refusals import refusal

PROTECTED_PREFIXES = ("/api/", "/stream.mjpg", "/snapshot.jpg", "/ws")
# Browsers cannot set headers on a WebSocket; the GUI offers the token as a second subprotocol,
# base64url-encoded so any token is a valid protocol name, and the server selects only this one.
WS_PROTOCOL = "wheelarm"
WS_TOKEN_PREFIX = "wheelarm.bearer."
MAX_ORIGIN_CHARS = 100
CHANGING_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})

Handler = Callable[[web.Request], Awaitable[web.StreamResponse]]


def ws_token_protocol(token: str) -> str:
    """The subprotocol name that carries ``token`` (what the GUI offers)."""
    encoded = base64.urlsafe_b64encode(token.encode()).decode().rstrip("=")
    return WS_TOKEN_PREFIX + encoded


def _token_from_protocols(header: str) -> str | None:
    for name in header.split(","):
        name = name.strip()
        if name.startswith(WS_TOKEN_PREFIX):
            encoded = name.removeprefix(WS_TOKEN_PREFIX)
            try:
                return base64.urlsafe_b64decode(encoded + "=" * (-len(encoded) % 4)).decode()
            except (binascii.Error, ValueError):  # not base64, not ASCII, not UTF-8 inside
                return None
    return None


def request_token(request: web.Request) -> str | None:
    header = request.headers.get("Authorization", "")
    if header.startswith("Bearer "):
        return header.removeprefix("Bearer ").strip()
    protocols = request.headers.get("Sec-WebSocket-Protocol")
    if protocols:
        token = _token_from_protocols(protocols)
        if token is not None:
            return token
    return request.query.get("token")


def origin_allowed(request: web.Request, allowed: list[str]) -> bool:
    """Browsers send Origin; it must be this server (as the browser reached it) or listed."""
    origin = request.headers.get("Origin")
    if origin is None:
        return True  # not a browser: the token alone decides
    if origin in allowed:
        return True
    try:
        return urlsplit(origin).netloc == request.host
    except ValueError:  # "http://[::1" and the like: no origin of ours
        return False


def make_auth_middleware(token: str, allowed_origins: list[str]) -> Middleware:
    @web.middleware
    async def auth(request: web.Request, handler: Handler) -> web.StreamResponse:
        if request.path.startswith(PROTECTED_PREFIXES):
            given = request_token(request)
            if given is None or not secrets.compare_digest(
                given.encode("utf-8", "surrogateescape"), token.encode()
            ):
                return refusal(
                    "pairing token missing or wrong: open the link wheelarm printed", 401
                )
            mark_paired(request)
            if not origin_allowed(request, allowed_origins):
                origin = printable(request.headers["Origin"], MAX_ORIGIN_CHARS)
                return refusal(f"origin {origin} is not this arm's page", 403)
            # A cross-site form or text/plain POST needs no preflight; a JSON one does.
            needs_json = request.method == "POST" or (
                request.method in CHANGING_METHODS and request.can_read_body
            )
            if needs_json and request.content_type != "application/json":
                return refusal("a command's body must be Content-Type: application/json", 415)
        return await handler(request)

    return auth
