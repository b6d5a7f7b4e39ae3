"""Driver protocols for the four kinds of hardware, and their loading from entry points."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from importlib import metadata
from types import TracebackType
from typing import TYPE_CHECKING, Any, ClassVar, Literal, Protocol, runtime_checkable

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError

from wheelarm.errors import DriverNotFoundError, DriverUnavailableError

if TYPE_CHECKING:
    from wheelarm.clock import Clock
    from wheelarm.config import Config, DriversConfig

Kind = Literal["camera", "range", "contact", "arm"]

GROUPS: dict[Kind, str] = {
    "camera": "wheelarm.cameras",
    "range": "wheelarm.range_sensors",
    "contact": "wheelarm.contact_sensors",
    "arm": "wheelarm.arms",
}


class NoOptions(BaseModel):
    """Options model of a driver that takes none."""

    model_config = ConfigDict(extra="forbid")


@dataclass(frozen=True)
class Health:
    """A driver's own view of whether it works; ``message`` is in plain words."""

    ok: bool
    message: str = ""


@dataclass(frozen=True)
class Frame:
    """One camera image (BGR, uint8) with its sequence number and capture time."""

    seq: int
    stamp_s: float
    image: np.ndarray


RangeStatus = Literal["ok", "no_echo", "out_of_range", "stale"]


@dataclass(frozen=True)
class RangeReading:
    """One sonar measurement; ``distance_m`` is None unless ``status`` is ``ok``."""

    distance_m: float | None
    status: RangeStatus
    stamp_s: float


@dataclass(frozen=True)
class ContactReading:
    """Finger tip force: normalised 0..1, newtons when calibrated, contact with hysteresis."""

    force: float
    force_n: float | None
    contact: bool
    stamp_s: float


@dataclass(frozen=True)
class JointState:
    """Measured joint positions (and velocities when the servos report them)."""

    positions_rad: np.ndarray
    stamp_s: float
    torque_on: bool
    velocities_rps: np.ndarray | None = None


@dataclass(frozen=True)
class ArmCapabilities:
    """What an arm driver can do.

    ``coast_s``: how long the servos go on doing the last command if the host stops sending
    (a velocity device's watchdog; a position device's goal lead in seconds of travel at the
    commanded speed). The press subtracts ``speed · coast_s`` from its travel so that a stall
    at any moment still stays within ``task.press_travel_m``.
    """

    n_joints: int
    has_feedback: bool = True
    velocity_mode: bool = True
    coast_s: float = 0.0


@dataclass
class DriverContext:
    """What every driver gets besides its options: the clock, the config, shared state."""

    clock: Clock
    config: Config
    shared: dict[str, Any] = field(default_factory=dict)


class Driver:
    """Base of every driver: an async context manager with its own options model."""

    Options: ClassVar[type[BaseModel]] = NoOptions

    def __init__(self, options: BaseModel, context: DriverContext) -> None:
        self.options = options
        self.context = context

    @classmethod
    def availability(cls) -> str | None:
        """None when the driver can run here, else a one-line reason (missing library…)."""
        return None

    async def start(self) -> None:
        """Open the device."""

    async def stop(self) -> None:
        """Release the device; must leave actuators safe."""

    def health(self) -> Health:
        return Health(ok=True)

    async def __aenter__(self) -> Driver:
        await self.start()
        return self

    async def __aexit__(
        self,
        _exc_type: type[BaseException] | None,
        _exc: BaseException | None,
        _tb: TracebackType | None,
    ) -> None:
        await self.stop()


class CameraDriver(Driver, ABC):
    """Delivers the newest frame; ``next_frame`` waits for one newer than ``after_seq``."""

    @abstractmethod
    async def next_frame(self, after_seq: int = -1) -> Frame:
        raise NotImplementedError


class RangeDriver(Driver, ABC):
    """Ultrasonic range sensor; ``read`` waits for the next measurement."""

    @abstractmethod
    async def read(self) -> RangeReading:
        raise NotImplementedError


class ContactDriver(Driver, ABC):
    """Finger tip force sensor; ``read`` returns the current value without waiting long."""

    @abstractmethod
    async def read(self) -> ContactReading:
        raise NotImplementedError


class ArmDriver(Driver, ABC):
    """Servo arm with position feedback."""

    capabilities: ArmCapabilities = ArmCapabilities(n_joints=5)

    @abstractmethod
    async def read_state(self) -> JointState:
        raise NotImplementedError

    @abstractmethod
    async def command_velocity(self, qdot_rps: np.ndarray) -> None:
        """Joint velocities to hold until the next command (the writer sends them each cycle)."""
        raise NotImplementedError

    @abstractmethod
    async def set_torque(self, on: bool) -> None:
        raise NotImplementedError

    @abstractmethod
    def emergency_stop(self) -> None:
        """Hold position now; synchronous and safe to call from anywhere, any thread."""
        raise NotImplementedError


@dataclass
class ServoReport:
    """What an arm driver with servos on a bus reports about one of them."""

    name: str
    reachable: bool
    position_rad: float | None = None
    temperature_c: float | None = None
    voltage_v: float | None = None
    problems: list[str] = field(default_factory=list)


@runtime_checkable
class SupportsServoReports(Protocol):
    """Arm drivers that can ping and probe each servo (the serial bus drivers)."""

    async def servo_reports(self) -> list[ServoReport]: ...


BASES: dict[Kind, type[Driver]] = {
    "camera": CameraDriver,
    "range": RangeDriver,
    "contact": ContactDriver,
    "arm": ArmDriver,
}


def entry_points(kind: Kind) -> dict[str, metadata.EntryPoint]:
    """Installed drivers of one kind, by name, without importing them."""
    return {ep.name: ep for ep in metadata.entry_points(group=GROUPS[kind])}


def load_driver_class(kind: Kind, name: str) -> type[Driver]:
    """Import exactly the named driver; raise with the installed names when it is missing."""
    eps = entry_points(kind)
    if name not in eps:
        installed = ", ".join(sorted(eps)) or "none"
        raise DriverNotFoundError(
            f"no {kind} driver named {name!r} is installed (installed: {installed})"
        )
    try:
        cls = eps[name].load()
    except ImportError as exc:
        raise DriverUnavailableError(f"{kind} driver {name!r} cannot be imported: {exc}") from exc
    if not (isinstance(cls, type) and issubclass(cls, BASES[kind])):
        raise DriverUnavailableError(
            f"{kind} driver {name!r} ({eps[name].value}) is not a {BASES[kind].__name__}"
        )
    return cls


@dataclass(frozen=True)
class DriverInfo:
    """One row of ``wheelarm drivers``."""

    kind: Kind
    name: str
    target: str
    reason: str | None  # None: can load here


def list_drivers() -> list[DriverInfo]:
    """Every installed driver of every kind, with why it cannot load here if it cannot."""
    rows = []
    for kind in GROUPS:
        for name, ep in sorted(entry_points(kind).items()):
            try:
                reason = load_driver_class(kind, name).availability()
            except Exception as exc:
                reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            rows.append(DriverInfo(kind, name, ep.value, reason))
    return rows


def validate_driver_options(
    drivers: DriversConfig,
    source: str,
    lines: dict[tuple[str | int, ...], int],
    overridden: dict[str, str],
) -> list[str]:
    """Check each chosen driver exists and accepts its options; one message per problem."""
    from wheelarm.config import error_source, format_validation_errors

    problems = []
    for kind in GROUPS:
        section = getattr(drivers, kind)
        prefix: tuple[str | int, ...] = ("drivers", kind)
        try:
            cls = load_driver_class(kind, section.driver)
        except (DriverNotFoundError, DriverUnavailableError) as exc:
            where = error_source((*prefix, "driver"), source, lines, overridden)
            problems.append(f"{where}: drivers.{kind}.driver: {exc} (got {section.driver!r})")
            continue
        try:
            cls.Options.model_validate(section.options())
        except ValidationError as exc:
            problems.extend(
                format_validation_errors(exc, source, lines, overridden, prefix, cls.Options)
            )
    return problems


def create_driver(kind: Kind, config: Config, context: DriverContext) -> Driver:
    """Build the configured driver of ``kind`` (not started)."""
    section = getattr(config.drivers, kind)
    cls = load_driver_class(kind, section.driver)
    return cls(cls.Options.model_validate(section.options()), context)


__all__ = [
    "ArmCapabilities",
    "ArmDriver",
    "CameraDriver",
    "ContactDriver",
    "ContactReading",
    "Driver",
    "DriverContext",
    "Frame",
    "Health",
    "JointState",
    "RangeDriver",
    "RangeReading",
    "create_driver",
    "list_drivers",
    "load_driver_class",
]
