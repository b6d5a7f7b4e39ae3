"""Fixtures: the whole app on the simulator with a lockstep clock the test drives."""

from __future__ import annotations

import functools
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from aiohttp.test_utils import TestClient

from wheelarm.app import App
from wheelarm.clock import LockstepClock
from wheelarm.config import Config, load_config
from wheelarm.web.rate_limits import RateLimits
from wheelarm.web.server import create_web_app

ROOT = Path(__file__).resolve().parents[2]
TOKEN = "test-token-123"


@dataclass
class Harness:
    """The app, its web client and the clock that moves simulated time."""

    app: App
    client: TestClient
    clock: LockstepClock

    @property
    def auth(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {TOKEN}"}

    async def get_json(self, path: str) -> Any:
        resp = await self.client.get(path, headers=self.auth)
        assert resp.status == 200, await resp.text()
        return await resp.json()

    async def post(self, path: str, body: Any = None) -> Any:
        return await self.client.post(path, json={} if body is None else body, headers=self.auth)


@functools.cache
def _config() -> Config:
    return load_config(ROOT / "config.yaml", ["sim.clock=lockstep", "sim.seed=3"])


@pytest.fixture
async def harness(
    aiohttp_client: Callable[..., Awaitable[TestClient]],
) -> AsyncIterator[Harness]:
    # Parsed and validated once (a tenth of a second a test); each app gets a copy of its own.
    config = _config().model_copy(deep=True)
    clock = LockstepClock()
    app = App(config, clock=clock, token=TOKEN)
    # The request rates are a wall-clock matter, tested on their own (test_rate_limits).
    client = await aiohttp_client(create_web_app(app, rate_limits=RateLimits(enabled=False)))
    await clock.advance(0.2)
    yield Harness(app, client, clock)
