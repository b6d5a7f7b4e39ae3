"""Device checks behind ``wheelarm doctor``: start each configured driver, probe it, tabulate."""

from __future__ import annotations

import logging
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any, Literal, TypeVar

from wheelarm.clock import Clock, wait_for
from wheelarm.command_clock import command_clock
from wheelarm.config import Config
from wheelarm.drivers import (
    GROUPS,
    ArmDriver,
    CameraDriver,
    ContactDriver,
    DriverContext,
    Kind,
    RangeDriver,
    ServoReport,
    SupportsServoReports,
    create_driver,
    load_driver_class,
)

log = logging.getLogger(__name__)
T = TypeVar("T")
Status = Literal["pass", "warn", "fail"]


@dataclass(frozen=True)
class CheckResult:
    """One row of the doctor's table."""

    device: str
    driver: str
    status: Status
    detail: str

    @property
    def ok(self) -> bool:
        return self.status != "fail"


class _Probe:
    """Runs one driver's checks with a time bound on every step."""

    def __init__(self, clock: Clock, timeout_s: float) -> None:
        self.clock = clock
        self.timeout_s = timeout_s

    async def within(self, aw: Awaitable[T], what: str) -> T:
        try:
            return await wait_for(self.clock, aw, self.timeout_s)
        except TimeoutError:
            raise TimeoutError(f"{what}: no answer within {self.timeout_s:g} s") from None

    async def camera(self, cam: CameraDriver, config: Config) -> list[tuple[Status, str]]:
        first = await self.within(cam.next_frame(), "camera frame")
        frames = [first]
        for _ in range(4):
            frames.append(await self.within(cam.next_frame(frames[-1].seq), "camera frame"))
        h, w = first.image.shape[:2]
        span = frames[-1].stamp_s - frames[0].stamp_s
        rate = (len(frames) - 1) / span if span > 0 else float("nan")
        detail = f"{w}×{h}, {rate:.1f} frames/s"
        model = config.camera_model
        if (w, h) != (model.width, model.height):
            return [("warn", f"{detail}; camera_model is {model.width}×{model.height}")]
        return [("pass", detail)]

    async def range(self, sonar: RangeDriver) -> list[tuple[Status, str]]:
        readings = [await self.within(sonar.read(), "sonar reading") for _ in range(5)]
        good = [r.distance_m for r in readings if r.status == "ok" and r.distance_m is not None]
        statuses = ", ".join(sorted({r.status for r in readings}))
        if good:
            return [("pass", f"{sorted(good)[len(good) // 2]:.3f} m ({len(good)}/5 ok)")]
        if all(r.status == "out_of_range" for r in readings):
            return [("warn", "answers but out of range: point it at a wall 0.1–2 m away")]
        return [("fail", f"no distance ({statuses}): check trigger/echo wiring and divider")]

    async def contact(self, fsr: ContactDriver) -> list[tuple[Status, str]]:
        readings = [await self.within(fsr.read(), "FSR reading") for _ in range(3)]
        last = readings[-1]
        newtons = "" if last.force_n is None else f" ({last.force_n:.2f} N)"
        detail = f"force {last.force:.3f}{newtons}, contact {'yes' if last.contact else 'no'}"
        if any(r.contact for r in readings):
            return [("warn", f"{detail}: contact at rest (pressed, stuck or threshold too low)")]
        return [("pass", detail)]

    async def arm(self, arm: ArmDriver) -> list[tuple[Status, str]]:
        state = await self.within(arm.read_state(), "joint state")
        joints = ", ".join(f"{q:+.3f}" for q in state.positions_rad)
        rows: list[tuple[Status, str]] = [
            ("pass", f"joints [{joints}] rad, torque {'on' if state.torque_on else 'off'}")
        ]
        if isinstance(arm, SupportsServoReports):
            for rep in await self.within(arm.servo_reports(), "servo reports"):
                rows.append(_servo_row(rep))
        return rows


def _servo_row(rep: ServoReport) -> tuple[Status, str]:
    if not rep.reachable:
        return ("fail", f"{rep.name}: {'; '.join(rep.problems) or 'no answer'}")
    parts = [rep.name]
    if rep.position_rad is not None:
        parts.append(f"{rep.position_rad:+.3f} rad")
    if rep.temperature_c is not None:
        parts.append(f"{rep.temperature_c:.0f} °C")
    if rep.voltage_v is not None:
        parts.append(f"{rep.voltage_v:.1f} V")
    detail = ", ".join(parts)
    if any(p.startswith("hardware error") for p in rep.problems):
        return ("fail", f"{detail}; {'; '.join(rep.problems)}")
    if rep.problems:
        return ("warn", f"{detail}; {'; '.join(rep.problems)}")
    return ("pass", detail)


async def _check_one(
    kind: Kind, config: Config, context: DriverContext, probe: _Probe
) -> list[CheckResult]:
    name = getattr(config.drivers, kind).driver
    reason: str | None = None
    try:
        reason = load_driver_class(kind, name).availability()
        driver = create_driver(kind, config, context)
        await probe.within(driver.start(), "start")
    except Exception as exc:
        hint = f" ({reason})" if reason and reason not in str(exc) else ""
        return [CheckResult(kind, name, "fail", f"cannot start: {exc}{hint}")]
    try:
        checks: dict[Kind, Callable[[], Awaitable[list[tuple[Status, str]]]]] = {
            "camera": lambda: probe.camera(driver, config),  # type: ignore[arg-type]
            "range": lambda: probe.range(driver),  # type: ignore[arg-type]
            "contact": lambda: probe.contact(driver),  # type: ignore[arg-type]
            "arm": lambda: probe.arm(driver),  # type: ignore[arg-type]
        }
        rows = await checks[kind]()
        health = driver.health()
        if not health.ok:
            rows.append(("fail", f"driver health: {health.message}"))
        return [CheckResult(kind, name, status, detail) for status, detail in rows]
    except Exception as exc:
        return [CheckResult(kind, name, "fail", str(exc) or type(exc).__name__)]
    finally:
        try:
            await probe.within(driver.stop(), "stop")
        except Exception as exc:
            log.warning("stopping the %s driver failed: %s", kind, exc)


async def run_doctor(
    config: Config,
    *,
    clock: Clock | None = None,
    timeout_s: float = 5.0,
    kinds: tuple[Kind, ...] = tuple(GROUPS),
    shared: dict[str, Any] | None = None,
) -> list[CheckResult]:
    """Start each configured device in turn, probe it and report one row per finding.

    ``shared`` becomes the drivers' DriverContext.shared (benches and tests hand mock pin
    factories or a simulated world in through it). Without ``clock``: real time, or with
    ``sim.clock: lockstep`` a lockstep clock driven here (see ``command_clock``).
    """
    async with command_clock(config, clock) as run_clock:
        context = DriverContext(run_clock, config, {} if shared is None else shared)
        probe = _Probe(run_clock, timeout_s)
        results: list[CheckResult] = []
        for kind in kinds:
            results.extend(await _check_one(kind, config, context, probe))
    return results


def all_passed(results: list[CheckResult]) -> bool:
    """True when nothing failed (warnings allowed): the doctor's exit status."""
    return all(r.ok for r in results)


def format_table(results: list[CheckResult]) -> str:
    """The pass/fail table ``wheelarm doctor`` prints, with a summary line."""
    header = ("device", "driver", "result", "detail")
    rows = [(r.device, r.driver, r.status.upper(), r.detail) for r in results]
    widths = [max(len(row[i]) for row in [header, *rows]) for i in range(3)]

    def line(row: tuple[str, str, str, str]) -> str:
        return "  ".join(cell.ljust(widths[i]) for i, cell in enumerate(row[:3])) + "  " + row[3]

    failed = sum(r.status == "fail" for r in results)
    warned = sum(r.status == "warn" for r in results)
    summary = (
        f"{failed} failed, {warned} warning{'' if warned == 1 else 's'}"
        if failed or warned
        else "all devices pass"
    )
    rule = "-" * min(100, sum(widths) + 6 + max(len(header[3]), *(len(r[3]) for r in rows), 0))
    return "\n".join([line(header), rule, *(line(r) for r in rows), rule, summary])
