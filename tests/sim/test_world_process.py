"""The simulated world in a process of its own: the sim drivers reach it over a Unix socket."""

from __future__ import annotations

import asyncio
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from wheelarm_sim.drivers import SimArm, SimCamera, SimContactSensor
from wheelarm_sim.extension import WORLD_READY as READY
from wheelarm_sim.frame_share import SHM_DIR
from wheelarm_sim.remote_world import RemoteWorld, WorldGoneError

from wheelarm.clock import RealClock
from wheelarm.config import ConfigError, load_config
from wheelarm.drivers import DriverContext, NoOptions
from wheelarm.errors import HardwareFaultError

CONFIG = Path(__file__).resolve().parents[2] / "config.yaml"
START_LIMIT_S = 60.0


@pytest.fixture
def world_process(tmp_path: Path) -> Iterator[tuple[subprocess.Popen[str], str]]:
    address = str(tmp_path / "world.sock")
    proc = subprocess.Popen(
        [sys.executable, "-m", "wheelarm_sim.world_server", "--address", address],
        cwd=CONFIG.parent,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    assert proc.stdout is not None
    deadline = time.monotonic() + START_LIMIT_S
    line = ""
    while time.monotonic() < deadline and READY not in line:
        line = proc.stdout.readline()
        if not line and proc.poll() is not None:
            break
    assert READY in line, f"the world process did not start: {line!r}"
    try:
        yield proc, address
    finally:
        proc.kill()
        proc.wait()


def test_the_drivers_run_the_arm_and_camera_of_a_world_process(
    world_process: tuple[subprocess.Popen[str], str],
) -> None:
    _, address = world_process
    config = load_config(CONFIG, [f"sim.world={address}"])

    async def run() -> None:
        context = DriverContext(RealClock(), config)
        arm = SimArm(NoOptions(), context)
        camera = SimCamera(NoOptions(), context)
        contact = SimContactSensor(NoOptions(), context)
        for driver in (camera, contact, arm):
            await driver.start()
        assert arm.world is camera.world, "one connection object for all the drivers"
        assert arm.capabilities.n_joints == 5
        frame = await camera.next_frame()
        assert frame.image.shape == (config.camera_model.height, config.camera_model.width, 3)
        assert frame.image.std() > 5.0, "a rendered panel, not a blank image"
        before = (await arm.read_state()).positions_rad
        await arm.command_velocity(np.array([0.2, 0.0, 0.0, 0.0, 0.0]))
        await asyncio.sleep(0.04)  # less than the servo watchdog: the command holds meanwhile
        after = (await arm.read_state()).positions_rad
        assert after[0] > before[0], "the world process moved the arm"
        assert (await contact.read()).contact is False
        world = arm.world
        assert isinstance(world, RemoteWorld)
        world.inject_fault("bus_timeout", 1.0)
        with pytest.raises(HardwareFaultError, match="bus timeout"):
            await arm.read_state()
        with pytest.raises(ValueError, match="duration_s"):
            world.inject_fault("host_stall")  # the world's own error crosses the socket
        truth = world.truth()
        assert truth["faults"], "the truth comes from the same world"
        assert truth["contacts"] == [], "the contact log crosses the socket too"
        with pytest.raises(ValueError, match="serves no call"):
            world.call("__init__")
        world.close()

    asyncio.run(run())


def test_a_world_process_that_went_away_is_a_hardware_fault(
    world_process: tuple[subprocess.Popen[str], str],
) -> None:
    proc, address = world_process
    world = RemoteWorld(address)
    assert world.n_joints == 5
    proc.kill()
    proc.wait()
    with pytest.raises(WorldGoneError, match=r"went away|does not answer"):
        world.joint_state()


def test_a_world_process_needs_the_wall_clock() -> None:
    with pytest.raises(ConfigError, match="wall clock"):
        load_config(CONFIG, ["sim.world=/tmp/x.sock", "sim.clock=lockstep"])


def test_frames_come_through_shared_memory_and_its_files_go_with_the_process(
    world_process: tuple[subprocess.Popen[str], str],
) -> None:
    proc, address = world_process
    world = RemoteWorld(address)
    k = world.frame_index_at(time.monotonic())  # the world runs on this monotonic clock
    first = world.render_frame(k)
    again = world.cached_frame(k)
    assert first.seq == k and again is not None and again.seq == k
    assert np.array_equal(first.image, again.image) and first.image.std() > 5.0
    assert first.image.flags.writeable and first.image.base is None  # a copy, not the slot
    slots = list(SHM_DIR.glob(f"wheelarm-frame-{proc.pid}-*"))
    assert slots, "the frame did not come through a shared slot"
    proc.terminate()
    proc.wait(10)
    assert not [p for p in slots if p.exists()], "the world left its frame files behind"
    world.close()
