"""Connection caps that drop strangers first, and a rate limit on every route but STOP."""

from __future__ import annotations

import asyncio
import contextlib
import socket
from collections.abc import AsyncIterator

import pytest

from tests.web.conftest import TOKEN, _config
from wheelarm.app import App
from wheelarm.clock import LockstepClock
from wheelarm.web.connections import ConnectionGuard, GuardedSockSite
from wheelarm.web.rate_limits import LIMITS, RateLimits
from wheelarm.web.server import create_web_app, make_runner

HOST = "127.0.0.1"
READ_LIMIT_S = 20.0  # generous: only a hang reaches it


@pytest.fixture
async def small_server() -> AsyncIterator[tuple[int, ConnectionGuard]]:
    app = App(_config().model_copy(deep=True), clock=LockstepClock(), token=TOKEN)
    runner = make_runner(create_web_app(app, rate_limits=RateLimits(enabled=False)), 1.5)
    await runner.setup()
    sock = socket.create_server((HOST, 0))
    guard = ConnectionGuard(max_connections=6, max_per_address=4)
    await GuardedSockSite(runner, sock, guard).start()
    try:
        yield sock.getsockname()[1], guard
    finally:
        await runner.cleanup()


async def status_over(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> bytes:
    head = f"GET /api/status HTTP/1.1\r\nHost: {HOST}\r\nAuthorization: Bearer {TOKEN}\r\n\r\n"
    writer.write(head.encode())
    await writer.drain()
    async with asyncio.timeout(READ_LIMIT_S):
        head_bytes = await reader.readuntil(b"\r\n\r\n")
        length = next(
            int(line.split(b":")[1])
            for line in head_bytes.split(b"\r\n")
            if line.lower().startswith(b"content-length:")
        )
        await reader.readexactly(length)  # the body too: the connection is kept for the next
    return head_bytes


async def test_strangers_are_dropped_to_make_room_and_the_paired_phone_is_served(
    small_server: tuple[int, ConnectionGuard],
) -> None:
    port, guard = small_server
    paired = await asyncio.open_connection(HOST, port)
    assert (await status_over(*paired)).startswith(b"HTTP/1.1 200")
    strangers = [await asyncio.open_connection(HOST, port) for _ in range(10)]
    try:
        # Every one of them was accepted, each in turn pushing out an older idle stranger.
        for _ in range(100):
            if len(guard.open) <= guard.max_per_address:
                break
            await asyncio.sleep(0.01)
        assert len(guard.open) == guard.max_per_address
        # The paired connection was never the one dropped: it answers still.
        assert (await status_over(*paired)).startswith(b"HTTP/1.1 200")
        assert sum(h.paired for h in guard.open) == 1
    finally:
        for _, writer in [*strangers, paired]:
            writer.close()
            with contextlib.suppress(ConnectionError):
                await writer.wait_closed()


def test_every_route_has_a_rate_but_stop() -> None:
    limits = RateLimits()
    stops = [limits.allow("10.0.0.2", "/api/stop", controller=False) for _ in range(500)]
    assert all(stops)
    paths = ("/api/status", "/api/buttons", "/api/target", "/api/sim/fault", "/ws", "/")
    for i, path in enumerate(paths):
        answers = [limits.allow(f"10.0.2.{i}", path, controller=False) for _ in range(500)]
        assert not all(answers), path
        assert any(answers), path
    assert {prefix for prefix, _ in LIMITS} >= {"/api/buttons", "/stream.mjpg", "/snapshot.jpg"}


def test_a_crowd_polling_buttons_cannot_starve_the_controller() -> None:
    limits = RateLimits()
    crowd = [f"10.0.1.{i}" for i in range(20)]
    for _ in range(20):
        for address in crowd:
            limits.allow(address, "/api/buttons", controller=False)
    # The crowd has spent the shared allowance: a newcomer waits, the controller does not.
    assert not limits.allow("10.0.1.99", "/api/buttons", controller=False)
    assert limits.allow("10.0.0.7", "/api/buttons", controller=True)
