"""Clocks: wall time for interactive runs, a lockstep simulated clock for tests and benchmarks."""

from __future__ import annotations

import asyncio
import heapq
import itertools
import time
from collections.abc import Awaitable, Callable
from typing import Protocol, TypeVar

T = TypeVar("T")


class Clock(Protocol):
    """Time source every stage and driver uses instead of the loop's own time."""

    lockstep: bool

    def now(self) -> float: ...

    async def sleep(self, dt_s: float) -> None: ...

    async def sleep_until(self, t_s: float) -> None: ...

    async def run_blocking(self, fn: Callable[..., T], *args: object) -> T: ...


async def wait_for(clock: Clock, aw: Awaitable[T], timeout_s: float) -> T:
    """Like asyncio.wait_for, but the timeout runs on ``clock``; raises TimeoutError."""
    task = asyncio.ensure_future(aw)
    timer = asyncio.ensure_future(clock.sleep(timeout_s))
    try:
        done, _ = await asyncio.wait({task, timer}, return_when=asyncio.FIRST_COMPLETED)
    finally:
        timer.cancel()
    if task in done:
        return task.result()
    task.cancel()
    raise TimeoutError(f"no result within {timeout_s:.3f} s")


class RealClock:
    """Monotonic wall time; blocking work runs in the default executor."""

    lockstep = False

    def now(self) -> float:
        return time.monotonic()

    async def sleep(self, dt_s: float) -> None:
        await asyncio.sleep(max(0.0, dt_s))

    async def sleep_until(self, t_s: float) -> None:
        await asyncio.sleep(max(0.0, t_s - self.now()))

    async def run_blocking(self, fn: Callable[..., T], *args: object) -> T:
        return await asyncio.to_thread(fn, *args)


class LockstepClock:
    """Simulated time that only advances when every task is waiting on it.

    Time jumps straight to the earliest sleeper once the loop has settled; blocking jobs run on
    the loop's thread in its order, so a seeded run is reproducible and runs as fast as one core
    allows.
    """

    lockstep = True

    def __init__(self, start_s: float = 0.0, settle_rounds: int = 20) -> None:
        self._t = start_s
        self._heap: list[tuple[float, int, asyncio.Future[None]]] = []
        self._order = itertools.count()
        self._settle_rounds = settle_rounds
        self._jobs = 0
        self._threads = 0
        self._sleeper_added: asyncio.Event | None = None

    def now(self) -> float:
        return self._t

    async def sleep(self, dt_s: float) -> None:
        await self.sleep_until(self._t + max(0.0, dt_s))

    async def sleep_until(self, t_s: float) -> None:
        if t_s <= self._t:
            await asyncio.sleep(0)
            return
        fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        heapq.heappush(self._heap, (t_s, next(self._order), fut))
        if self._sleeper_added is not None:
            self._sleeper_added.set()
        await fut

    async def run_blocking(self, fn: Callable[..., T], *args: object) -> T:
        # Time stands still while the job runs: simulated compute is free. It runs right here,
        # on the loop's thread, so that jobs finish in the loop's (deterministic) order and not
        # in whichever order threads happen to: a seed then fixes every result.
        try:
            return fn(*args)
        finally:
            self._jobs += 1

    async def run_in_thread(self, fn: Callable[..., T], *args: object) -> T:
        """A blocking job in a thread of its own; time still stands still until it ends (for
        benchmarks that time stages on a core of their own; a seed no longer fixes the run)."""
        self._threads += 1
        try:
            return await asyncio.to_thread(fn, *args)
        finally:
            self._threads -= 1
            self._jobs += 1

    async def _settle(self) -> None:
        # Settled: this many loop rounds in a row with no job in a thread and none finishing
        # (what a job computed usually sets off more work, one round at a time).
        idle, jobs = 0, self._jobs
        while idle < self._settle_rounds:
            if self._threads:
                idle = 0
                await asyncio.sleep(0.0002)
                continue
            await asyncio.sleep(0)
            idle = idle + 1 if self._jobs == jobs else 0
            jobs = self._jobs

    def _pop_due(self) -> None:
        t_next = self._heap[0][0]
        self._t = max(self._t, t_next)
        while self._heap and self._heap[0][0] <= self._t:
            _, _, fut = heapq.heappop(self._heap)
            if not fut.done():
                fut.set_result(None)

    async def advance(self, dt_s: float) -> None:
        """Run every sleeper due within the next ``dt_s`` simulated seconds, in order."""
        await self.run_until(self._t + dt_s)

    async def run_until(self, t_s: float) -> None:
        """Advance to ``t_s``, waking sleepers in time order and letting the loop settle."""
        while True:
            await self._settle()
            self._heap = [h for h in self._heap if not h[2].done()]
            heapq.heapify(self._heap)
            if not self._heap or self._heap[0][0] > t_s:
                self._t = max(self._t, t_s)
                await self._settle()
                return
            self._pop_due()

    async def run_forever(self) -> None:
        """Advance as fast as possible for as long as anything sleeps (interactive lockstep)."""
        self._sleeper_added = asyncio.Event()
        while True:
            await self._settle()
            self._heap = [h for h in self._heap if not h[2].done()]
            heapq.heapify(self._heap)
            if not self._heap:
                self._sleeper_added.clear()
                await self._sleeper_added.wait()
                continue
            self._pop_due()
