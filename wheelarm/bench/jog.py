"""Joystick response on the wall clock: from a jog message to the finger's first true motion."""

from __future__ import annotations

import asyncio
import sys
import time
from collections.abc import Sequence
from typing import Any

import aiohttp
import numpy as np

from wheelarm.bench.cpu_budget import CpuBudget
from wheelarm.bench.realtime import APP_CORE, TOKEN, ApiClient, first_view, served_app
from wheelarm.bench.task import _percentile, prepare_trial
from wheelarm.config import Config
from wheelarm.extensions import load_simulator
from wheelarm.kinematics import ArmModel

GOAL_MS = 150.0  # the first motion within this long of touching a stick
MOTION_M = 1e-4  # the finger tip has moved when it is this far from where it rested
SPEED = 0.5  # the GUI's middle speed at full stick
SEND_PERIOD_S = 0.05  # the GUI sends a held stick's jog this often
HOLD_S = 0.3  # a jog lasts this long after the first motion, then the stick is let go
REST_S = 1.0  # between jogs: the arm comes to rest
GIVE_UP_S = 2.0  # no motion this long after the touch is a failed trial
POLL_S = 0.001


def run_jog_bench(
    config: Config,
    config_path: str,
    overrides: Sequence[str],
    trials: int,
    cpu_budget: float | None,
) -> dict[str, Any]:
    """``trials`` jogs, alternately left and right, through ``/ws`` as the GUI sends them."""
    if trials < 1:
        raise ValueError("trials must be at least 1")
    seed = config.sim.seed
    budget_text = "no CPU budget" if cpu_budget is None else f"{cpu_budget:g} of one core"
    print(f"jog bench (real time, {budget_text}): {trials} jog(s)", file=sys.stderr)
    prepared = prepare_trial(config, seed, calibrate_finger=False)
    budget = None
    if cpu_budget is not None:
        budget = CpuBudget.create(cpu_budget, APP_CORE, f"wheelarm-jog-{seed}")
    try:
        with served_app(config_path, overrides, seed, prepared, budget) as (api, _, address):
            first_view(api, prepared.targets)
            assert address is not None  # the world runs in a process of its own here
            world = load_simulator().connect(address)
            try:
                model = ArmModel.from_config(prepared.config.robot)
                latencies = asyncio.run(_jogs(api, world, model, trials))
            finally:
                world.close()
    finally:
        if budget is not None:
            budget.remove()
    moved = [ms for ms in latencies if ms is not None]
    return {
        "trials": trials,
        "cpu_budget": cpu_budget,
        "moved": len(moved),
        "first_motion_ms": {
            "p50": _percentile(moved, 50),
            "p95": _percentile(moved, 95),
            "max": round(max(moved), 1) if moved else None,
        },
        "goal_ms": GOAL_MS,
        "within_goal": sum(ms <= GOAL_MS for ms in moved),
        "motion_threshold_mm": MOTION_M * 1000,
        "per_trial_ms": latencies,
    }


async def _jogs(api: ApiClient, world: Any, model: ArmModel, trials: int) -> list[float | None]:
    headers = {"Authorization": f"Bearer {TOKEN}", "Origin": api.base}
    latencies: list[float | None] = []
    async with (
        aiohttp.ClientSession() as session,
        session.ws_connect(f"{api.base}/ws", headers=headers) as ws,
    ):
        for i in range(trials):
            side = 1.0 if i % 2 == 0 else -1.0  # back and forth: the arm stays where it was
            latency = await _one_jog(ws, world, model, [SPEED * side, 0.0, 0.0])
            latencies.append(None if latency is None else round(1000 * latency, 1))
            print(f"[{i + 1}/{trials}] first motion {latencies[-1]} ms", file=sys.stderr)
    return latencies


async def _one_jog(
    ws: aiohttp.ClientWebSocketResponse, world: Any, model: ArmModel, linear: list[float]
) -> float | None:
    rest_m = model.forward(np.asarray(world.true_joints()), "finger")[:3, 3]
    jog = {"type": "jog", "linear": linear, "angular": [0.0, 0.0, 0.0]}
    touched_s = time.monotonic()
    await ws.send_json(jog)
    next_send_s = touched_s + SEND_PERIOD_S
    latency: float | None = None
    while time.monotonic() - touched_s < GIVE_UP_S:
        tip_m = model.forward(np.asarray(world.true_joints()), "finger")[:3, 3]
        if np.linalg.norm(tip_m - rest_m) >= MOTION_M:
            latency = time.monotonic() - touched_s
            break
        if time.monotonic() >= next_send_s:
            await ws.send_json(jog)
            next_send_s += SEND_PERIOD_S
        await asyncio.sleep(POLL_S)
    held_until_s = time.monotonic() + HOLD_S
    while time.monotonic() < held_until_s:
        await ws.send_json(jog)
        await asyncio.sleep(SEND_PERIOD_S)
    await ws.send_json({"type": "jog", "linear": [0.0, 0.0, 0.0], "angular": [0.0, 0.0, 0.0]})
    await asyncio.sleep(REST_S)
    return latency
