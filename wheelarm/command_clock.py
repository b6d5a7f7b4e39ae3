"""The clock a one-shot command (doctor, calibrate) runs on, lockstep ones driven by the command."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from wheelarm.clock import Clock, LockstepClock, RealClock
from wheelarm.config import Config


@asynccontextmanager
async def command_clock(config: Config, clock: Clock | None = None) -> AsyncIterator[Clock]:
    """``clock`` when given (its caller drives it); else real time, or with ``sim.clock:
    lockstep`` a lockstep clock advanced here as fast as the CPU allows for as long as the
    block runs (nobody else would advance it: waits on it would never end)."""
    if clock is not None:
        yield clock
        return
    if config.sim.clock != "lockstep":
        yield RealClock()
        return
    own = LockstepClock()
    driver = asyncio.create_task(own.run_forever(), name="command lockstep")
    try:
        yield own
    finally:
        driver.cancel()
        await asyncio.gather(driver, return_exceptions=True)
