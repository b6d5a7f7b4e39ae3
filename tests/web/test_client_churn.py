"""A thousand phones come and go: the server keeps nothing of them."""

from __future__ import annotations

import asyncio
import gc

from tests.web.conftest import Harness
from tests.web.test_ws import connect, next_json
from wheelarm.bench.soak import process_use
from wheelarm.web.server import WS_KEY

CONNECTS = 1000
RSS_SLACK_MB = 8.0  # allocator noise; a leak of a few kB per client would show as more


async def test_a_thousand_connects_and_disconnects_leave_nothing_behind(harness: Harness) -> None:
    handler = harness.client.app[WS_KEY]
    encoder = handler.encoder

    async def visit(index: int) -> None:
        ws = await connect(harness)
        await next_json(ws, "hello")
        if index % 2:
            await ws.send_json({"type": "ping", "i": index})
            await next_json(ws, "pong")
        await ws.close()

    for index in range(50):  # warm up: imports, caches and pools reach their size
        await visit(index)
    await asyncio.sleep(0.1)
    gc.collect()
    before = process_use()
    tasks_before = {t.get_name() for t in asyncio.all_tasks()}
    for index in range(CONNECTS):
        await visit(index)
    for _ in range(100):  # the server side of the last close runs on the next loop turns
        tasks_after = {t.get_name() for t in asyncio.all_tasks()}
        if not handler.registry.clients and tasks_after <= tasks_before:
            break
        await asyncio.sleep(0.02)
    gc.collect()
    after = process_use()
    assert handler.registry.clients == {} and handler.registry.controller_id is None
    assert encoder.viewers == 0
    assert tasks_after <= tasks_before, tasks_after - tasks_before
    assert after["fds"] == before["fds"] and after["threads"] == before["threads"], (before, after)
    assert after["rss_mb"] - before["rss_mb"] < RSS_SLACK_MB, (before, after)
