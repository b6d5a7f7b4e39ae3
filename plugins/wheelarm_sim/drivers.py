"""The four sim drivers; each is a thin view of the shared SimWorld."""

from __future__ import annotations

import asyncio
import time

import numpy as np

from wheelarm.drivers import (
    ArmCapabilities,
    ArmDriver,
    CameraDriver,
    ContactDriver,
    ContactReading,
    DriverContext,
    Frame,
    Health,
    JointState,
    RangeDriver,
    RangeReading,
    RangeStatus,
)
from wheelarm.errors import HardwareFaultError
from wheelarm_sim.remote_world import RemoteWorld
from wheelarm_sim.sim_config import sim_config
from wheelarm_sim.world import SHARED_KEY, SimWorld

World = SimWorld | RemoteWorld
_BUS_TIMEOUT = "servo bus timeout: no status packet for {what}"


class _SimDriver:
    """Mixin: the shared world, created (or reached in its own process) on ``start``."""

    context: DriverContext
    _world: World | None = None

    @property
    def world(self) -> World:
        if self._world is None:
            raise RuntimeError(f"{type(self).__name__} is not started; call start() first")
        return self._world

    async def _attach(self) -> World:
        shared = self.context.shared
        if SHARED_KEY not in shared:
            # Building the world takes ~0.1 s of CPU: off the loop. Drivers starting together
            # may both build one; the first stored wins (same seed, same world).
            address = sim_config(self.context.config).world
            built: World
            if address is None:
                built = await self.context.clock.run_blocking(
                    SimWorld, self.context.config, self.context.clock
                )
            else:
                built = await self.context.clock.run_blocking(RemoteWorld, address)
            shared.setdefault(SHARED_KEY, built)
        world = shared[SHARED_KEY]
        if not isinstance(world, SimWorld | RemoteWorld):
            raise TypeError(f"context.shared[{SHARED_KEY!r}] is not a simulated world")
        self._world = world
        return world


class SimCamera(_SimDriver, CameraDriver):
    """Eye-in-hand camera rendering the panel through the true pose and the true lens."""

    async def start(self) -> None:
        world = await self._attach()
        self._inflight: dict[int, asyncio.Future[Frame]] = {}
        # Textures take a few hundred ms to draw: do it now, off the loop.
        await self.context.clock.run_blocking(world.warm_renderer)

    async def next_frame(self, after_seq: int = -1) -> Frame:
        """The newest frame newer than ``after_seq``, waiting on the clock for it if needed."""
        clock = self.context.clock
        candidate = after_seq + 1
        while True:
            # One call per step: over the world process's socket each call costs the app CPU.
            candidate, wait_until = self.world.next_frame_choice(candidate, clock.now())
            if wait_until is None:
                return await self._render(candidate)
            await clock.sleep_until(wait_until)

    async def _render(self, k: int) -> Frame:
        cached = self.world.cached_frame(k)
        if cached is not None:
            return cached
        pending = self._inflight.get(k)
        if pending is not None:
            return await asyncio.shield(pending)
        fut: asyncio.Future[Frame] = asyncio.get_running_loop().create_future()
        self._inflight[k] = fut
        try:
            frame = await self.context.clock.run_blocking(self.world.render_frame, k)
            fut.set_result(frame)
            return frame
        except BaseException as exc:
            fut.set_exception(exc)
            fut.exception()  # mark retrieved: the caller gets the error directly
            raise
        finally:
            del self._inflight[k]

    def health(self) -> Health:
        if self._world is None:
            return Health(False, "not started")
        message = self.world.describe_faults("camera_freeze", "camera_drop")
        return Health(not message, message or "simulated camera running")


class SimRangeSensor(_SimDriver, RangeDriver):
    """HC-SR04: one ping every 1/sonar_hz; ``read`` waits for the next ping."""

    async def start(self) -> None:
        world = await self._attach()
        self._last_k = world.sonar_sample_index_at(self.context.clock.now()) - 1

    async def read(self) -> RangeReading:
        world = self.world
        clock = self.context.clock
        k = max(self._last_k + 1, world.sonar_sample_index_at(clock.now()))
        t_k = world.sonar_sample_time(k)
        if t_k > clock.now():
            await clock.sleep_until(t_k)
        self._last_k = k
        distance, status = world.sonar_reading(k)
        status_typed: RangeStatus = (
            "ok" if status == "ok" else ("out_of_range" if status == "out_of_range" else "no_echo")
        )
        return RangeReading(distance, status_typed, t_k)

    def health(self) -> Health:
        if self._world is None:
            return Health(False, "not started")
        message = self.world.describe_faults("sonar_dropout", "sonar_outliers")
        return Health(not message, message or "simulated sonar running")


class SimContactSensor(_SimDriver, ContactDriver):
    """FSR under the finger tip: normalised force, calibrated newtons, contact with hysteresis."""

    async def start(self) -> None:
        await self._attach()

    async def read(self) -> ContactReading:
        reading = self.world.fsr_reading()
        return ContactReading(reading.force, reading.force_n, reading.contact, self.world.now())

    def health(self) -> Health:
        if self._world is None:
            return Health(False, "not started")
        message = self.world.describe_faults("contact_stuck")
        return Health(not message, message or "simulated force sensor running")


class SimArm(_SimDriver, ArmDriver):
    """Velocity-mode servos with feedback; the true arm differs from the nominal model."""

    async def start(self) -> None:
        world = await self._attach()
        self.capabilities = ArmCapabilities(n_joints=world.n_joints, coast_s=world.coast_s)

    async def stop(self) -> None:
        if self._world is not None:
            self._world.emergency_stop()

    def _check_bus(self, what: str) -> None:
        if self.world.fault_active("bus_timeout"):
            raise HardwareFaultError(_BUS_TIMEOUT.format(what=what))

    async def read_state(self) -> JointState:
        # One call per read (a world process's every call costs the app CPU), as a bus driver
        # makes one sync read per cycle.
        stall_s, bus_down, state = self.world.arm_feedback()
        while stall_s is not None:
            await self._stall_host(stall_s)
            stall_s, bus_down, state = self.world.arm_feedback()
        if bus_down or state is None:
            raise HardwareFaultError(_BUS_TIMEOUT.format(what="present position"))
        q, qdot, torque_on, stamp = state
        return JointState(q, stamp, torque_on, qdot)

    async def command_velocity(self, qdot_rps: np.ndarray) -> None:
        qdot = np.asarray(qdot_rps, dtype=float)
        n = self.world.n_joints
        if qdot.shape != (n,) or not np.all(np.isfinite(qdot)):
            raise ValueError(f"expected {n} finite joint velocities (rad/s), got {qdot_rps!r}")
        if not self.world.command_velocity(qdot):
            raise HardwareFaultError(_BUS_TIMEOUT.format(what="goal velocity"))

    async def set_torque(self, on: bool) -> None:
        self._check_bus("torque enable")
        self.world.set_torque(on)

    async def _stall_host(self, duration_s: float) -> None:
        """The ``host_stall`` fault: the control path stops for ``duration_s``, the world not."""
        clock = self.context.clock
        if clock.lockstep:
            await clock.sleep(duration_s)  # simulated time goes on without this stage
        else:
            _block(duration_s)

    def emergency_stop(self) -> None:
        # Never raises, even with the bus down: the servos hold on their own watchdog.
        if self._world is not None:
            self._world.emergency_stop()

    def health(self) -> Health:
        if self._world is None:
            return Health(False, "not started")
        message = self.world.describe_faults("bus_timeout")
        if message:
            return Health(False, message)
        torque = "on" if self.world.torque_on() else "off"
        return Health(True, f"simulated arm running, torque {torque}")


def _block(duration_s: float) -> None:
    # Deliberately on the event loop's thread: a stalled host runs none of its coroutines.
    time.sleep(duration_s)
