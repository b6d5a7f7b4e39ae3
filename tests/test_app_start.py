"""A start-up that fails part way stops every driver it had started, in reverse order."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from wheelarm import app as app_module
from wheelarm.app import App
from wheelarm.clock import LockstepClock
from wheelarm.config import load_config
from wheelarm.errors import HardwareFaultError

ROOT = Path(__file__).resolve().parents[1]


class Recorded:
    """A real driver whose start and stop are written down."""

    def __init__(self, driver: Any, kind: str, events: list[str]) -> None:
        self.driver, self.kind, self.events = driver, kind, events

    async def __aenter__(self) -> Any:
        self.events.append(f"start {self.kind}")
        return await self.driver.__aenter__()

    async def __aexit__(self, *exc: object) -> None:
        self.events.append(f"stop {self.kind}")
        await self.driver.__aexit__(*exc)


class DeadBus:
    async def __aenter__(self) -> None:
        raise HardwareFaultError("servo bus: no answer from servo 11")

    async def __aexit__(self, *exc: object) -> None:
        raise AssertionError("a driver that did not start is not stopped")


async def test_a_failing_arm_stops_the_camera_sonar_and_finger_sensor(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    events: list[str] = []
    real = app_module.create_driver

    def create(kind: str, config: Any, context: Any) -> Any:
        if kind == "arm":
            events.append("start arm")
            return DeadBus()
        return Recorded(real(kind, config, context), kind, events)  # type: ignore[arg-type]

    monkeypatch.setattr(app_module, "create_driver", create)
    config = load_config(ROOT / "config.yaml", ["sim.clock=lockstep"])
    app = App(config, clock=LockstepClock(), token="t")
    with pytest.raises(HardwareFaultError, match="servo 11"):
        await app.start()
    assert events == [
        "start camera",
        "start range",
        "start contact",
        "start arm",
        "stop contact",
        "stop range",
        "stop camera",
    ]
