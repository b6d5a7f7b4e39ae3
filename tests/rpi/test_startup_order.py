"""``wheelarm run`` binds its port before it opens a device: a busy port touches no servo."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from wheelarm_rpi.emulator.dynamixel import DynamixelEmulator

from tests.rpi.servo_rig import HOME_Q, joint_options, servos_at
from wheelarm.bench.realtime import SERVING, ChildProcess

REPO = Path(__file__).resolve().parents[2]
START_LIMIT_S = 120.0


@pytest.fixture
def servos() -> Iterator[DynamixelEmulator]:
    emulator = DynamixelEmulator(servos_at(HOME_Q))
    yield emulator
    emulator.close()


def run_command(port: int, servos: DynamixelEmulator) -> list[str]:
    arm = {"driver": "dynamixel", "port": servos.port, "joints": joint_options()}
    return [
        sys.executable,
        "-m",
        "wheelarm.cli",
        "--set",
        f"drivers.arm={json.dumps(arm)}",
        "run",
        "--host",
        "127.0.0.1",
        "--port",
        str(port),
    ]


def test_a_busy_port_exits_2_in_one_line_having_opened_no_device(
    servos: DynamixelEmulator,
) -> None:
    with socket.create_server(("127.0.0.1", 0)) as running:  # the instance already serving
        port = running.getsockname()[1]
        done = subprocess.run(
            run_command(port, servos), cwd=REPO, capture_output=True, text=True, timeout=30
        )
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().splitlines() == [
        f"wheelarm: port {port} is in use — is wheelarm already running? Use --port to pick another"
    ]
    servos.drain()
    assert servos.received == []  # the servo bus was never opened


def test_a_free_port_does_open_the_servo_bus(servos: DynamixelEmulator) -> None:
    """The counterpart: the same command on a free port talks to the servos."""
    child = ChildProcess(run_command(0, servos), cwd=REPO)
    try:
        child.wait_for(SERVING, START_LIMIT_S, "wheelarm run")
        servos.drain()
        assert servos.received, "the arm driver never spoke to the bus"
    finally:
        child.stop()
