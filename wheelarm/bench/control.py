"""Control benchmark: loop rate and jitter on wall time, kinematics and solve cost per cycle."""

from __future__ import annotations

import asyncio
import math
import time
from typing import Any

import numpy as np

from wheelarm.clock import Clock, RealClock
from wheelarm.config import Config
from wheelarm.control.loop import ControlLoop
from wheelarm.control.pbvs import PbvsController, TargetCam
from wheelarm.control.servo import ResolvedRate
from wheelarm.drivers import ArmCapabilities, ArmDriver, DriverContext, JointState, NoOptions
from wheelarm.geometry import invert
from wheelarm.kinematics import ArmModel
from wheelarm.priority import raise_control_path

HOME_RAD = (0.0, 1.755, -2.41, 0.655, 0.0)


class IdealArm(ArmDriver):
    """An exact integrator of piecewise-constant joint velocities (q += q̇·dt), no errors.

    For benchmarks and tests of the control layer on its own; it records every command.
    """

    def __init__(self, clock: Clock, config: Config, q0: np.ndarray | None = None) -> None:
        super().__init__(NoOptions(), DriverContext(clock=clock, config=config))
        n = len(config.robot.joints)
        self.capabilities = ArmCapabilities(n_joints=n)
        self.clock = clock
        self.q = np.array(HOME_RAD[:n] if q0 is None else q0, dtype=float)
        self.qdot = np.zeros(n)
        self.torque_on = True
        self.commands: list[tuple[float, np.ndarray]] = []
        self.emergency_stops = 0
        self._t = clock.now()

    def _integrate(self) -> None:
        now = self.clock.now()
        self.q = self.q + self.qdot * (now - self._t)
        self._t = now

    async def read_state(self) -> JointState:
        self._integrate()
        return JointState(self.q.copy(), self.clock.now(), self.torque_on, self.qdot.copy())

    async def command_velocity(self, qdot_rps: np.ndarray) -> None:
        self._integrate()
        self.qdot = np.array(qdot_rps, dtype=float) if self.torque_on else np.zeros_like(self.q)
        self.commands.append((self.clock.now(), self.qdot.copy()))

    async def set_torque(self, on: bool) -> None:
        self._integrate()
        self.torque_on = on
        if not on:
            self.qdot = np.zeros_like(self.q)

    def emergency_stop(self) -> None:
        self._integrate()
        self.qdot = np.zeros_like(self.q)
        self.emergency_stops += 1


def _time_us(fn: Any, repeat: int) -> float:
    fn()
    started = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - started) / repeat * 1e6


def _kinematics_costs(config: Config, repeat: int) -> dict[str, float]:
    model = ArmModel.from_config(config.robot)
    limiter = ResolvedRate.from_config(config, model)
    pbvs = PbvsController.from_config(config, model)
    q = np.array(HOME_RAD[: model.n])
    target = np.array([0.05, 0.02, 0.4])
    normal = np.array([0.1, 0.0, -1.0])
    dt = 1.0 / config.control.rate_hz
    step = pbvs.update(target, normal, 0.0, dt)

    def solve() -> None:
        limiter.reset()
        limiter.solve(q, step.twist, dt)

    return {
        "forward_us": _time_us(lambda: model.forward(q, "camera"), repeat),
        "jacobian_us": _time_us(lambda: model.jacobian(q, "camera", "camera"), repeat),
        "pose_and_jacobian_us": _time_us(lambda: model.pose_and_jacobian(q, "camera"), repeat),
        "pbvs_law_us": _time_us(lambda: pbvs.update(target, normal, 1.0, dt), repeat),
        "solve_us": _time_us(solve, repeat),
    }


async def _run_loop(config: Config, duration_s: float) -> dict[str, float]:
    clock = RealClock()
    model = ArmModel.from_config(config.robot)
    arm = IdealArm(clock, config)
    loop = ControlLoop(arm, clock, config, model=model)
    # A fixed target 0.45 m ahead in the world, fed every cycle as if vision saw it perfectly.
    world_target = model.forward(arm.q, "camera") @ np.array([0.02, 0.03, 0.45, 1.0])
    world_normal = model.forward(arm.q, "camera")[:3, :3] @ np.array([0.0, 0.0, -1.0])

    async def feed() -> None:
        version = loop.joints.version
        while True:
            version, state = await loop.joints.next(version)
            cam = invert(model.forward(state.positions_rad, "camera"))
            loop.targets.publish(
                TargetCam((cam @ world_target)[:3], cam[:3, :3] @ world_normal, state.stamp_s)
            )

    compute: list[float] = []

    async def watch() -> None:
        version = loop.status.version
        while True:
            version, status = await loop.status.next(version)
            compute.append(status.compute_s)

    loop.approach()
    tasks = [asyncio.create_task(c) for c in (loop.run(), feed(), watch())]
    try:
        await asyncio.sleep(duration_s)
    finally:
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
    periods = loop.periods_s()
    status = loop.status.latest()
    return {
        "rate_hz": float(1.0 / periods.mean()) if len(periods) else math.nan,
        "period_mean_s": float(periods.mean()) if len(periods) else math.nan,
        "jitter_p99_s": (
            float(np.percentile(np.abs(periods - loop.period_s), 99)) if len(periods) else math.nan
        ),
        "jitter_max_s": float(np.abs(periods - loop.period_s).max()) if len(periods) else math.nan,
        "overruns": float(status.overruns if status else 0),
        "cycles": float(len(compute)),
        "cycle_compute_us_mean": float(np.mean(compute) * 1e6) if compute else math.nan,
        "cycle_compute_us_p99": float(np.percentile(compute, 99) * 1e6) if compute else math.nan,
    }


def run_control_bench(config: Config, duration_s: float = 3.0, repeat: int = 2000) -> dict:
    """Control-loop rate and period jitter p99 on wall time, and per-cycle compute costs.

    The loop runs for ``duration_s`` on a real clock against an ideal integrating arm, with
    PBVS active on a perfectly fed target: what a real run costs minus the driver's I/O. The
    loop's thread gets the priority ``wheelarm run`` gives it (``priority``).
    """
    result: dict[str, Any] = {"nominal_rate_hz": config.control.rate_hz}
    result["priority"] = raise_control_path()
    result.update(_kinematics_costs(config, repeat))
    result.update(asyncio.run(_run_loop(config, duration_s)))
    return result
