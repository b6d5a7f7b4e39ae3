"""The application: drivers, stages linked by topics, shared state and lifecycle."""

from __future__ import annotations

import asyncio
import logging
import math
import os
import secrets
import time
from contextlib import AsyncExitStack
from dataclasses import dataclass
from typing import Any, Literal, cast

from wheelarm.actions import ACTION_KINDS, PRESS, Action
from wheelarm.button_names import button_names, name_at
from wheelarm.clock import Clock, LockstepClock, RealClock
from wheelarm.config import Config
from wheelarm.control.jog import JogCommandError
from wheelarm.control.loop import ControlLoop, MotionRefusedError
from wheelarm.control.pbvs import CameraTarget
from wheelarm.drivers import (
    ArmDriver,
    CameraDriver,
    ContactDriver,
    ContactReading,
    DriverContext,
    Frame,
    JointState,
    RangeDriver,
    RangeReading,
    create_driver,
)
from wheelarm.errors import HardwareFaultError, TargetRejectedError
from wheelarm.give_way import GiveWay
from wheelarm.kinematics import ArmModel
from wheelarm.knock_task import KnockTask
from wheelarm.priority import worker_pool
from wheelarm.range_window import RangeWindow
from wheelarm.setup_steps import setup_steps
from wheelarm.supervisor import Supervisor
from wheelarm.task import PressTask, TaskInputs, TaskResult, TaskState, rough_reach_reason
from wheelarm.topics import Topic
from wheelarm.vision.button_choice import ButtonChoice, blob_json
from wheelarm.vision.pipeline import VisionPipeline
from wheelarm.web.stream import Overlay

log = logging.getLogger(__name__)

# The rough reach check before any motion uses the median of this many recent sonar ranges.
REACH_RANGE_MAX_AGE_S = 1.0
RELEASE_POLL_S = 0.02  # how often a shutdown looks whether the finger is free yet
REACH_RANGE_MIN_COUNT = 3

State = Literal[
    "idle",
    "jogging",
    "selecting",
    "mapping",
    "approaching",
    "pressing",
    "knocking",
    "retracting",
    "done",
    "aborted",
    "stopped",
    "fault",
]


@dataclass
class TaskOutcome:
    """How the last press task ended."""

    outcome: str
    reason: str | None
    duration_s: float
    surface_error_m: float | None = None  # first touch past (+) the surface the vision saw
    action: Action = PRESS
    knocked: int = 0  # the knocks that reached the knock force
    button: str | None = None  # where the button sits among those found ("at the top left")

    @classmethod
    def from_status(cls, last: dict[str, Any]) -> TaskOutcome:
        """The outcome from ``/api/status``'s ``last_task`` (the benchmarks read it there)."""
        action = Action(last.get("action", "press"), last.get("hold_s"), last.get("knocks"))
        return cls(
            last["outcome"],
            last["reason"],
            last["duration_s"],
            last.get("surface_error_m"),
            action,
            int(last.get("knocked") or 0),
            last.get("button"),
        )


def resolve_token(config: Config) -> str:
    """Pairing token: WHEELARM_TOKEN, else web.token, else a fresh random one."""
    return os.environ.get("WHEELARM_TOKEN") or config.web.token or secrets.token_urlsafe(12)


def make_clock(config: Config) -> Clock:
    return LockstepClock() if config.sim.clock == "lockstep" else RealClock()


class Topics:
    """Every topic of the running app."""

    def __init__(self) -> None:
        self.frames: Topic[Frame] = Topic("frames")
        self.ranges: Topic[RangeReading] = Topic("ranges")
        self.contacts: Topic[ContactReading] = Topic("contacts")
        self.joints: Topic[JointState] = Topic("joints")


class App:
    """Owns the drivers and stages; the web layer and the CLI talk to this."""

    def __init__(
        self, config: Config, clock: Clock | None = None, token: str | None = None
    ) -> None:
        self.config = config
        # What set-up is left is a fact of the config the app started with.
        self.setup = [step.as_dict() for step in setup_steps(config)]
        # A clock passed in is driven by the caller (tests, benches); an own lockstep clock
        # drives itself as fast as the CPU allows.
        self._drive_clock = clock is None and config.sim.clock == "lockstep"
        self.clock = clock or make_clock(config)
        self.token = token or resolve_token(config)
        self.topics = Topics()
        self.context = DriverContext(clock=self.clock, config=config)
        self._state: State = "idle"
        self._fatal: str | None = None
        self.warning: str | None = None
        self.last_task: TaskOutcome | None = None
        self._stack = AsyncExitStack()
        self.supervisor = Supervisor(self.clock, self._stage_failed, self._enter_fault)
        self.control: ControlLoop
        self.vision: VisionPipeline
        self.model: ArmModel
        self.task: PressTask | None = None
        self.task_action = PRESS  # what the running (or last) task was asked to do
        self.task_button: str | None = None  # the running task's button, by its place
        self._task_future: asyncio.Task[None] | None = None
        # The mapper's bundle adjustment gets its own thread so it never delays tracking (on
        # the lockstep clock the pipeline maps inline instead, so that a seed fixes the run).
        self._mapper_pool = None if self.clock.lockstep else worker_pool(1, "mapper")
        self.camera: CameraDriver
        self.range_sensor: RangeDriver
        self.contact: ContactDriver
        self.arm: ArmDriver
        self.overlays: list[Overlay] = []
        self._clock_task: asyncio.Task[None] | None = None
        self._started = False
        self._recent_ranges = RangeWindow()
        self.buttons = ButtonChoice(self.clock, config.vision.snap_radius_px)
        # Told by the control loop how it keeps time; the vision and the stream shed work by it.
        self.give_way = GiveWay(1.0 / config.control.rate_hz)

    # lifecycle -----------------------------------------------------------------------------

    async def start(self) -> None:
        """Start the drivers (arm last) and then every stage; on a failure, stop what started."""
        try:
            await self._start()
        except BaseException:
            await self.stop()
            raise

    async def _start(self) -> None:
        if self._drive_clock and isinstance(self.clock, LockstepClock):
            self._clock_task = asyncio.create_task(self.clock.run_forever(), name="lockstep")
        self.camera = await self._start_driver("camera")
        self.range_sensor = await self._start_driver("range")
        self.contact = await self._start_driver("contact")
        self.arm = await self._start_driver("arm")
        self._stack.callback(self.arm.emergency_stop)
        self.vision = VisionPipeline(
            self.config,
            self.clock,
            self.topics.frames,
            self.topics.ranges,
            self.topics.joints,
            executor=self._mapper_pool,
            give_way=self.give_way,
        )
        if self._mapper_pool is not None:
            self._stack.callback(self._mapper_pool.shutdown, wait=False, cancel_futures=True)
        self.overlays.append(self.vision.draw_overlay)
        # The control loop only reads the target topic, and TargetEstimate is a CameraTarget.
        targets = cast("Topic[CameraTarget]", self.vision.target_cam)
        topics = self.topics
        self.control = ControlLoop(
            self.arm,
            self.clock,
            self.config,
            targets,
            topics.joints,
            frames=topics.frames,
            contact=self.contact,
            contacts=topics.contacts,
            give_way=self.give_way,
        )
        self.model = self.control.model
        self._spawn_stages()
        self._started = True

    async def _start_driver(self, kind: Literal["camera", "range", "contact", "arm"]) -> Any:
        driver = create_driver(kind, self.config, self.context)
        await self._stack.enter_async_context(driver)
        return driver

    def _spawn_stages(self) -> None:
        self.supervisor.spawn("frame grab", self._frame_grab)
        self.supervisor.spawn("sonar poll", self._sonar_poll)
        self.supervisor.spawn("control loop", self.control.run)
        for name, factory in self.vision.stages().items():
            self.supervisor.spawn(name, factory)

    async def stop(self) -> None:
        """Halt the arm first, then stop stages and drivers (arm torque stays as it is)."""
        self.halt("shutting down")
        if self._task_future is not None:
            self._task_future.cancel()
            await asyncio.gather(self._task_future, return_exceptions=True)
        await self.supervisor.close()
        if self._started:
            await self.vision.close()
        if self._clock_task is not None:
            self._clock_task.cancel()
            await asyncio.gather(self._clock_task, return_exceptions=True)
        await self._stack.aclose()

    # stages --------------------------------------------------------------------------------

    async def _frame_grab(self) -> None:
        seq = -1
        while True:
            frame = await self.camera.next_frame(seq)
            seq = frame.seq
            self.topics.frames.publish(frame)

    async def _sonar_poll(self) -> None:
        while True:
            reading = await self.range_sensor.read()
            self._recent_ranges.add(reading)
            self.topics.ranges.publish(reading)

    # supervision ---------------------------------------------------------------------------

    def _stage_failed(self, name: str, exc: BaseException) -> None:
        reason = str(exc) if isinstance(exc, HardwareFaultError) else f"{name} failed: {exc}"
        if self.task is not None:
            self.task.halted(
                f"the arm stopped ({reason}): check that part and its cable, then tap the "
                "button again"
            )
        self.halt(reason)
        self.warning = reason

    def _enter_fault(self, message: str) -> None:
        self.halt(message)
        self._fatal = message

    # state ---------------------------------------------------------------------------------

    @property
    def state(self) -> State:
        """What the arm is doing, as /api/status reports it."""
        if self._fatal is not None or (self._started and self.control.mode == "fault"):
            return "fault"
        jogging = self._started and self.control.mode == "jog"
        if jogging and self.control.jogger.active(self.clock.now()):
            return "jogging"
        return self._state

    @property
    def fault(self) -> str | None:
        """The reason the arm cannot move, in plain words, or None."""
        if self._fatal is not None:
            return self._fatal
        if self._started and self.control.fault is not None:
            return self.control.fault
        return None

    # commands ------------------------------------------------------------------------------

    def halt(self, reason: str) -> None:
        """Stop all motion now; synchronous and safe from anywhere."""
        if not self._started:
            return
        self.control.stop()
        log.info("halt: %s", reason)

    async def release_touch(self, limit_s: float) -> None:
        """Shutting down: wait, at most ``limit_s`` of wall time, while the control loop backs a
        finger left touching something off (its relief after a halt), so no exit leaves it
        pressing a button until the next start."""
        deadline_s = time.monotonic() + limit_s
        while self._started and time.monotonic() < deadline_s:
            reading = self.topics.contacts.latest()
            if self.control.mode != "backoff" and not (reading is not None and reading.contact):
                return
            await asyncio.sleep(RELEASE_POLL_S)

    def stop_motion(self) -> None:
        """The STOP button: halt at once and stay stopped until the next command."""
        self.halt("stop requested")
        self._state = "stopped"

    async def set_power(self, on: bool) -> None:
        """Servo torque on or off; the status shows what the arm reports back."""
        if not on:
            self.halt("power off")
        try:
            await self.arm.set_torque(on)
        except HardwareFaultError as exc:
            raise TargetRejectedError(f"could not switch the servos: {exc}", status=503) from exc
        if on and self._state == "stopped":
            self._state = "idle"

    def _seen_frame(self, frame_seq: int | None) -> Frame:
        """Frame ``frame_seq`` (the one the user saw) while the vision still keeps it, else the
        newest: the frame ``VisionPipeline.select`` takes its template from."""
        frame: Frame | None = None
        if self._started and frame_seq is not None:
            frame = self.vision.frame(frame_seq)
        if frame is None:
            frame = self.topics.frames.latest()
        if frame is None:
            raise TargetRejectedError("no camera image yet", status=503)
        return frame

    async def preview_target(
        self,
        x: float,
        y: float,
        frame_seq: int | None,
        snap_radius_px: float | None = None,
        action: Action = PRESS,
    ) -> dict[str, Any]:
        """Where a tap would aim: snapped to a nearby button, not yet started.

        The snap uses the frame the user saw (``_seen_frame``); ``tap`` echoes the tapped pixel
        so the GUI can tell which tap a late answer belongs to. A client that sends
        ``snap_radius_px`` asks for a button: a tap with none that near is refused (422),
        unless the action is a knock, which needs none (``button`` null). ``actions`` lists
        what the tap allows: every action on a button, only a knock on a bare surface.
        """
        self._check_pixel(x, y)
        frame = self._seen_frame(frame_seq)
        radius = self.buttons.snap_radius_px(snap_radius_px)
        answer: dict[str, Any] = {
            "frame_seq": frame_seq,
            "tap": [x, y],
            "snap_radius_px": radius,
            "actions": list(ACTION_KINDS),
        }
        if snap_radius_px is None:
            blob = await self.buttons.nearest(frame, (x, y), radius)
            sx, sy = (x, y) if blob is None else blob.center_px
            return {"x": sx, "y": sy, "snapped": (sx, sy) != (x, y), **answer}
        if not action.needs_button:
            blob = await self.buttons.nearest(frame, (x, y), radius)
            if blob is None:
                answer["actions"] = ["knock"]
                return {"x": x, "y": y, "snapped": False, "button": None, **answer}
            button = blob_json(blob)
        else:
            button = blob_json(await self.buttons.button_at(frame, (x, y), radius))
        return {"x": button["x"], "y": button["y"], "snapped": True, "button": button, **answer}

    async def select_target(
        self,
        x: float,
        y: float,
        frame_seq: int | None,
        snap_radius_px: float | None = None,
        action: Action = PRESS,
    ) -> dict[str, Any]:
        """A confirmed touch: take the template from that frame and start the action's task.

        With ``snap_radius_px`` a press or a hold must be on a button or that near one (else
        422), as in ``preview_target``; the task aims at that button's centre. A knock aims at
        the pixel as given, needs no button and tracks none: the sonar gives its depth.
        """
        self._check_pixel(x, y)
        if self.task_running():
            raise TargetRejectedError("a press task is already running: cancel it first")
        self._ready_to_move()
        aim = (x, y)
        if snap_radius_px is not None and action.needs_button:
            radius = self.buttons.snap_radius_px(snap_radius_px)
            button = await self.buttons.button_at(self._seen_frame(frame_seq), aim, radius)
            aim = button.center_px
        # Named by its place among the buttons found in the picture the user chose in (the
        # vision reads no labels), as the scan named it; a knock's spot has no name.
        button_name = None
        if action.needs_button:
            listed = await self.buttons.buttons_in(self._seen_frame(frame_seq))
            button_name = name_at(listed, *aim)
        range_m = self._refuse_if_clearly_unreachable(*aim)
        inputs = TaskInputs(
            self.config,
            self.clock,
            self.control,
            self.vision,
            self.topics.frames,
            self.topics.joints,
            self.topics.contacts,
            self.model,
            self._recent_ranges,
        )
        task: PressTask
        if action.kind == "knock":
            if range_m is None:
                raise TargetRejectedError(
                    "the distance sensor gets no echo from that surface: a knock needs its "
                    "distance; point the camera straight at it, 20–50 cm away"
                )
            assert action.knocks is not None
            task = KnockTask(inputs, self._task_state, aim, range_m, action.knocks)
            sx, sy = aim
        else:
            sx, sy = await self.vision.select(aim, frame_seq)
            task = PressTask(inputs, self._task_state, hold_s=action.hold_s)
        self.task = task
        self.task_action = action
        self.task_button = button_name
        self._state = "selecting"
        self._task_future = asyncio.create_task(self._run_task(task), name="press task")
        return {"x": sx, "y": sy, "snapped": (sx, sy) != (x, y), "frame_seq": frame_seq}

    async def list_buttons(self, frame_seq: int | None) -> dict[str, Any]:
        """The buttons the vision finds in the frame the user sees (``_seen_frame``), in reading
        order: centre and radius in image pixels, and which frame it looked at."""
        frame = self._seen_frame(frame_seq)
        height, width = frame.image.shape[:2]
        listed = await self.buttons.buttons_in(frame)
        names = button_names(listed)
        buttons = [{**b, "name": name} for b, name in zip(listed, names, strict=True)]
        return {"frame_seq": frame.seq, "width": width, "height": height, "buttons": buttons}

    def _refuse_if_clearly_unreachable(self, x: float, y: float) -> float | None:
        """The sonar's recent range (m), or None; 409 when the point is clearly out of reach."""
        # A median of several fresh readings: one sonar outlier must not refuse a reachable
        # button (nor wave through an unreachable one).
        range_m = self._recent_ranges.median_m(
            self.clock.now(), REACH_RANGE_MAX_AGE_S, REACH_RANGE_MIN_COUNT
        )
        joints = self.topics.joints.latest()
        if range_m is None or joints is None:
            return range_m  # the map-based check after mapping still guards the approach
        reason = rough_reach_reason(self.model, self.config, joints.positions_rad, (x, y), range_m)
        if reason is not None:
            raise TargetRejectedError(reason, status=409)
        return range_m

    async def _run_task(self, task: PressTask) -> None:
        try:
            result = await task.run()
        except Exception as exc:
            log.exception("press task failed")
            self.halt("press task failed")
            result = TaskResult(
                "aborted",
                f"internal error: {exc}; tap the button again, and restart wheelarm if it "
                "happens again",
                0.0,
            )
        self.last_task = TaskOutcome(
            result.outcome,
            result.reason,
            result.duration_s,
            result.surface_error_m,
            self.task_action,
            task.knocked if isinstance(task, KnockTask) else 0,
            self.task_button,
        )
        # The one line per task a log reader needs: what, which button, how long, how hard.
        log.info(
            "task %s: %s, button %s, %.1f s, peak force %.1f N%s",
            self.task_action.label(),
            result.outcome,
            self.task_button or "none",
            result.duration_s,
            result.peak_force_n,
            f": {result.reason}" if result.reason else "",
        )
        self._state = result.outcome
        self.task = None

    def _task_state(self, state: TaskState) -> None:
        self._state = state

    def cancel_task(self) -> None:
        """Cancel the running task: it retracts and ends aborted."""
        if self.task is not None:
            self.task.cancel()

    def task_running(self) -> bool:
        return self.task is not None

    def jog(self, linear: tuple[float, float, float], angular: tuple[float, float, float]) -> None:
        """Camera-frame joystick command (normalised); the deadman stops the arm by itself."""
        if not (any(linear) or any(angular)):
            # A release (zero) only ends a running jog; it never leaves a STOP or a task.
            if self._started and self.control.mode == "jog":
                self.control.jog(linear, angular)
            return
        if self.task_running():
            raise TargetRejectedError("a press task is running: cancel or STOP it first")
        self._ready_to_move()
        try:
            self.control.jog(linear, angular)
        except (JogCommandError, MotionRefusedError) as exc:
            raise TargetRejectedError(str(exc), status=400) from exc
        self._state = "idle"

    def _ready_to_move(self) -> None:
        """Refuse motion while faulted or unpowered; leave a stop or a cleared fault."""
        if self._fatal is not None:
            raise TargetRejectedError(f"the arm is in fault: {self._fatal}")
        if not self.powered():
            raise TargetRejectedError("the arm is powered off: switch power on first")
        if self.control.mode == "fault":
            if not self.arm.health().ok:
                raise TargetRejectedError(f"the arm is in fault: {self.control.fault}")
            self.control.resume()  # the bus answers again: a new command may start
        elif self.control.mode == "stopped":
            self.control.resume()

    def client_disconnected(self, jogging: bool) -> None:
        """The controlling GUI went away: a jog stops; a task continues or stops per config."""
        if jogging or self.config.task.on_client_disconnect == "stop":
            self.halt("controlling client disconnected")

    def _check_pixel(self, x: float, y: float) -> None:
        cam = self.config.camera_model
        if not (0 <= x < cam.width and 0 <= y < cam.height):
            raise TargetRejectedError(
                f"point ({x:.0f}, {y:.0f}) is outside the {cam.width}x{cam.height} image",
                status=400,
            )

    def powered(self) -> bool:
        state = self.topics.joints.latest()
        return bool(state is not None and state.torque_on)

    # status --------------------------------------------------------------------------------

    def status(self) -> dict[str, Any]:
        """The /api/status body (docs/design.md §8), strict JSON (no NaN or infinity)."""
        return _json_safe(self._status())

    def _status(self) -> dict[str, Any]:
        joints = self.topics.joints.latest()
        rng = self.topics.ranges.latest()
        contact = self.topics.contacts.latest()
        frame = self.topics.frames.latest()
        return {
            "state": self.state,
            "powered": self.powered(),
            "joints_rad": [float(v) for v in joints.positions_rad] if joints else None,
            **self._vision_status(),
            "range_m": rng.distance_m if rng else None,
            "range_status": rng.status if rng else None,
            "contact": {
                "force": contact.force if contact else 0.0,
                "force_n": contact.force_n if contact else None,
                "contact": contact.contact if contact else False,
            },
            "fault": self.fault,
            "warning": self.warning,
            "motion": self._motion_status(),
            "task": self._task_status(),
            "last_task": (
                {
                    "outcome": self.last_task.outcome,
                    "reason": self.last_task.reason,
                    "duration_s": self.last_task.duration_s,
                    "surface_error_m": self.last_task.surface_error_m,
                    **self.last_task.action.as_dict(),
                    "label": self.last_task.action.label(),
                    "knocked": self.last_task.knocked,
                    "button": self.last_task.button,
                }
                if self.last_task
                else None
            ),
            "frame_seq": frame.seq if frame else None,
            "time_s": self.clock.now(),
            "health": {
                kind: {"ok": h.ok, "message": h.message} for kind, h in self._health().items()
            },
            "setup": self.setup,
        }

    def _task_status(self) -> dict[str, Any] | None:
        """The running task's action, how far a knock has got and whether the computer is too
        busy for the usual pace (null while none runs)."""
        task = self.task
        if task is None:
            return None
        knocked = task.knocked if isinstance(task, KnockTask) else 0
        return {
            **self.task_action.as_dict(),
            "label": self.task_action.label(),
            "knocked": knocked,
            "busy": task.busy,
            "button": self.task_button,
        }

    def _vision_status(self) -> dict[str, Any]:
        if not self._started:
            return {
                "target": {"pixel": None, "camera_m": None, "tracking": False},
                "map": {"quality": "uninitialized", "keyframes": 0, "points": 0, "init": None},
                "scale": {"value": None, "samples": 0, "converged": False, "verdicts": {}},
                "vision": {"fps": None, "latency_s": None},
            }
        return self.vision.status()

    def _motion_status(self) -> dict[str, object] | None:
        latest = self.control.status.latest() if self._started else None
        return latest.as_dict() if latest is not None else None

    def _health(self) -> dict[str, Any]:
        if not self._started:
            return {}
        return {
            "camera": self.camera.health(),
            "range": self.range_sensor.health(),
            "contact": self.contact.health(),
            "arm": self.arm.health(),
        }


def _json_safe(value: Any) -> Any:
    """Replace non-finite floats by None so browsers can parse the JSON."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value
