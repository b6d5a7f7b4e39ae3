"""Shared helpers for closed-loop tests of the whole app in the lockstep simulator."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from wheelarm_sim.world import SHARED_KEY

from wheelarm.app import App
from wheelarm.clock import LockstepClock
from wheelarm.config import load_config

ROOT = Path(__file__).resolve().parent.parent
STEP_S = 0.02


@dataclass
class Sim:
    """The app on the simulator and the clock the test moves."""

    app: App
    clock: LockstepClock

    @property
    def world(self) -> Any:
        return self.app.context.shared[SHARED_KEY]

    def truth(self) -> dict[str, Any]:
        return self.world.truth()

    def joints(self) -> np.ndarray:
        return np.asarray(self.truth()["joints_rad"])

    async def until(self, condition: Callable[[], bool], timeout_s: float, what: str) -> float:
        """Advance in small steps until ``condition``; fail naming ``what`` after the timeout."""
        deadline = self.clock.now() + timeout_s
        while not condition():
            if self.clock.now() > deadline:
                raise AssertionError(f"{what} did not happen within {timeout_s} s: {self.brief()}")
            await self.clock.advance(STEP_S)
        return self.clock.now()

    def brief(self) -> str:
        status = self.app.status()
        return (
            f"state={status['state']} map={status['map']['quality']} "
            f"tracking={status['target']['tracking']} fault={status['fault']} "
            f"last={status['last_task']}"
        )

    def central_button(self) -> dict[str, Any]:
        visible = [b for b in self.truth()["buttons"] if b["pixel"] is not None]
        assert visible, "no button in view"
        return min(visible, key=lambda b: abs(b["pixel"][0] - 320) + abs(b["pixel"][1] - 240))

    async def touch(self, button: dict[str, Any] | None = None) -> dict[str, Any]:
        button = button or self.central_button()
        frame = self.app.topics.frames.latest()
        assert frame is not None
        x, y = button["pixel"]
        await self.app.select_target(x, y, frame.seq)
        return button

    async def still_after(self, t_s: float, window_s: float = 0.2) -> bool:
        """True when the true joints do not move between ``t_s`` and ``t_s + window_s``."""
        if self.clock.now() < t_s:
            await self.clock.run_until(t_s)
        before = self.joints()
        await self.clock.advance(window_s)
        return float(np.abs(self.joints() - before).max()) < 2e-4

    async def close(self) -> None:
        await self.app.stop()


async def start_sim(*overrides: str, seed: int = 1) -> Sim:
    config = load_config(
        ROOT / "config.yaml", ["sim.clock=lockstep", f"sim.seed={seed}", *overrides]
    )
    clock = LockstepClock()
    app = App(config, clock=clock, token="test")
    await app.start()
    await clock.advance(0.3)
    return Sim(app, clock)
