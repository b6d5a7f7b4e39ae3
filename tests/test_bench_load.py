"""The load a real-time trial runs beside: many phones, each from an address of its own."""

from __future__ import annotations

import asyncio
import threading
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager

from aiohttp import web

from wheelarm.bench.load import Load, client_address

TOKEN = "load-test"


@contextmanager
def counting_server() -> Iterator[tuple[str, Counter[tuple[str, str]]]]:
    """A loopback server that counts requests by (peer address, path) and streams bytes."""
    seen: Counter[tuple[str, str]] = Counter()
    ready = threading.Event()
    loop = asyncio.new_event_loop()
    port: list[int] = []

    async def status(request: web.Request) -> web.Response:
        assert request.headers["Authorization"] == f"Bearer {TOKEN}"
        seen[(str(request.remote), request.path)] += 1
        return web.json_response({"state": "idle"})

    async def stream(request: web.Request) -> web.StreamResponse:
        seen[(str(request.remote), request.path)] += 1
        response = web.StreamResponse()
        await response.prepare(request)
        for _ in range(20):
            await response.write(b"x" * 1000)
            await asyncio.sleep(0.01)
        return response

    async def serve() -> web.AppRunner:
        app = web.Application()
        app.router.add_get("/api/status", status)
        app.router.add_get("/stream.mjpg", stream)
        runner = web.AppRunner(app)
        await runner.setup()
        site = web.TCPSite(runner, "127.0.0.1", 0)
        await site.start()
        port.append(runner.addresses[0][1])
        return runner

    def run() -> None:
        asyncio.set_event_loop(loop)
        runner = loop.run_until_complete(serve())
        ready.set()
        loop.run_forever()
        loop.run_until_complete(runner.cleanup())

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    ready.wait(10)
    try:
        yield f"http://127.0.0.1:{port[0]}", seen
    finally:
        loop.call_soon_threadsafe(loop.stop)
        thread.join(10)


def test_every_load_client_comes_from_an_address_of_its_own() -> None:
    assert client_address(0) == "127.0.1.1"
    assert len({client_address(i) for i in range(600)}) == 600
    with counting_server() as (url, seen):
        with Load(url, TOKEN, pollers=3, streams=2, hogs=1) as load:
            assert len(load.hogs) == 1 and load.hogs[0].poll() is None
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline and (
                len({a for a, p in seen if p == "/api/status"}) < 3
                or len({a for a, p in seen if p == "/stream.mjpg"}) < 2
            ):
                time.sleep(0.1)
        summary = load.summary()
    assert all(hog.poll() is not None for hog in load.hogs), "the spinning process is stopped"
    pollers = {a for a, p in seen if p == "/api/status"}
    streams = {a for a, p in seen if p == "/stream.mjpg"}
    assert len(pollers) == 3 and len(streams) == 2 and not pollers & streams
    assert "127.0.0.1" not in pollers | streams, "the bench's own address is left to the bench"
    assert summary["status_answered"] >= 3 and summary["status_refused"] == 0
    assert summary["stream_kb"] > 0
