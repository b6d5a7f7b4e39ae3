"""Per-client request rates for every route, a shared cap on the costly ones, STOP exempt."""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass

from aiohttp import web
from aiohttp.typedefs import Middleware

from wheelarm.web.refusals import refusal

Handler = Callable[[web.Request], Awaitable[web.StreamResponse]]
IsController = Callable[[web.Request], bool]
MAX_CLIENTS = 1024  # addresses remembered; more at once and the oldest are forgotten


@dataclass(frozen=True)
class Limit:
    """A token bucket: ``per_s`` sustained, ``burst`` at once; ``shared_per_s`` across every
    client but the controller (routes whose cost falls on the control path)."""

    per_s: float
    burst: float
    shared_per_s: float = math.inf


# Longest prefix first. A GUI polls status at 5 Hz and asks for buttons a few times a minute.
LIMITS: tuple[tuple[str, Limit | None], ...] = (
    ("/api/stop", None),  # never refused for rate: anyone must always be able to stop the arm
    ("/api/status", Limit(25.0, 50.0)),
    ("/api/buttons", Limit(4.0, 8.0, shared_per_s=8.0)),
    ("/api/jog", Limit(60.0, 60.0)),
    ("/api/sim/truth", Limit(25.0, 50.0)),
    ("/api/", Limit(10.0, 20.0)),
    ("/snapshot.jpg", Limit(10.0, 20.0, shared_per_s=30.0)),
    ("/stream.mjpg", Limit(1.0, 4.0)),
    ("/ws", Limit(2.0, 10.0)),
    ("/", Limit(50.0, 100.0)),
)
TOO_MANY = "too many requests: slow down"
# A refused caller that asks again at once waits this long for its 429 (the controller never
# does): a client polling flat out then costs the loop two answers a second, not hundreds.
REFUSAL_DELAY_S = 0.5


class Bucket:
    def __init__(self, limit_per_s: float, burst: float) -> None:
        self.per_s = limit_per_s
        self.burst = burst
        self.tokens = burst
        self.refilled_s = time.monotonic()

    def take(self, now_s: float) -> bool:
        self.tokens = min(self.burst, self.tokens + (now_s - self.refilled_s) * self.per_s)
        self.refilled_s = now_s
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True


class RateLimits:
    """Buckets per (client address, route) and per shared route; ``enabled`` for tests."""

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = enabled
        self._buckets: dict[tuple[str, str], Bucket] = {}
        self._shared: dict[str, Bucket] = {}

    def allow(self, address: str, path: str, controller: bool) -> bool:
        prefix, limit = next(((p, lim) for p, lim in LIMITS if path.startswith(p)), ("", None))
        if not self.enabled or limit is None:
            return True
        now_s = time.monotonic()
        key = (address, prefix)
        bucket = self._buckets.pop(key, None) or Bucket(limit.per_s, limit.burst)
        self._buckets[key] = bucket  # most recent last: the oldest are forgotten first
        while len(self._buckets) > MAX_CLIENTS:
            del self._buckets[next(iter(self._buckets))]
        if not bucket.take(now_s):
            return False
        if controller or math.isinf(limit.shared_per_s):
            return True  # the controller is never starved by the crowd
        shared = self._shared.setdefault(prefix, Bucket(limit.shared_per_s, limit.shared_per_s))
        return shared.take(now_s)


def make_rate_limit_middleware(limits: RateLimits, is_controller: IsController) -> Middleware:
    @web.middleware
    async def rate_limit(request: web.Request, handler: Handler) -> web.StreamResponse:
        address = request.remote or "?"
        controller = is_controller(request)
        if not limits.allow(address, request.path, controller):
            if not controller:
                await asyncio.sleep(REFUSAL_DELAY_S)
            return refusal(TOO_MANY, 429, {"Retry-After": "1"})
        return await handler(request)

    return rate_limit
