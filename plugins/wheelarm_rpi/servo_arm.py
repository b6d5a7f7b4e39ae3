"""Arm driver over a serial servo bus: feedback, velocity→goal conversion, halt and reconnect."""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar, Protocol, TypeVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from wheelarm.drivers import (
    ArmCapabilities,
    ArmDriver,
    DriverContext,
    Health,
    JointState,
    ServoReport,
)
from wheelarm.errors import ConfigError, HardwareFaultError
from wheelarm_rpi.errors import BusError, ServoHardwareError
from wheelarm_rpi.servo_joints import JointMap, ServoJointOptions

log = logging.getLogger(__name__)
T = TypeVar("T")


class ServoArmOptions(BaseModel):
    """Options every serial servo arm shares (the protocol drivers add their own)."""

    model_config = ConfigDict(extra="forbid")

    port: str = Field("/dev/ttyUSB0", description="serial device of the bus adapter")
    baudrate: int = Field(1_000_000, gt=0, description="bus speed (bit/s)")
    timeout_s: float = Field(0.05, gt=0, le=1.0, description="wait for a servo's answer (s)")
    retries: int = Field(1, ge=0, le=5, description="repeats of a request that got no answer")
    joints: list[ServoJointOptions] = Field(description="one servo per robot joint, base to tip")
    max_lead_periods: float = Field(
        1.0,
        gt=0,
        le=10.0,
        description="goals lead the measured position by at most this many control periods' "
        "travel at the commanded speed",
    )
    reconnect_interval_s: float = Field(1.0, gt=0, description="retry a failed bus this often (s)")
    torque_off_on_stop: bool = Field(
        False, description="release the servos on shutdown (false: they hold, the arm stays up)"
    )
    max_temperature_c: float = Field(70.0, description="doctor warns at this temperature (°C)")
    min_voltage_v: float = Field(6.5, description="doctor warns below this supply voltage (V)")
    max_voltage_v: float = Field(14.0, description="doctor warns above this supply voltage (V)")


@dataclass(frozen=True)
class Diagnostics:
    """One servo's health readings."""

    temperature_c: float
    voltage_v: float
    hardware_error: str | None


class ServoBackend(Protocol):
    """What a protocol must provide; every method blocks and raises BusError on failure."""

    port: str
    watchdog_s: float

    def open(self) -> None: ...

    def close(self) -> None: ...

    def ping(self, servo_id: int) -> None: ...

    def prepare(self, ids: list[int]) -> None: ...

    def read_positions(self, ids: list[int]) -> tuple[list[int], list[float] | None]: ...

    def write_goals(self, goals: dict[int, int]) -> None: ...

    def set_torque(self, ids: list[int], on: bool) -> None: ...

    def read_torque(self, ids: list[int]) -> list[bool]: ...

    def take_alerts(self) -> dict[int, str]: ...

    def diagnostics(self, servo_id: int) -> Diagnostics: ...

    def recover_watchdog(self, ids: list[int]) -> list[int]: ...


class ServoArm(ArmDriver):
    """Position-mode servos driven by joint velocities: goals are integrated from the commands.

    Each ``command_velocity`` moves the goal by ``qdot·dt`` (dt from the clock, capped at two
    control periods so a stalled loop never makes the arm jump), bounded to ``|qdot|·T·
    max_lead_periods`` (T the control period; plus one encoder tick) ahead of the measured
    position and to the joint limits. What the servos were last told is therefore safe to keep
    doing forever: if the host stalls, the arm moves at most one period's travel at the speed it
    was allowed, and a blocked arm never winds up a large goal. A servo slower than one period
    to follow its goal moves slower than commanded, never faster. Any bus failure halts the
    arm, shows in ``health()``, raises HardwareFaultError, and the next calls reconnect every
    ``reconnect_interval_s``.
    """

    Options: ClassVar[type[BaseModel]] = ServoArmOptions
    ticks_per_rev: ClassVar[float] = 4096.0

    def __init__(self, options: BaseModel, context: DriverContext) -> None:
        super().__init__(options, context)
        assert isinstance(options, ServoArmOptions)
        self.opts = options
        robot = context.config.robot
        try:
            self.joint_map = JointMap.from_options(
                options.joints, robot.joints, self._ticks_per_rev()
            )
        except ValueError as exc:
            raise ConfigError([f"drivers.arm.joints: {exc}"]) from exc
        self.ids = self.joint_map.ids
        self._period_s = 1.0 / context.config.control.rate_hz
        self.capabilities = ArmCapabilities(
            n_joints=len(self.ids), coast_s=options.max_lead_periods * self._period_s
        )
        self.backend: ServoBackend = self.make_backend()
        self._max_speed = np.array([j.max_speed for j in robot.joints])
        self._lock = threading.RLock()
        self._connected = False
        self._torque_on = False
        self._present_ticks: list[int] | None = None
        self._goal_rad: np.ndarray | None = None
        self._last_command_s: float | None = None
        self._last_io_s: float | None = None
        self._next_reconnect_s = 0.0
        self._health = Health(False, "not started")
        self.faults = 0

    def _ticks_per_rev(self) -> float:
        return self.ticks_per_rev

    def make_backend(self) -> ServoBackend:
        raise NotImplementedError

    def check_tick_ranges(self) -> None:
        """Raise when a joint's limits map outside what the servo accepts."""

    @classmethod
    def availability(cls) -> str | None:
        import importlib.util
        from pathlib import Path

        if importlib.util.find_spec("serial") is None:
            return "pyserial is not installed (pip install pyserial)"
        dev = Path("/dev")
        patterns = ("ttyUSB*", "ttyACM*", "serial0", "ttyAMA*")
        if not any(any(dev.glob(p)) for p in patterns):
            return "no serial adapter found (/dev/ttyUSB*, /dev/ttyACM*, /dev/serial0)"
        return None

    # -- lifecycle ----------------------------------------------------------------------------

    async def start(self) -> None:
        self.check_tick_ranges()
        try:
            await self.context.clock.run_blocking(self._connect_blocking)
        except BusError as exc:
            self._health = Health(False, str(exc))
            raise

    async def stop(self) -> None:
        self.emergency_stop()

        def shutdown() -> None:
            with self._lock:
                if self._connected and self.opts.torque_off_on_stop:
                    with contextlib.suppress(BusError):  # nothing more to do on the way out
                        self.backend.set_torque(self.ids, False)
                self.backend.close()
                self._connected = False

        await self.context.clock.run_blocking(shutdown)
        self._health = Health(False, "stopped")

    def health(self) -> Health:
        return self._health

    def _connect_blocking(self) -> None:
        with self._lock:
            self.backend.close()
            self.backend.open()
            try:
                missing = []
                for servo_id in self.ids:
                    try:
                        self.backend.ping(servo_id)
                    except BusError:
                        missing.append(servo_id)
                if missing:
                    raise BusError(
                        f"servo {', '.join(map(str, missing))} does not answer on "
                        f"{self.backend.port} (check power, id and baud rate)"
                    )
                self.backend.take_alerts()
                self._raise_on_hardware_errors()
                self.backend.prepare(self.ids)
                ticks, _ = self.backend.read_positions(self.ids)
                torque = self.backend.read_torque(self.ids)
                if any(torque):
                    self.backend.write_goals(dict(zip(self.ids, ticks, strict=True)))
                self._present_ticks = ticks
                self._torque_on = all(torque)
                self._goal_rad = None
                self._last_command_s = None
            except BusError:
                self.backend.close()
                raise
            self._connected = True
            self._last_io_s = self.context.clock.now()
            self._health = Health(True, f"{len(self.ids)} servos on {self.backend.port}")

    def _raise_on_hardware_errors(self) -> None:
        alerts = {}
        for servo_id in self.ids:
            text = self.backend.diagnostics(servo_id).hardware_error
            if text:
                alerts[servo_id] = text
        if alerts:
            servo_id, text = next(iter(alerts.items()))
            raise ServoHardwareError(servo_id, 0, f"{text}; power-cycle or reboot the servo")

    async def _ensure_connected(self) -> None:
        if self._connected:
            return
        now = self.context.clock.now()
        if now < self._next_reconnect_s:
            raise HardwareFaultError(self._health.message)
        try:
            await self.context.clock.run_blocking(self._connect_blocking)
        except BusError as exc:
            self._next_reconnect_s = self.context.clock.now() + self.opts.reconnect_interval_s
            self._health = Health(
                False, f"{exc}; retrying every {self.opts.reconnect_interval_s:g} s"
            )
            raise HardwareFaultError(self._health.message) from exc
        log.warning("servo bus on %s reconnected", self.backend.port)

    def _fault(self, exc: BusError) -> HardwareFaultError:
        self.faults += 1
        self.emergency_stop()
        with self._lock:
            self.backend.close()
            self._connected = False
        self._next_reconnect_s = self.context.clock.now() + self.opts.reconnect_interval_s
        self._health = Health(False, f"{exc}; arm halted, reconnecting")
        log.error("servo bus fault: %s", exc)
        return HardwareFaultError(self._health.message)

    # -- bus work (blocking, under the lock) --------------------------------------------------

    def _check(self) -> None:
        alerts = self.backend.take_alerts()
        if alerts:
            servo_id, text = next(iter(alerts.items()))
            raise ServoHardwareError(servo_id, 0, text)
        now = self.context.clock.now()
        wd = self.backend.watchdog_s
        if wd > 0 and self._last_io_s is not None and now - self._last_io_s > 0.5 * wd:
            tripped = self.backend.recover_watchdog(self.ids)
            if tripped:
                self._goal_rad = None
                log.warning("bus watchdog had stopped servo %s; re-armed", tripped)
        self._last_io_s = now

    def _read_blocking(self) -> tuple[list[int], list[float] | None]:
        with self._lock:
            self._check()
            ticks, velocity = self.backend.read_positions(self.ids)
            self._check()
            self._present_ticks = ticks
            return ticks, velocity

    def _write_blocking(self, goal_ticks: list[int]) -> None:
        with self._lock:
            self._check()
            self.backend.write_goals(dict(zip(self.ids, goal_ticks, strict=True)))

    async def _bus(self, fn: Callable[..., T], *args: object) -> T:
        await self._ensure_connected()
        try:
            return await self.context.clock.run_blocking(fn, *args)
        except BusError as exc:
            raise self._fault(exc) from exc

    # -- the ArmDriver API --------------------------------------------------------------------

    async def read_state(self) -> JointState:
        ticks, velocity = await self._bus(self._read_blocking)
        q = self.joint_map.to_rad(ticks)
        qdot = None
        if velocity is not None:
            rad_per_tick = 2 * np.pi / self.joint_map.ticks_per_rev
            direction = np.array([s.direction for s in self.joint_map.specs], dtype=float)
            qdot = np.asarray(velocity) * rad_per_tick * direction
        return JointState(q, self.context.clock.now(), self._torque_on, qdot)

    def _present_rad(self) -> np.ndarray:
        assert self._present_ticks is not None
        return self.joint_map.to_rad(self._present_ticks)

    def _bounded(self, goal: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        present = self._present_rad()
        tick_rad = 2 * np.pi / self.joint_map.ticks_per_rev
        lead = np.abs(qdot) * self._period_s * self.opts.max_lead_periods + tick_rad
        return self.joint_map.clamp(np.clip(goal, present - lead, present + lead))

    async def command_velocity(self, qdot_rps: np.ndarray) -> None:
        qdot = np.asarray(qdot_rps, dtype=float)
        if qdot.shape != (len(self.ids),) or not np.all(np.isfinite(qdot)):
            raise ValueError(f"expected {len(self.ids)} finite joint velocities, got {qdot_rps!r}")
        await self._ensure_connected()
        now = self.context.clock.now()
        if not self._torque_on or self._present_ticks is None:
            self._goal_rad, self._last_command_s = None, None
            return
        dt = self._period_s if self._last_command_s is None else now - self._last_command_s
        dt = min(max(dt, 0.0), 2.0 * self._period_s)
        base = self._present_rad() if self._goal_rad is None else self._goal_rad
        qdot = np.clip(qdot, -self._max_speed, self._max_speed)
        goal = self._bounded(base + qdot * dt, qdot)
        self._goal_rad, self._last_command_s = goal, now
        await self._bus(self._write_blocking, self.joint_map.to_ticks(goal))

    async def set_torque(self, on: bool) -> None:
        def apply() -> None:
            with self._lock:
                self._check()
                if on:
                    ticks, _ = self.backend.read_positions(self.ids)
                    self._present_ticks = ticks
                    self.backend.write_goals(dict(zip(self.ids, ticks, strict=True)))
                self.backend.set_torque(self.ids, on)
                self._torque_on = on
                self._goal_rad, self._last_command_s = None, None

        await self._bus(apply)

    def emergency_stop(self) -> None:
        """Hold where the arm was last measured; never raises, waits at most ~50 ms for the bus."""
        self._goal_rad, self._last_command_s = None, None
        present = self._present_ticks
        if not self._connected or present is None or not self._lock.acquire(timeout=0.05):
            return
        try:
            self.backend.write_goals(dict(zip(self.ids, present, strict=True)))
        except Exception:
            log.warning("emergency stop could not reach the servos; their watchdog will stop them")
        finally:
            self._lock.release()

    # -- extras for calibration and the doctor ------------------------------------------------

    async def read_raw_ticks(self) -> list[int]:
        """Raw servo positions in joint order (for joint calibration)."""
        ticks, _ = await self._bus(self._read_blocking)
        return list(ticks)

    async def servo_reports(self) -> list[ServoReport]:
        """Ping, position, temperature, voltage and hardware error of every servo."""

        def collect() -> list[ServoReport]:
            reports = []
            with self._lock:
                for index, servo_id in enumerate(self.ids):
                    name = f"joint {index} (servo id {servo_id})"
                    try:
                        self.backend.ping(servo_id)
                        ticks, _ = self.backend.read_positions([servo_id])
                        diag = self.backend.diagnostics(servo_id)
                    except BusError as exc:
                        reports.append(ServoReport(name, False, problems=[str(exc)]))
                        continue
                    q = float(self.joint_map.to_rad(self._one(index, ticks[0]))[index])
                    problems = []
                    if diag.hardware_error:
                        problems.append(f"hardware error: {diag.hardware_error}")
                    if diag.temperature_c >= self.opts.max_temperature_c:
                        problems.append(f"hot: {diag.temperature_c:.0f} °C")
                    if not self.opts.min_voltage_v <= diag.voltage_v <= self.opts.max_voltage_v:
                        problems.append(
                            f"supply {diag.voltage_v:.1f} V outside "
                            f"{self.opts.min_voltage_v:g}..{self.opts.max_voltage_v:g} V"
                        )
                    lo, hi = self.joint_map.min_rad[index], self.joint_map.max_rad[index]
                    if not lo <= q <= hi:
                        problems.append(f"position {q:.3f} rad outside limits {lo:g}..{hi:g}")
                    reports.append(
                        ServoReport(
                            name,
                            True,
                            position_rad=q,
                            temperature_c=diag.temperature_c,
                            voltage_v=diag.voltage_v,
                            problems=problems,
                        )
                    )
            return reports

        await self._ensure_connected()
        result: list[ServoReport] = await self.context.clock.run_blocking(collect)
        return result

    def _one(self, index: int, ticks: int) -> list[float]:
        row = [float(s.offset_ticks) for s in self.joint_map.specs]
        row[index] = float(ticks)
        return row
