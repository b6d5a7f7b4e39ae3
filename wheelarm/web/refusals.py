"""Every refusal in the API's one JSON shape: aiohttp's own 4xx, bad header bytes, hang-ups."""

from __future__ import annotations

import errno
from collections.abc import Awaitable, Callable

from aiohttp import web
from aiohttp.typedefs import Middleware

MAX_PATH_CHARS = 2048
# The headers the server reads: each must be printable ASCII (a token, an origin, a key).
READ_HEADERS = (
    "Host",
    "Authorization",
    "Sec-WebSocket-Protocol",
    "Origin",
    "X-Wheelarm-Client",
    "Content-Type",
    "Content-Length",
    "Upgrade",
    "Connection",
)
# What a file system says about a name no file has (too long, a file used as a folder, …).
NO_SUCH_FILE = frozenset(
    {errno.ENOENT, errno.ENAMETOOLONG, errno.ENOTDIR, errno.EINVAL, errno.ELOOP}
)
REASONS = {
    404: "no such path",
    405: "method not allowed here",
    413: "body over the limit of {limit} bytes",
}

Handler = Callable[[web.Request], Awaitable[web.StreamResponse]]


def refusal(message: str, status: int, headers: dict[str, str] | None = None) -> web.Response:
    """The API's refusal: ``{"error": "…"}`` on one line."""
    return web.json_response({"error": message}, status=status, headers=headers)


def bad_header(request: web.Request) -> str | None:
    for name in READ_HEADERS:
        for value in request.headers.getall(name, ()):
            if not (value.isascii() and value.isprintable()):
                return f"header {name} is not plain ASCII text"
    return None


def make_refusals_middleware(max_body_bytes: int) -> Middleware:
    @web.middleware
    async def refusals(request: web.Request, handler: Handler) -> web.StreamResponse:
        if len(request.raw_path) > MAX_PATH_CHARS:
            return refusal(f"path over {MAX_PATH_CHARS} characters", 414)
        problem = bad_header(request)
        if problem is not None:
            return refusal(problem, 400)
        try:
            return await handler(request)
        except web.HTTPException as exc:
            if exc.status < 400 or exc.content_type == "application/json":
                raise
            headers = {"Allow": exc.headers["Allow"]} if "Allow" in exc.headers else None
            message = REASONS.get(exc.status, exc.reason).format(limit=max_body_bytes)
            return refusal(message, exc.status, headers)
        except ConnectionError:
            # The client hung up (mid-body, say): nobody to answer, nothing wrong here.
            return refusal("connection closed by the client", 400)
        except OSError as exc:
            if request.path.startswith("/static/") and exc.errno in NO_SUCH_FILE:
                return refusal(REASONS[404], 404)
            raise

    return refusals
