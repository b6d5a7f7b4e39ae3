"""A shutdown in the press window backs the finger off before the app stops: none left pressed."""

from __future__ import annotations

import asyncio

import pytest

from tests.task_harness import start_sim

pytestmark = [pytest.mark.slow]
RELEASE_LIMIT_S = 60.0  # wall time: only a hang would reach it (the world runs in lockstep)


async def test_a_shutdown_while_pressing_backs_the_finger_off_first() -> None:
    sim = await start_sim()
    try:
        await sim.touch()
        await sim.until(lambda: sim.world.true_force_n() > 2.0, 40, "the press")
        # What `wheelarm run` does on SIGTERM before it stops the stages and the drivers.
        signalled_s = sim.clock.now()
        sim.app.halt("signal received")
        release = asyncio.ensure_future(sim.app.release_touch(RELEASE_LIMIT_S))
        freed_s = await sim.until(release.done, 1.0, "the finger backed off")
        assert sim.world.true_force_n() == 0.0
        assert freed_s - signalled_s <= 1.0  # simulated seconds from the signal to a free finger
        reading = sim.app.topics.contacts.latest()
        assert reading is not None and not reading.contact
    finally:
        await sim.close()
    assert sim.world.true_force_n() == 0.0  # and still free once everything has stopped


async def test_a_shutdown_with_a_free_finger_does_not_wait() -> None:
    sim = await start_sim()
    try:
        sim.app.halt("signal received")
        release = asyncio.ensure_future(sim.app.release_touch(RELEASE_LIMIT_S))
        await sim.until(release.done, 0.1, "the release check")
    finally:
        await sim.close()
