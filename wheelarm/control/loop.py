"""The fixed-rate control stage and servo writer, and the motion API the app calls.

Two coroutines share one schedule of period 1/``control.rate_hz`` on the app's ``Clock``:

- the **servo writer** wakes on a fixed grid (``sleep_until(t0 + k·T)``: no drift; missed
  ticks are skipped and counted as overruns), reads the joints from the ``ArmDriver``,
  publishes them on ``joints``, waits up to half a period for the control stage's answer and
  writes it with ``command_velocity`` (zeros when the answer is missing or stale);
- the **control stage** wakes on every new joint state, runs the active motion source through
  the resolved-rate limiter (``servo.ResolvedRate``) and hands the joint velocities back; it
  publishes a :class:`ControlStatus` on ``status`` every cycle.

Motion sources (``mode``): ``hold`` (decelerate to rest and stay), ``jog`` (joystick, camera
frame, deadman ``control.jog_timeout_s``), ``pbvs`` (servo the finger to ``standoff_m`` in front
of the newest target on the ``targets`` topic), ``guarded`` (straight finger line at constant
speed, for the press and the retract), ``stopped`` and ``fault``. The API, all plain methods to
call from the event loop (web handlers, the task state machine):

- ``stop()``: halt at once from any state (``ArmDriver.emergency_stop``), mode ``stopped``;
  the next motion command (``hold``/``jog``/``approach``/``guarded_move``) leaves it.
- ``hold()``: come to rest under the acceleration limits and stay.
- ``jog(linear, angular)``: normalised −1..1 camera-frame command; raises ``JogCommandError``.
- ``approach(standoff_m=None)``: PBVS on ``targets``; ``status.converged`` tells arrival.
- ``guarded_move(direction_cam, speed_mps, distance_m, guard)``: the finger along a line
  (default direction: the finger's pressing axis); stops when ``guard()`` turns true or the
  distance is covered (``status.move_done``, ``status.guard_triggered``).
- ``resume()``: leave ``fault`` (or ``stopped``) into ``hold``; commands are refused in fault.

Contact safety holds in every mode, whatever the task is doing. The writer reads the finger
sensor every cycle, right after the joints, so the control stage never decides on an older
reading. While it senses contact no motion goes further into it: the finger tip's velocity
component along the finger axis is removed (motion away stays possible; only the press stroke,
``guarded_move(pushes=True)``, may push). The first cycle of that also halts the servos so they do
not coast on their lag. A force at or above ``task.max_force_n``, or a reading at the sensor's full
scale ("at least that much"), in any mode, backs the finger off ``control.backoff_m`` along its
axis (mode ``backoff``), then holds in ``fault`` with the reason. A finger left touching
something while holding or stopped backs off until the touch clears (at most the same distance).

Every halt of a moving arm (deadman, stale target, singularity, unpowered) also calls
``emergency_stop`` once, so the servos hold where they are instead of coasting on their lag. A
target older than ``control.target_timeout_s``, or a camera frame older than
``control.command_timeout_s`` when the loop sees the frames, halts a PBVS approach (it resumes
with a continuous start when fresh targets return); a hardware error from the driver calls
``emergency_stop`` and enters ``fault``. Targets are re-expressed in the *current* camera frame
with the nominal kinematics between the frame's capture time and now, which removes the vision
latency from the loop.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from wheelarm.clock import Clock, wait_for
from wheelarm.config import Config
from wheelarm.control.jog import Jogger
from wheelarm.control.pbvs import CameraTarget, GuardedMove, PbvsController, PbvsStep
from wheelarm.control.servo import Limit, MotionStatus, ResolvedRate, ServoResult, Twist
from wheelarm.drivers import ArmDriver, ContactDriver, ContactReading, Frame, JointState
from wheelarm.errors import HardwareFaultError, WheelarmError
from wheelarm.give_way import GiveWay
from wheelarm.joint_history import JointHistory, camera_motion
from wheelarm.kinematics import ArmModel
from wheelarm.topics import Topic

log = logging.getLogger(__name__)

Mode = Literal["hold", "jog", "pbvs", "guarded", "backoff", "stopped", "fault"]

_JITTER_WINDOW = 500  # periods kept for the jitter percentile (10 s at 50 Hz)
_RELIEF_CLEARANCE_M = 0.001  # a relieved finger goes on this far once the sensor is free (m)
_TIMING_EVERY = 10  # the rate and jitter figures are recomputed every this many periods
_HISTORY_S = 1.0  # joint history kept to re-express delayed targets (s)
_MAX_AIM_SHIFT_M = 0.005  # a press line is never re-aimed further sideways than this (m)
_DELAY_SAMPLES = 10  # vision delays (capture to the next target) the approach's pace follows


class MotionRefusedError(WheelarmError):
    """A motion command cannot run now (the arm is in fault: call resume() first)."""


@dataclass(frozen=True)
class ControlStatus:
    """What the control stage reports every cycle (``/api/status`` and the GUI)."""

    stamp_s: float
    mode: Mode
    motion: MotionStatus
    condition: float
    scale: float
    limited_by: Limit
    tip_speed_mps: float
    qdot_rps: tuple[float, ...]
    period_s: float  # last measured writer period
    rate_hz: float  # mean measured rate over the window
    jitter_p99_s: float  # 99th percentile of |period − nominal| over the window
    overruns: int  # writer ticks skipped because a cycle came late
    compute_s: float  # wall time of the last control computation
    vision_delay_s: float | None = None  # PBVS: capture to the next target, recent worst
    converged: bool = False
    backoff: str | None = None  # why the finger is backing off (mode ``backoff``)
    distance_m: float | None = None  # PBVS: finger to its standoff point
    axis_error_rad: float | None = None
    travelled_m: float | None = None  # guarded move
    move_done: bool = False
    guard_triggered: bool = False
    touched_at_m: float | None = None  # guarded move: travel at the first touch
    fault: str | None = None
    # When the joints this cycle acted on were read: ``travelled_m`` is the travel then, which
    # on a busy computer can be tens of milliseconds before ``stamp_s``.
    joints_stamp_s: float | None = None

    def as_dict(self) -> dict[str, object]:
        """JSON-ready form (infinite condition numbers become null)."""
        out: dict[str, object] = dict(self.__dict__)
        out["condition"] = self.condition if math.isfinite(self.condition) else None
        out["qdot_rps"] = list(self.qdot_rps)
        return out


@dataclass
class _SourceReport:
    """What the active motion source adds to a cycle's status."""

    converged: bool = False
    distance_m: float | None = None
    axis_error_rad: float | None = None
    travelled_m: float | None = None
    move_done: bool = False
    guard_triggered: bool = False
    touched_at_m: float | None = None


@dataclass(frozen=True)
class _Command:
    qdot_rps: np.ndarray
    stamp_s: float


@dataclass
class _GuardedRequest:
    direction_cam: np.ndarray
    speed_mps: float
    distance_m: float
    guard: Callable[[], bool] | None
    touched: Callable[[], bool] | None
    after_touch_m: float
    follow_target: bool
    pushes: bool = False
    after_touch_speed_mps: float | None = None
    slow_from_m: float | None = None


@dataclass(frozen=True)
class _Backoff:
    """A back-off in progress: why, and whether it ends in fault or once the touch clears."""

    reason: str
    relieve: bool
    then: Mode
    fault: str | None = None  # the fault to return to (``then`` = ``fault``)
    hardware: bool = False


def reading_force_n(reading: ContactReading, max_force_n: float) -> float:
    """Newtons of a contact reading; an uncalibrated one against ``max_force_n`` as full scale."""
    if reading.force_n is not None:
        return float(reading.force_n)
    return float(reading.force) * max_force_n


def too_hard(reading: ContactReading, max_force_n: float) -> str | None:
    """Why a reading is over the force limit, in plain words; None when it is not."""
    if reading.force >= 1.0:
        if reading.force_n is not None and reading.force_n > 0:
            return f"pressed too hard (at least {reading.force_n:.0f} N, the sensor's full scale)"
        return "pressed too hard (the finger sensor reads its full scale)"
    force_n = reading_force_n(reading, max_force_n)
    if force_n >= max_force_n:
        return f"pressed too hard ({force_n:.1f} N; the limit is {max_force_n:.0f} N)"
    return None


class ControlLoop:
    """The PBVS/control stage and the servo writer for one arm."""

    def __init__(
        self,
        arm: ArmDriver,
        clock: Clock,
        config: Config,
        targets: Topic[CameraTarget] | None = None,
        joints: Topic[JointState] | None = None,
        model: ArmModel | None = None,
        frames: Topic[Frame] | None = None,
        contact: ContactDriver | None = None,
        contacts: Topic[ContactReading] | None = None,
        give_way: GiveWay | None = None,
    ) -> None:
        self.arm = arm
        # Told every writer period, so that the vision takes fewer frames while cycles run late.
        self.give_way = give_way
        # The finger sensor, read by the writer every cycle (None: no contact safety, tests).
        self.contact = contact
        self.contacts: Topic[ContactReading] = contacts or Topic("contacts")
        self._reading: ContactReading | None = None
        self._gated = False  # the last cycle removed motion into a contact
        self._overforce_armed = True
        self._relieve_armed = True
        self._free_at_m: float | None = None
        self._backoff: _Backoff | None = None
        self._hardware_fault = False
        # The camera's frames, when the loop may see them: a frozen or dropped camera halts a
        # PBVS approach within the twist timeout, however young the last target still is.
        self.frames = frames
        self._frames_seen = -1
        self._frame_arrived_s = -math.inf
        self.clock = clock
        self.config = config
        self.model = model or ArmModel.from_config(config.robot)
        self.period_s = 1.0 / config.control.rate_hz
        self.targets: Topic[CameraTarget] = targets or Topic("target_cam")
        self.joints: Topic[JointState] = joints or Topic("joints")
        self.status: Topic[ControlStatus] = Topic("control_status")
        self.limiter = ResolvedRate.from_config(config, self.model)
        self.jogger = Jogger(config.control)
        self._mode: Mode = "hold"
        self._fault: str | None = None
        self._pbvs: PbvsController | None = None
        self._pbvs_running = False
        self._guarded_request: _GuardedRequest | None = None
        self._guarded: GuardedMove | None = None
        self._guard: Callable[[], bool] | None = None
        self._touched: Callable[[], bool] | None = None
        self._after_touch_m = 0.0
        self._touched_at_m: float | None = None
        self._search_end_m = math.inf  # where the guarded move was asked to end its search (m)
        self._follow_target = False
        self._pushes = False
        self._after_touch_speed_mps: float | None = None
        self._slow_from_m: float | None = None
        self._move_done = False
        self._guard_triggered = False
        self._commands: Topic[_Command] = Topic("joint_command")
        self._history = JointHistory(keep_s=_HISTORY_S)
        self._periods: deque[float] = deque(maxlen=_JITTER_WINDOW)
        self._period_count = 0
        self._timing_cache: tuple[int, float, float] | None = None
        self._target_version = -1
        self._target_arrived_s: float | None = None
        self._delays: deque[float] = deque(maxlen=_DELAY_SAMPLES)
        self._overruns = 0
        self._last_period_s = math.nan

    # the API -------------------------------------------------------------------------------

    @property
    def mode(self) -> Mode:
        return self._mode

    @property
    def fault(self) -> str | None:
        return self._fault

    def periods_s(self) -> np.ndarray:
        """The measured writer periods of the jitter window, oldest first."""
        return np.fromiter(self._periods, float, len(self._periods))

    @property
    def backoff_reason(self) -> str | None:
        """Why the finger is backing off right now, or None."""
        return None if self._backoff is None else self._backoff.reason

    @property
    def stopped_underneath(self) -> bool:
        """A STOP is in force, with a touch being relieved before the arm stands still."""
        backoff = self._backoff
        return self._mode == "stopped" or (
            backoff is not None and backoff.relieve and backoff.then == "stopped"
        )

    @property
    def finger_axis_cam(self) -> np.ndarray:
        """The finger's pressing axis in camera axes (nominal mounts)."""
        return self.limiter.finger_axis_in_camera.copy()

    def stop(self) -> None:
        """Halt now from any state; motion stays stopped until the next motion command."""
        self._halt_arm()
        if self._mode != "fault":
            self._mode = "stopped"
        self._backoff = None
        self._clear_sources()

    def resume(self) -> None:
        """Leave ``fault`` or ``stopped``: the arm holds still, ready for commands."""
        if self._mode == "backoff":
            return  # the back-off finishes first; it ends in fault or where it started
        self._fault = None
        self._hardware_fault = False
        self._mode = "hold"
        self._clear_sources()

    def hold(self) -> None:
        """Come to rest (under the acceleration limits) and stay there."""
        self._require_no_fault()
        self._clear_sources()
        self._mode = "hold"

    def jog(
        self, linear: Sequence[float] | np.ndarray, angular: Sequence[float] | np.ndarray
    ) -> None:
        """Normalised camera-frame jog; each call moves the arm for ``jog_timeout_s`` at most."""
        self._require_no_fault()
        self.jogger.command(linear, angular, self.clock.now())
        if self._mode != "jog":
            self._clear_sources(keep_jog=True)
            self._mode = "jog"

    def approach(self, standoff_m: float | None = None) -> None:
        """PBVS: bring the finger ``standoff_m`` (default ``task.standoff_m``) before the target."""
        self._require_no_fault()
        self._clear_sources()
        self._pbvs = PbvsController.from_config(self.config, self.model, standoff_m)
        self._delays.clear()
        self._target_arrived_s = None
        self._mode = "pbvs"

    def guarded_move(
        self,
        direction_cam: Sequence[float] | np.ndarray | None = None,
        speed_mps: float | None = None,
        distance_m: float | None = None,
        guard: Callable[[], bool] | None = None,
        touched: Callable[[], bool] | None = None,
        after_touch_m: float = 0.0,
        follow_target: bool = False,
        pushes: bool = False,
        after_touch_speed_mps: float | None = None,
        slow_from_m: float | None = None,
    ) -> None:
        """Move the finger along a straight line at constant speed until done or guarded.

        ``direction_cam`` is taken in the camera frame at the start of the move and then held
        fixed in space (default: the finger's pressing axis); ``speed_mps`` defaults to
        ``task.press_speed_mps``, ``distance_m`` to ``task.contact_search_m`` past the standoff.
        When ``touched()`` first turns true the move ends ``after_touch_m`` past that point
        (at ``after_touch_speed_mps`` from there, or from ``slow_from_m`` of travel on if that
        comes first) instead: the search distance bounds where the surface may be, and a
        surface found late still gets the travel a press needs. With ``follow_target`` the
        line is re-aimed sideways through each fresh target on ``targets`` until the first
        touch, so the arm's own kinematic errors over the stroke do not move the finger off
        the button.
        Only a move with ``pushes`` may go further into a sensed contact (the press stroke);
        the force limit holds for it too.
        """
        self._require_no_fault()
        task = self.config.task
        direction = (
            self.limiter.finger_axis_in_camera
            if direction_cam is None
            else np.asarray(direction_cam, dtype=float)
        )
        request = _GuardedRequest(
            direction_cam=direction.copy(),
            speed_mps=task.press_speed_mps if speed_mps is None else float(speed_mps),
            distance_m=(
                task.standoff_m + task.contact_search_m if distance_m is None else distance_m
            ),
            guard=guard,
            touched=touched,
            after_touch_m=float(after_touch_m),
            follow_target=follow_target,
            pushes=pushes,
            after_touch_speed_mps=after_touch_speed_mps,
            slow_from_m=slow_from_m,
        )
        if direction.shape != (3,) or not np.all(np.isfinite(direction)):
            raise ValueError(f"direction must be 3 finite numbers (got {direction})")
        if np.linalg.norm(direction) < 1e-9:
            raise ValueError("direction must not be the zero vector")
        if not (request.speed_mps > 0 and request.distance_m >= 0 and after_touch_m >= 0):
            raise ValueError("guarded move needs a positive speed and non-negative distances")
        self._clear_sources()
        self._guarded_request = request
        self._mode = "guarded"

    def end_search_at(self, distance_m: float) -> None:
        """End the running guarded move's search ``distance_m`` from its start, or where it was
        asked to end if that is nearer.

        Before the first touch only: a second opinion on where the surface is (the sonar's,
        which firms up along the stroke) may shorten the search, never lengthen it; a touch
        still extends the move by its ``after_touch_m``, so one sensed late at the new end is a
        press. A move that has ended stays ended.
        """
        if self._mode != "guarded" or self._guarded_request is not None or self._guarded is None:
            return
        if self._touched_at_m is not None or not math.isfinite(distance_m):
            return
        self._guarded.distance_m = min(self._search_end_m, max(0.0, distance_m))

    # the stages ----------------------------------------------------------------------------

    async def run(self) -> None:
        """Run the writer and the control stage until cancelled (halts the arm on the way out)."""
        try:
            async with asyncio.TaskGroup() as group:
                group.create_task(self.run_controller(), name="control stage")
                group.create_task(self.run_writer(), name="servo writer")
        finally:
            self._halt_arm()

    async def run_writer(self) -> None:
        """Fixed-rate servo writer: read joints, publish, write the control stage's command."""
        t0 = self.clock.now()
        tick = 0
        last_wake: float | None = None
        zero = np.zeros(self.model.n)
        while True:
            await self.clock.sleep_until(t0 + tick * self.period_s)
            woke = self.clock.now()
            if last_wake is not None:
                self._last_period_s = woke - last_wake
                self._periods.append(self._last_period_s)
                if self.give_way is not None:
                    self.give_way.note_period(self._last_period_s)
                self._period_count += 1
            last_wake = woke
            try:
                state = await self.arm.read_state()
            except (HardwareFaultError, OSError, TimeoutError) as exc:
                self._enter_fault(f"arm read failed: {exc}", hardware=True)
                tick = self._next_tick(t0, tick)
                continue
            if not await self._read_contact():
                tick = self._next_tick(t0, tick)
                continue
            seen = self._commands.version
            self.joints.publish(state)
            qdot = zero
            if self._mode != "fault":
                cmd: _Command | None
                try:
                    _, cmd = await wait_for(
                        self.clock, self._commands.next(seen), 0.5 * self.period_s
                    )
                except TimeoutError:
                    cmd = self._commands.latest()  # the stage is late: reuse only a fresh one
                age_s = math.inf if cmd is None else self.clock.now() - cmd.stamp_s
                if cmd is not None and age_s <= self.config.control.command_timeout_s:
                    qdot = cmd.qdot_rps
                try:
                    await self.arm.command_velocity(qdot)
                except (HardwareFaultError, OSError, TimeoutError) as exc:
                    self._enter_fault(f"arm write failed: {exc}", hardware=True)
            tick = self._next_tick(t0, tick)

    async def _read_contact(self) -> bool:
        """Read the finger sensor for this cycle; False (and fault) when it cannot be read."""
        if self.contact is None:
            return True
        try:
            reading = await self.contact.read()
        except Exception as exc:  # any failure of the sensor is a reason to stop
            self._reading = None
            self._enter_fault(f"finger sensor read failed: {exc}", hardware=True)
            return False
        self._reading = reading
        self.contacts.publish(reading)
        return True

    async def run_controller(self) -> None:
        """Control stage: one limited joint command per new joint state."""
        version = self.joints.version
        while True:
            version, state = await self.joints.next(version)
            started = time.perf_counter()
            report = _SourceReport()
            was_moving = bool(self.limiter.last_qdot.any())
            result = self._cycle(state, report)
            gated = result.limited_by == "contact"
            if result.limited_by == "halt" and was_moving:
                # A halt holds position now: a zero velocity alone lets servos coast on their lag.
                self._halt_arm()
            elif gated and not self._gated and was_moving:
                # Touching while moving into it: stop the servos' lag too, keep the way out.
                self._halt_arm()
                self.limiter.reset(result.qdot_rps)
            self._gated = gated
            self._commands.publish(_Command(result.qdot_rps, self.clock.now()))
            compute_s = time.perf_counter() - started
            self.status.publish(self._make_status(result, report, compute_s, state.stamp_s))

    # one cycle -----------------------------------------------------------------------------

    def _cycle(self, state: JointState, report: _SourceReport) -> ServoResult:
        now = self.clock.now()
        q = np.asarray(state.positions_rad, dtype=float)
        self._history.add(state)
        dt = self.period_s
        powered = state.torque_on
        self._watch_contact(powered)
        mode = self._mode
        if mode in ("stopped", "fault"):
            return self.limiter.halt("unpowered" if not powered else "ok", q)
        block = self._blocked_axis()
        if mode == "jog":
            if not self.jogger.active(now):
                return self.limiter.halt("stale_command", q)
            return self.limiter.solve(
                q, self.jogger.twist(), dt, powered=powered, blocked_axis_cam=block
            )
        if mode == "pbvs":
            return self._pbvs_cycle(q, now, powered, report)
        if mode in ("guarded", "backoff"):
            return self._guarded_cycle(q, powered, report)
        return self.limiter.solve(q, Twist.zero(), dt, powered=powered, blocked_axis_cam=block)

    def _blocked_axis(self) -> np.ndarray | None:
        """The finger axis while the sensor senses contact (no motion further along it)."""
        return self.limiter.finger_axis_in_camera if self._touching() else None

    def _watch_contact(self, powered: bool) -> None:
        """Back off on too much force in any mode; relieve a touch left behind."""
        reading = self._reading
        if reading is None:
            return
        if not reading.contact:
            self._overforce_armed = self._relieve_armed = True
        if not powered or self._mode == "backoff":
            return
        # After a servo fault the arm answered this cycle, so a touch it left can be freed;
        # only the force limit waits for the fault to be cleared.
        reason = None if self._hardware_fault else too_hard(reading, self.config.task.max_force_n)
        left_behind = self._hardware_fault or self._mode in ("hold", "stopped")
        if reason is not None and self._overforce_armed:
            self._overforce_armed = False
            log.warning("%s: backing off", reason)
            self._start_backoff(reason, relieve=False)
        elif reading.contact and self._relieve_armed and left_behind:
            self._relieve_armed = False
            log.info("the finger was left touching something: backing off until it is free")
            self._start_backoff("the finger was left touching something", relieve=True)

    def _start_backoff(self, reason: str, relieve: bool) -> None:
        then: Mode = self._mode if self._mode in ("hold", "stopped", "fault") else "hold"
        fault, hardware = self._fault, self._hardware_fault
        self._halt_arm()
        self._clear_sources()
        axis = self.limiter.finger_axis_in_camera
        self._guarded_request = _GuardedRequest(
            direction_cam=-axis,
            speed_mps=self.config.control.backoff_speed_mps,
            distance_m=self.config.control.backoff_m,
            guard=self._freed if relieve else None,
            touched=None,
            after_touch_m=0.0,
            follow_target=False,
        )
        self._backoff = _Backoff(reason, relieve, then, fault, hardware)
        self._free_at_m = None
        self._mode = "backoff"

    def _freed(self) -> bool:
        """The relief's end: no contact sensed, and ``_RELIEF_CLEARANCE_M`` further, past the
        band where the sensor's hysteresis already says "free" while the finger still rests."""
        if self._guarded is None or self._touching():
            self._free_at_m = None
            return False
        if self._free_at_m is None:
            self._free_at_m = self._guarded.travelled_m
        return self._guarded.travelled_m - self._free_at_m >= _RELIEF_CLEARANCE_M

    def _touching(self) -> bool:
        return self._reading is not None and self._reading.contact

    def _finish_backoff(self) -> None:
        backoff, self._backoff = self._backoff, None
        assert backoff is not None
        self._clear_sources()
        if backoff.relieve:
            self._mode = backoff.then
            self._fault, self._hardware_fault = backoff.fault, backoff.hardware
            return
        self._mode = "hold"  # so that _enter_fault records it
        backoff_cm = 100.0 * self.config.control.backoff_m
        self._enter_fault(f"{backoff.reason}: backed off {backoff_cm:.0f} cm")

    def _pbvs_cycle(
        self,
        q: np.ndarray,
        now: float,
        powered: bool,
        report: _SourceReport,
    ) -> ServoResult:
        assert self._pbvs is not None
        target = self.targets.latest()
        self._note_target(now)
        age = math.inf if target is None else now - target.stamp_s
        timeout_s = self.target_timeout_s()
        if target is None or not age <= timeout_s or not self._camera_live(now) or not powered:
            self._pbvs_running = False
            return self.limiter.halt("unpowered" if not powered else "waiting_for_vision", q)
        position, normal = self._retime(target, q)
        if not self._pbvs_running:
            self._pbvs.start(now, self._finger_twist(q))
            self._pbvs_running = True
        previous = self.status.latest()
        saturated = previous is not None and previous.limited_by != "none"
        try:
            step: PbvsStep = self._pbvs.update(position, normal, now, self.period_s, saturated)
        except ValueError as exc:
            # A malformed measurement (zero or NaN normal, NaN position) is no target at all.
            log.warning("target rejected: %s", exc)
            self._pbvs_running = False
            return self.limiter.halt("stale_command", q)
        report.converged = step.converged
        report.distance_m = step.distance_m
        report.axis_error_rad = step.axis_error_rad
        twist, slowed = self._paced_for_vision(step.twist)
        result = self.limiter.solve(
            q,
            twist,
            self.period_s,
            command_age_s=age,
            timeout_s=timeout_s,
            blocked_axis_cam=self._blocked_axis(),
        )
        if result.limited_by == "halt":
            self._pbvs_running = False
        elif slowed and result.status == "ok":
            result = replace(result, status="slow_vision")
        return result

    def _note_target(self, now: float) -> None:
        """Measure the vision's delay: a target's age on arrival plus the wait for the next."""
        version = self.targets.version
        target = self.targets.latest()
        if version == self._target_version or target is None:
            return
        self._target_version = version
        if self._target_arrived_s is not None:
            gap_s = now - self._target_arrived_s
            if gap_s <= self.config.control.slow_vision_timeout_s:
                self._delays.append(now - target.stamp_s + gap_s)
        self._target_arrived_s = now

    def vision_delay_s(self) -> float | None:
        """The recent worst delay from a frame's capture to the target after it; None unknown."""
        return max(self._delays) if len(self._delays) >= 3 else None

    def target_timeout_s(self) -> float:
        """How old a target may be and still drive PBVS: longer while the vision is slow."""
        control = self.config.control
        delay = self.vision_delay_s()
        if delay is None:
            return control.target_timeout_s
        return min(max(control.target_timeout_s, 1.5 * delay), control.slow_vision_timeout_s)

    def _paced_for_vision(self, twist: Twist) -> tuple[Twist, bool]:
        """Slow the twist so the finger moves at most ``control.blind_travel_m`` per delay."""
        delay = self.vision_delay_s()
        speed = float(np.linalg.norm(twist.linear_mps))
        if delay is None or speed <= 0.0:
            return twist, False
        cap = self.config.control.blind_travel_m / delay
        if speed <= cap or cap >= self.limiter.tip_speed_limit_mps:
            return twist, False
        k = cap / speed
        return Twist(twist.linear_mps * k, twist.angular_rps * k, twist.axes, twist.point), True

    def _camera_live(self, now: float) -> bool:
        """Whether a new camera frame arrived within the twist timeout (True when the loop is
        not given the frames). Arrival, not capture time: a busy renderer or driver delivers
        frames late, a frozen camera delivers none."""
        if self.frames is None:
            return True
        if self.frames.version != self._frames_seen:
            self._frames_seen = self.frames.version
            self._frame_arrived_s = now  # seen once per cycle: up to a period late
        return now - self._frame_arrived_s <= self.config.control.command_timeout_s

    def _guarded_cycle(self, q: np.ndarray, powered: bool, report: _SourceReport) -> ServoResult:
        if self._guarded_request is not None:
            req = self._guarded_request
            cam = self.model.forward(q, "camera")
            self._guarded = GuardedMove(
                self.model.forward(q, "finger"),
                cam[:3, :3] @ req.direction_cam,
                req.speed_mps,
                req.distance_m,
                line_gain=self.config.control.kp,
                orientation_gain=self.config.control.orientation_gain,
            )
            self._guard = req.guard
            self._touched = req.touched
            self._after_touch_m = req.after_touch_m
            self._touched_at_m = None
            self._search_end_m = req.distance_m
            self._follow_target = req.follow_target
            self._pushes = req.pushes
            self._after_touch_speed_mps = req.after_touch_speed_mps
            self._slow_from_m = req.slow_from_m
            self._guarded_request = None
        assert self._guarded is not None
        self._extend_on_touch()
        if self._follow_target and self._touched_at_m is None and not self._guard_triggered:
            self._aim_at_target(q)
        if not self._guard_triggered and self._guard is not None:
            try:
                self._guard_triggered = bool(self._guard())
            except Exception:
                # A guard that cannot answer is treated as tripped: stopping is the safe side.
                log.exception("guard of the guarded move failed; stopping the move")
                self._guard_triggered = True
        twist = Twist.zero("finger")
        if not (self._guard_triggered or self._move_done):
            step = self._guarded.update(self.model.forward(q, "finger"), self.period_s)
            self._move_done = step.done
            twist = step.twist
        report.travelled_m = self._guarded.travelled_m
        report.move_done = self._move_done
        report.guard_triggered = self._guard_triggered
        report.touched_at_m = self._touched_at_m
        if self._move_done or self._guard_triggered:
            if self._mode == "backoff":
                self._finish_backoff()
            # The line ends here: servos that coasted on their lag would push on past it.
            return self.limiter.halt("ok" if powered else "unpowered", q)
        block = None if self._pushes else self._blocked_axis()
        return self.limiter.solve(q, twist, self.period_s, powered=powered, blocked_axis_cam=block)

    def _aim_at_target(self, q: np.ndarray) -> None:
        assert self._guarded is not None
        target = self.targets.latest()
        if target is None:
            return
        if not self.clock.now() - target.stamp_s <= self.config.control.target_timeout_s:
            return  # an old measurement says nothing about where the finger drifted since
        position, _ = self._retime(target, q)
        if not np.all(np.isfinite(position)):
            return
        cam = self.model.forward(q, "camera")
        self._guarded.aim_through(cam[:3, :3] @ position + cam[:3, 3], _MAX_AIM_SHIFT_M)

    def _slow_down(self) -> None:
        assert self._guarded is not None
        if self._after_touch_speed_mps is not None:
            self._guarded.speed_mps = min(self._guarded.speed_mps, self._after_touch_speed_mps)

    def _extend_on_touch(self) -> None:
        assert self._guarded is not None
        if self._slow_from_m is not None and self._guarded.travelled_m >= self._slow_from_m:
            self._slow_down()
        if self._touched is None or self._touched_at_m is not None or self._guard_triggered:
            return
        try:
            touched = bool(self._touched())
        except Exception:
            log.exception("touch check of the guarded move failed; the move keeps its length")
            self._touched = None
            return
        if touched:
            self._touched_at_m = self._guarded.travelled_m
            self._guarded.distance_m = self._touched_at_m + self._after_touch_m
            self._slow_down()
            self._move_done = False

    def _retime(self, target: CameraTarget, q_now: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The target in the camera frame of now, from the camera frame it was seen in."""
        position = np.asarray(target.position_cam_m, dtype=float)
        normal = np.asarray(target.normal_cam, dtype=float)
        q_then = self._history.at(target.stamp_s)
        if q_then is None or np.array_equal(q_then, q_now):
            return position, normal
        rel = camera_motion(self.model, q_then, q_now)
        return rel[:3, :3] @ position + rel[:3, 3], rel[:3, :3] @ normal

    def _finger_twist(self, q: np.ndarray) -> np.ndarray:
        """The finger tip twist (v, ω; camera axes) of the last command at joints ``q``."""
        _, jac = self.model.pose_and_jacobian(q, "camera")
        qdot = self.limiter.last_qdot
        return np.concatenate([self.limiter.tip_jacobian(jac) @ qdot, jac[3:] @ qdot])

    # helpers -------------------------------------------------------------------------------

    def _make_status(
        self,
        result: ServoResult,
        report: _SourceReport,
        compute_s: float,
        joints_stamp_s: float,
    ) -> ControlStatus:
        rate, jitter = self._timing()
        return ControlStatus(
            stamp_s=self.clock.now(),
            mode=self._mode,
            motion=result.status,
            condition=result.condition,
            scale=result.scale,
            limited_by=result.limited_by,
            tip_speed_mps=result.tip_speed_mps,
            qdot_rps=tuple(float(v) for v in result.qdot_rps),
            period_s=self._last_period_s,
            rate_hz=rate,
            jitter_p99_s=jitter,
            overruns=self._overruns,
            compute_s=compute_s,
            fault=self._fault,
            backoff=self.backoff_reason,
            vision_delay_s=self.vision_delay_s() if self._mode == "pbvs" else None,
            converged=report.converged,
            distance_m=report.distance_m,
            axis_error_rad=report.axis_error_rad,
            travelled_m=report.travelled_m,
            joints_stamp_s=joints_stamp_s,
            move_done=report.move_done,
            guard_triggered=report.guard_triggered,
            touched_at_m=report.touched_at_m,
        )

    def _timing(self) -> tuple[float, float]:
        """(mean rate, p99 jitter) of the window, recomputed every ``_TIMING_EVERY`` periods:
        a percentile of 500 values every cycle would be most of an idle app's control cost."""
        count = self._period_count
        cache = self._timing_cache
        if cache is None or count < _TIMING_EVERY or count - cache[0] >= _TIMING_EVERY:
            periods = self.periods_s()
            if len(periods):
                rate = 1.0 / float(np.mean(periods))
                jitter = float(np.percentile(np.abs(periods - self.period_s), 99))
            else:
                rate, jitter = math.nan, math.nan
            cache = self._timing_cache = (count, rate, jitter)
        return cache[1], cache[2]

    def _next_tick(self, t0: float, tick: int) -> int:
        tick += 1
        behind = int((self.clock.now() - (t0 + tick * self.period_s)) // self.period_s)
        if behind > 0:
            self._overruns += behind
            tick += behind
        return tick

    def _clear_sources(self, keep_jog: bool = False) -> None:
        if not keep_jog:
            self.jogger.clear()
        self._pbvs = None
        self._pbvs_running = False
        self._guarded_request = None
        self._guarded = None
        self._guard = None
        self._touched = None
        self._touched_at_m = None
        self._follow_target = False
        self._pushes = False
        self._move_done = False
        self._guard_triggered = False

    def _require_no_fault(self) -> None:
        if self._mode == "fault":
            raise MotionRefusedError(f"the arm is in fault ({self._fault}); call resume() first")
        if self._mode == "backoff":
            raise MotionRefusedError(f"the finger is backing off ({self.backoff_reason})")

    def _enter_fault(self, message: str, hardware: bool = False) -> None:
        if self._mode == "fault":
            return
        self._halt_arm()
        self._fault = message
        self._hardware_fault = hardware
        self._mode = "fault"
        self._backoff = None
        self._clear_sources()

    def _halt_arm(self) -> None:
        self.limiter.reset()
        try:
            self.arm.emergency_stop()
        except Exception as exc:  # a failing stop must not mask the reason for it
            self._fault = self._fault or f"emergency stop failed: {exc}"
