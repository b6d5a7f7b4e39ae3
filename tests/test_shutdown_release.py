"""A shutdown in the press window backs the finger off before the app stops: none left pressed."""

from __future__ import annotations

import asyncio
import signal
import time
from pathlib import Path

import pytest
from wheelarm_sim.remote_world import RemoteWorld

from tests.task_harness import start_sim
from wheelarm.bench.realtime import ApiClient, first_view, served_app
from wheelarm.bench.task import prepare_trial
from wheelarm.config import load_config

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


# --- On the wall clock: ``wheelarm run`` signalled while its finger presses a button. ---

CONFIG = Path(__file__).resolve().parents[1] / "config.yaml"
SEED = 1
PRESSING_N = 2.0  # the true force that says the finger is on the button
FREE_LIMIT_S = 1.0  # from SIGTERM to a true force of 0
EXIT_LIMIT_S = 5.0  # from SIGTERM to the process gone (systemd waits 15 s)


def touch_a_visible_button(api: ApiClient, targets: list[int]) -> None:
    _, visible = first_view(api, targets, limit_s=60.0)
    time.sleep(1.0)  # the sensors fill, as in the bench
    truth = api.get("/api/sim/truth")
    pixel = truth["buttons"][visible[0]]["pixel"]
    body = {"x": pixel[0], "y": pixel[1], "frame_seq": truth["frame_seq"]}
    code, reply = api.call("POST", "/api/target", body)
    assert code == 202, reply


def test_sigterm_while_pressing_frees_the_finger_within_1_s_and_exits() -> None:
    config = load_config(CONFIG)
    prepared = prepare_trial(config, SEED)
    with served_app(str(CONFIG), [], SEED, prepared, None) as (api, app, address):
        assert address is not None  # the world outlives the app: its force is read after
        world = RemoteWorld(address)
        try:
            touch_a_visible_button(api, prepared.targets)
            deadline_s = time.monotonic() + 90.0
            while world.true_force_n() < PRESSING_N:
                assert app.proc.poll() is None and time.monotonic() < deadline_s, "no press"
                time.sleep(0.005)
            pressing_n = world.true_force_n()
            signalled_s = time.monotonic()
            app.proc.send_signal(signal.SIGTERM)
            while world.true_force_n() > 0.0 and time.monotonic() - signalled_s < 10.0:
                time.sleep(0.005)
            freed_s = time.monotonic() - signalled_s
            app.proc.wait(timeout=30)
            exited_s = time.monotonic() - signalled_s
            time.sleep(0.5)  # the servos' own watchdog has stopped them by now
            after_n = world.true_force_n()
        finally:
            world.close()
    log = "".join(app.lines)
    print(
        f"pressing at {pressing_n:.2f} N; force 0 after {freed_s:.3f} s, exited after"
        f" {exited_s:.3f} s (code {app.proc.returncode}), {after_n:.2f} N 0.5 s later"
    )
    assert freed_s <= FREE_LIMIT_S, (freed_s, log[-2000:])
    assert after_n == 0.0
    assert exited_s <= EXIT_LIMIT_S, (exited_s, log[-2000:])
    assert app.proc.returncode == 0, log[-2000:]
    assert "Traceback" not in log, log[-3000:]
