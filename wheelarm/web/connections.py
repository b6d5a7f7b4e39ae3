"""Connection hygiene: caps per address and in all, strangers dropped first, idle ones timed out."""

from __future__ import annotations

import asyncio
import json
import logging
import math
import resource
import time
from collections.abc import Callable
from typing import Any

from aiohttp import web
from aiohttp.web_protocol import RequestHandler

from wheelarm.web.log_guard import REPEAT_KEY

log = logging.getLogger(__name__)

# aiohttp's keep-alive timer also ends a connection whose request head never completes, so one
# figure bounds idle, silent and half-sent connections alike.
IDLE_TIMEOUT_S = 10.0
BODY_TIMEOUT_S = 10.0  # a request's body, once its head has arrived
MAX_CONNECTIONS = 200
MAX_PER_ADDRESS = 32  # a phone opens a handful; the rest of a crowd behind one NAT waits
# deploy/wheelarm.service's LimitNOFILE is sized to MAX_CONNECTIONS plus what the app itself
# holds open (devices, thread pipes, the world socket, logs), with room to spare.
# Below this open-file limit the app says so at start (MAX_CONNECTIONS, the app's own hundred
# or so, and room): the accept loop may then find the file table full.
FILES_WANTED = 512
ACCEPT_OUT_OF_FILES = "socket.accept() out of system resource"  # asyncio's words
ACCEPT_LOG_INTERVAL_S = 10.0  # the accept loop's errors: one line per interval at most


def file_limit() -> float:
    soft, _ = resource.getrlimit(resource.RLIMIT_NOFILE)
    return math.inf if soft == resource.RLIM_INFINITY else float(soft)


class AcceptErrorLog:
    """The loop's exception handler for the accept loop's errors: asyncio reports a full file
    table once per waiting connection and attempt; this says so once per interval, with a
    count, and hands every other error on."""

    def __init__(self, previous: Callable[..., object] | None) -> None:
        self.previous = previous
        self.unlogged = 0
        self.logged_s = -ACCEPT_LOG_INTERVAL_S

    def __call__(self, loop: asyncio.AbstractEventLoop, context: dict[str, Any]) -> None:
        # Each failed accept also schedules a retry; those left when the server closes fail on
        # its closed socket (ValueError): the same trouble, not another.
        retry = "_start_serving" in repr(context.get("handle"))
        if context.get("message") != ACCEPT_OUT_OF_FILES and not retry:
            if self.previous is not None:
                self.previous(loop, context)
            else:
                loop.default_exception_handler(context)
            return
        self.unlogged += 1
        now_s = time.monotonic()
        if retry or now_s - self.logged_s < ACCEPT_LOG_INTERVAL_S:
            return
        error = context.get("exception")
        log.error(
            "cannot accept connections: %s (%d times since the last such line); they wait",
            error if error is not None else context.get("message"),
            self.unlogged,
        )
        self.unlogged = 0
        self.logged_s = now_s


class ConnectionGuard:
    """Admits a connection, or drops the oldest stranger's (never a paired one) to make room."""

    def __init__(
        self, max_connections: int = MAX_CONNECTIONS, max_per_address: int = MAX_PER_ADDRESS
    ) -> None:
        self.max_connections = max_connections
        limit = file_limit()
        if limit < FILES_WANTED:
            log.warning(
                "open-file limit %d, below the %d wanted: connections may wait; raise LimitNOFILE",
                limit,
                FILES_WANTED,
            )
        self.max_per_address = max_per_address
        self.open: dict[GuardedRequestHandler, str] = {}  # oldest first
        self.refused = 0

    def admit(self, handler: GuardedRequestHandler, address: str) -> bool:
        same = [h for h, a in self.open.items() if a == address]
        if len(same) >= self.max_per_address and not self._drop_stranger(same):
            return self._refuse(address, "from one address")
        if len(self.open) >= self.max_connections and not self._drop_stranger(list(self.open)):
            return self._refuse(address, "in all")
        self.open[handler] = address
        return True

    def release(self, handler: GuardedRequestHandler) -> None:
        self.open.pop(handler, None)

    def _drop_stranger(self, candidates: list[GuardedRequestHandler]) -> bool:
        stranger = next((h for h in candidates if not h.paired), None)
        if stranger is None:
            return False
        self.release(stranger)
        stranger.force_close()
        if stranger.transport is not None:
            stranger.transport.abort()
        return True

    def _refuse(self, address: str, where: str) -> bool:
        self.refused += 1
        # A few lines per interval at most: the log guard limits the repeats of this kind.
        log.warning(
            "refusing connections from %s: too many open %s",
            address,
            where,
            extra={REPEAT_KEY: "connection refused"},
        )
        return False

    def factory(self, server: web.Server) -> Callable[[], GuardedRequestHandler]:
        def make() -> GuardedRequestHandler:
            # The arguments web.Server gives its own handlers (the runner's keep-alive, logs).
            kwargs: dict[str, Any] = dict(server._kwargs)
            return GuardedRequestHandler(self, server, loop=server._loop, **kwargs)

        return make


class GuardedRequestHandler(RequestHandler):
    """aiohttp's connection handler, counted by the guard, its parse errors in the API's JSON."""

    def __init__(self, guard: ConnectionGuard, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.guard = guard
        self.paired = False  # set once a request on it carried the pairing token
        self.admitted = False

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        peer = transport.get_extra_info("peername")
        address = str(peer[0]) if isinstance(peer, tuple) and peer else "?"
        if not self.guard.admit(self, address):
            transport.close()  # nothing was read or written: it goes at once
            return
        self.admitted = True
        super().connection_made(transport)

    def connection_lost(self, exc: BaseException | None) -> None:
        self.guard.release(self)
        if self.admitted:
            super().connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        if self.admitted:
            super().data_received(data)

    def eof_received(self) -> None:
        if self.admitted:
            super().eof_received()

    def handle_error(
        self,
        request: Any,
        status: int = 500,
        exc: BaseException | None = None,
        message: str | None = None,
    ) -> web.StreamResponse:
        response = super().handle_error(request, status, exc, message)
        if status == 400:
            # A request aiohttp could not parse: the same one-line JSON as every refusal.
            body = json.dumps({"error": "malformed HTTP request"}).encode()
            response = web.Response(body=body, status=400, content_type="application/json")
            response.force_close()
        return response


def mark_paired(request: web.Request) -> None:
    """The request carried the token: its connection is no stranger's, never dropped for room."""
    protocol = request.protocol
    if isinstance(protocol, GuardedRequestHandler):
        protocol.paired = True


class GuardedSockSite(web.SockSite):
    """A SockSite whose connections go through ``guard``."""

    def __init__(self, runner: web.BaseRunner, sock: Any, guard: ConnectionGuard) -> None:
        super().__init__(runner, sock)
        self.guard = guard

    async def start(self) -> None:
        # BaseSite.start registers the site; SockSite.start would serve with plain handlers.
        await web.BaseSite.start(self)
        server = self._runner.server
        assert isinstance(server, web.Server)
        loop = asyncio.get_running_loop()
        # Kept after the site stops: the retries of failed accepts may fire later still.
        handler = loop.get_exception_handler()
        if not isinstance(handler, AcceptErrorLog):
            loop.set_exception_handler(AcceptErrorLog(handler))
        self._server = await loop.create_server(
            self.guard.factory(server), sock=self._sock, backlog=self._backlog
        )
