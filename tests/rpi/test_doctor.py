"""``wheelarm doctor`` against emulated devices: every check passes, and each fault is named."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import yaml
from gpiozero import Device
from gpiozero.pins.mock import MockFactory
from wheelarm_rpi.emulator.dynamixel import DynamixelEmulator
from wheelarm_rpi.emulator.hcsr04 import HCSR04Emulator
from wheelarm_rpi.emulator.mcp3008 import MCP3008Emulator
from wheelarm_rpi.gpio_support import PIN_FACTORY_KEY

from wheelarm.config import Config
from wheelarm.doctor import CheckResult, all_passed, format_table, run_doctor

from .conftest import ROOT
from .servo_rig import HOME_Q, IDS, joint_options, servos_at
from .video_rig import write_video


@dataclass
class Bench:
    """Every device of config.pi.yaml, emulated."""

    config: Config
    shared: dict[str, Any]
    servos: DynamixelEmulator
    sonar: HCSR04Emulator
    adc: MCP3008Emulator


@pytest.fixture
def bench(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Bench]:
    factory = MockFactory()
    monkeypatch.setattr(Device, "pin_factory", factory)  # gpiozero's software SPI needs it
    sonar = HCSR04Emulator(factory, 23, 24, distance_m=0.61)
    adc = MCP3008Emulator(factory)
    adc.volts[0] = 0.05
    servos = DynamixelEmulator(servos_at(HOME_Q))
    data = yaml.safe_load((ROOT / "config.pi.yaml").read_text())
    drivers = data["drivers"]
    drivers["camera"] = {"driver": "video", "path": str(write_video(tmp_path / "v.avi"))}
    drivers["arm"].update(port=servos.port, joints=joint_options(), timeout_s=0.25)
    model = {"width": 160, "height": 120, "cx": 79.5, "cy": 59.5}  # the recording's size
    config = Config.model_validate(
        {"robot": data["robot"], "drivers": drivers, "camera_model": model}
    )
    yield Bench(config, {PIN_FACTORY_KEY: factory}, servos, sonar, adc)
    servos.close()


def by_device(results: list[CheckResult], device: str) -> list[CheckResult]:
    return [r for r in results if r.device == device]


async def test_every_device_passes_when_healthy(bench: Bench) -> None:
    results = await run_doctor(bench.config, shared=bench.shared)
    assert all_passed(results), format_table(results)
    assert {r.status for r in results} == {"pass"}
    assert "0.610 m" in by_device(results, "range")[0].detail
    arm = by_device(results, "arm")
    assert len(arm) == 1 + len(IDS)  # the joint state, then one row per servo
    assert "36 °C" in arm[1].detail and "12.0 V" in arm[1].detail
    table = format_table(results)
    assert table.splitlines()[0].split() == ["device", "driver", "result", "detail"]
    assert table.endswith("all devices pass")


async def test_faults_show_as_failed_or_warned_rows(bench: Bench) -> None:
    bench.sonar.distance_m = None
    bench.adc.volts[0] = 2.5  # somebody leans on the finger
    bench.servos.inject_hardware_error(IDS[2], 1 << 2)
    results = await run_doctor(bench.config, shared=bench.shared)
    assert not all_passed(results)
    assert by_device(results, "range")[0].status == "fail"
    assert "no_echo" in by_device(results, "range")[0].detail
    assert by_device(results, "contact")[0].status == "warn"
    arm = by_device(results, "arm")
    assert arm[0].status == "fail" and "overheating" in arm[0].detail
    assert by_device(results, "camera")[0].status == "pass"
    assert "failed" in format_table(results).splitlines()[-1]


async def test_a_device_that_cannot_start_is_one_failed_row(bench: Bench, tmp_path: Path) -> None:
    bench.config.drivers.camera = type(bench.config.drivers.camera)(
        driver="video", path=str(tmp_path / "missing.avi")
    )
    results = await run_doctor(bench.config, shared=bench.shared, kinds=("camera",))
    (row,) = results
    assert row.status == "fail" and "cannot start" in row.detail and "missing.avi" in row.detail


async def test_servo_out_of_reach_is_reported_with_its_id(bench: Bench) -> None:
    bench.servos.faults.missing_ids = {IDS[4]}
    (row,) = await run_doctor(bench.config, shared=bench.shared, kinds=("arm",))
    assert row.status == "fail" and f"servo {IDS[4]} does not answer" in row.detail


def test_pi_config_is_valid_and_fits_the_servos(config: Config) -> None:
    from wheelarm_rpi.dynamixel_arm import DynamixelArm, DynamixelOptions

    from wheelarm.clock import RealClock
    from wheelarm.config import load_config
    from wheelarm.drivers import DriverContext

    pi = load_config(ROOT / "config.pi.yaml")
    assert [pi.drivers.camera.driver, pi.drivers.range.driver] == ["picamera2", "hcsr04"]
    assert [pi.drivers.contact.driver, pi.drivers.arm.driver] == ["fsr_mcp3008", "dynamixel"]
    opts = DynamixelOptions.model_validate(pi.drivers.arm.options())
    DynamixelArm(opts, DriverContext(RealClock(), pi, {})).check_tick_ranges()


def test_systemd_unit_runs_the_pi_config_at_boot() -> None:
    import configparser

    unit = configparser.ConfigParser(strict=False)
    unit.read(ROOT / "deploy" / "wheelarm.service")
    assert unit["Service"]["ExecStart"].endswith("wheelarm run --config /etc/wheelarm/config.yaml")
    assert unit["Install"]["WantedBy"] == "multi-user.target"


async def test_with_a_lockstep_sim_the_doctor_drives_its_own_lockstep_clock(
    config: Config,
) -> None:
    from wheelarm_sim.world import SHARED_KEY

    from wheelarm.clock import LockstepClock

    config.sim.clock = "lockstep"
    shared: dict[str, Any] = {}
    results = await run_doctor(config, shared=shared)
    assert {r.status for r in results} == {"pass"}, format_table(results)
    clock = shared[SHARED_KEY].clock
    assert isinstance(clock, LockstepClock)
    # Five camera frames at 30 frames/s and five sonar pings at 16 Hz went by in simulated time.
    assert clock.now() >= 4 / 30 + 4 / 16


def test_doctor_command_on_the_lockstep_simulator(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from wheelarm.cli import main

    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "1")  # main() sets it; keep it to this test
    code = main(["doctor", "--config", str(ROOT / "config.yaml"), "--set", "sim.clock=lockstep"])
    out = capsys.readouterr().out
    assert code == 0, out
    rows = {line.split()[0]: line.split()[2] for line in out.splitlines()[2:6]}
    assert rows == {"camera": "PASS", "range": "PASS", "contact": "PASS", "arm": "PASS"}
    assert out.rstrip().endswith("all devices pass")
