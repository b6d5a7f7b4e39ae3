"""The press task: one touch to a pressed button, or a safe stop with a plain reason.

States (as ``/api/status`` reports them): ``selecting`` (the template is taken when the touch
is accepted) → ``mapping`` (a small exploratory motion until the map is good and the scale has
converged; skipped when both already hold and the target is being estimated) → ``approaching``
(PBVS to ``task.standoff_m`` in front of the button, finger axis along the panel normal) →
``pressing`` (a guarded straight move along the finger axis until the FSR reports the press
force, then a short hold) → ``retracting`` (back to the standoff, then to where the user left
the arm) → ``done``. ``cancel()`` retracts and ends ``aborted``; a STOP halts at once and ends
``stopped``. Every abort carries a reason a user understands.
"""

from __future__ import annotations

import logging
import math
import statistics
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from wheelarm.clock import Clock
from wheelarm.config import Config
from wheelarm.control.loop import (
    ControlLoop,
    ControlStatus,
    MotionRefusedError,
    reading_force_n,
)
from wheelarm.drivers import ContactReading, Frame, JointState
from wheelarm.geometry import invert
from wheelarm.kinematics import ArmModel
from wheelarm.light_touch import LIGHT_TOUCH_WAIT_S, LightTouch
from wheelarm.range_window import RangeWindow
from wheelarm.reach import solve_press_pose
from wheelarm.stage_budget import BUSY_SHARE, NOT_BUSY_SHARE, StageBudget, pace_share
from wheelarm.stroke_sonar import StrokeSonar
from wheelarm.topics import Topic
from wheelarm.vision.echo_surface import EchoSurface, echo_surface, sonar_spot_cam
from wheelarm.vision.pipeline import VisionPipeline
from wheelarm.vision.sift_tracker import to_gray
from wheelarm.vision.target import TargetEstimate

log = logging.getLogger(__name__)

TaskState = Literal["selecting", "mapping", "approaching", "pressing", "knocking", "retracting"]
Outcome = Literal["done", "aborted", "stopped"]

POLL_S = 0.02  # the task checks its conditions at the control rate's order of magnitude
MAPPING_FRAMES = 600  # frames the vision may look at while mapping (20 s at 30 frames/s)
MAPPING_MAX_S = 90.0  # ... and the wall time that takes at most (s)
SLOW_VISION_FPS = 8.0  # below this the computer, not the view, is why mapping failed
OBLIQUE_READINGS = 32  # sonar readings (2 s) too oblique to a good map: its panel is tilted
MAP_RESETS = 2  # ... and the mapping starts a new map at most this often
# A map lost this long while mapping is replaced by a new one: after many presses the keyframes
# of the view the user parks the arm in can all have been traded for views near the panel, and
# nothing then relocalises there (a day's 38th press failed every time after).
LOST_MAP_RESET_S = 1.0
SONAR_SILENT_S = 5.0  # mapping without a single usable sonar reading this long gives up (s)
APPROACH_TIMEOUT_S = 25.0  # of time at the usual pace, not held back by a slow vision (s)
PACED_MAX_S = 90.0  # ... and of wall time at most: as long as a user waits (s)
RETRACT_TIMEOUT_S = 15.0
FROZEN_CAMERA_S = 0.5  # no new frame for this long: the camera is not delivering
STUCK_WINDOW = 20  # contact readings (0.4 s at 50 Hz) all bit-identical: the sensor is stuck
HOLD_WEAK_FRACTION = 0.8  # a hold whose force stays below this share of the press force ...
HOLD_WEAK_S = 0.2  # ... this long has let go (s)
EXPLORE_SPEED_MPS = 0.04
# The exploratory motion moves at most this far between two frames the vision looks at (LK
# follows the corners frame to frame), and never slower than the floor below.
EXPLORE_STEP_M = 0.002
MIN_EXPLORE_SPEED_MPS = 0.005
SONAR_MAX_AGE_S = 0.5
SONAR_MIN_READINGS = 3
# A stroke that found nothing waits this long for sonar readings taken after it stopped; the
# finger this close to the panel by them (or past it) means the sensor failed, not the vision.
SENSOR_CHECK_S = 0.5
SENSOR_PAST_SURFACE_M = 0.001
SLOW_BEFORE_SURFACE_M = 0.002  # the stroke goes on at task.push_speed_mps from here on (m)
SENSOR_SILENT = "the finger sensor did not respond: check the sensor and its cable"
# Every reason ends in what the user can do next (tests/test_abort_reasons.py walks them).
CAMERA_STOPPED = "the camera stopped sending images: check its cable, then tap the button again"
LOST_SIGHT = (
    "lost sight of the button: keep it in view, with nothing in front of it, and tap it again"
)
REACH_NEXT_STEP = "move the wheelchair or the arm nearer the button, then tap it again"
CANCELLED = "cancelled by the user: tap a button in the picture to start again"
STOPPED = "stopped by the user: tap a button in the picture to go on"
BACKED_OFF = "the finger backed off; check what it touched, then tap the button again"
ARM_STOPPED_NEXT_STEP = "check the arm's power and cables, then tap the button again"
# During the stroke the sonar's own surface (median of at least this many readings) bounds the
# search too: the stroke ends a margin past it (docs/design.md, "The dead-sensor bound"). The
# margin is narrow where the sonar may hear the plate behind a proud cap, which puts its surface
# deeper than the button's; where the picture shows the sonar's spot on a cap of the same make,
# its surface is the button's and the margin covers the median's noise and the host's delays.
STROKE_SONAR_READINGS = 5
STROKE_SONAR_SEARCH_M = 0.001
STROKE_SONAR_CAP_SEARCH_M = 0.0025
# A stroke that ended at the vision's end with the sonar, read at rest, putting the panel
# further on searches on once, the vision's depth having been short. Where the sonar hears a
# cap of the button's make it goes the stroke's margin past it; where it may hear the plate,
# which a cap can stand 3–4 mm proud of, it stops short of it, so that a dead sensor never
# pushes a cap deeper than the force limit allows. A gap further than the most, and the vision
# was wrong about more than depth: the press gives up.
SEARCH_ON_MIN_GAP_M = 0.0005
SEARCH_ON_MAX_GAP_M = 0.008
SEARCH_ON_PAST_CAP_M = STROKE_SONAR_SEARCH_M
SEARCH_ON_PAST_PLATE_M = -0.0005
ECHO_SURFACES = {
    "cap": "a button's cap",
    "plate": "the plate around the buttons",
    "unknown": "a surface it cannot tell",
}
SONAR_END_TOLERANCE_M = 0.0002  # a stroke this close to the sonar's end reached it (m)
# PBVS near its goal but never inside the fine thresholds (target jitter, a stiff joint): held
# this close this long, the finger is in front of the button; the press follows the button
# sideways anyway.
SETTLED_M = 0.002
SETTLED_RAD = math.radians(3.0)
SETTLED_S = 1.0
SETTLE_RESET = 2.0
# Exploratory motion in camera axes (m): sideways and up/down, back where it started.
EXPLORE_MOVES = (
    (0.03, 0.0, 0.0),
    (-0.06, 0.0, 0.0),
    (0.03, 0.0, 0.0),
    (0.0, -0.025, 0.0),
    (0.0, 0.05, 0.0),
    (0.0, -0.025, 0.0),
)


class TaskAbort(Exception):
    """The task cannot go on; ``reason`` is for the user, ``retract`` says if backing off helps."""

    def __init__(self, reason: str, retract: bool = True) -> None:
        super().__init__(reason)
        self.reason = reason
        self.retract = retract


class TaskStopped(Exception):
    """A STOP halted the arm: the task ends without moving again."""


@dataclass
class TaskResult:
    """How a press task ended."""

    outcome: Outcome
    reason: str | None
    duration_s: float
    pressed_at_s: float | None = None
    peak_force_n: float = 0.0
    # Where the finger first touched, past (+) or short of (-) where the vision put the surface.
    surface_error_m: float | None = None


@dataclass(frozen=True)
class TaskInputs:
    """What the task reads and drives."""

    config: Config
    clock: Clock
    control: ControlLoop
    vision: VisionPipeline
    frames: Topic[Frame]
    joints: Topic[JointState]
    contacts: Topic[ContactReading]
    model: ArmModel
    ranges: RangeWindow | None = None


class FrozenReading:
    """True once ``STUCK_WINDOW`` loaded readings in a row are bit-identical (a stuck sensor)."""

    def __init__(self) -> None:
        self._recent: deque[float] = deque(maxlen=STUCK_WINDOW)

    def update(self, force: float) -> bool:
        self._recent.append(force)
        full = len(self._recent) == STUCK_WINDOW
        return full and self._recent[0] > 0 and len(set(self._recent)) == 1


class HoldForceCheck:
    """True once the force has stayed below ``HOLD_WEAK_FRACTION`` of the press force for
    ``HOLD_WEAK_S``: a hold no longer holds (a reading's noise dips it only for an instant)."""

    def __init__(self, press_force_n: float) -> None:
        self._floor_n = HOLD_WEAK_FRACTION * press_force_n
        self._since_s: float | None = None

    def update(self, force_n: float, now_s: float) -> bool:
        if force_n >= self._floor_n:
            self._since_s = None
            return False
        if self._since_s is None:
            self._since_s = now_s
        return now_s - self._since_s >= HOLD_WEAK_S


class TiltedMapCheck:
    """True when, since the map turned good, the scale took almost none of the sonar's readings
    and rejected ``OBLIQUE_READINGS`` as too oblique to the map's panel: the map is wrong."""

    def __init__(self, verdicts: dict[str, int]) -> None:
        self._verdicts = verdicts
        self._since: dict[str, int] | None = None

    def update(self, map_good: bool) -> bool:
        if not map_good:
            self._since = None
            return False
        if self._since is None:
            self._since = dict(self._verdicts)
            return False
        oblique = self._count("incidence")
        if oblique < OBLIQUE_READINGS or self._count("accepted") * 4 > oblique:
            return False
        self._since = None
        return True

    def _count(self, verdict: str) -> int:
        assert self._since is not None
        return self._verdicts.get(verdict, 0) - self._since.get(verdict, 0)


class LostMapCheck:
    """True once the map has been lost for ``LOST_MAP_RESET_S`` without a break."""

    def __init__(self) -> None:
        self._since_s: float | None = None

    def update(self, lost: bool, now_s: float) -> bool:
        if not lost:
            self._since_s = None
            return False
        if self._since_s is None:
            self._since_s = now_s
        if now_s - self._since_s < LOST_MAP_RESET_S:
            return False
        self._since_s = None
        return True


def _acted_at_s(status: ControlStatus) -> float:
    """When the joints the cycle of ``status`` acted on were read (its stamp without)."""
    return status.stamp_s if status.joints_stamp_s is None else status.joints_stamp_s


class SettleTimer:
    """True once the PBVS error has stayed near the settle band for ``SETTLED_S`` with its
    medians over that time inside it: a noisy panel normal or target jitters single samples
    out of the band, and the press follows the button sideways anyway. A sample far outside
    (``SETTLE_RESET`` times the band) starts the time again."""

    def __init__(self) -> None:
        self._since_s: float | None = None
        self._samples: deque[tuple[float, float, float]] = deque()

    def update(self, now_s: float, distance_m: float | None, angle_rad: float | None) -> bool:
        if (
            distance_m is None
            or angle_rad is None
            or distance_m > SETTLE_RESET * SETTLED_M
            or angle_rad > SETTLE_RESET * SETTLED_RAD
        ):
            self._since_s = None
            self._samples.clear()
            return False
        if self._since_s is None:
            self._since_s = now_s
        self._samples.append((now_s, distance_m, angle_rad))
        while self._samples[0][0] < now_s - SETTLED_S:
            self._samples.popleft()
        if now_s - self._since_s < SETTLED_S:
            return False
        distances = [d for _, d, _ in self._samples]
        angles = [a for _, _, a in self._samples]
        return statistics.median(distances) <= SETTLED_M and statistics.median(angles) <= (
            SETTLED_RAD
        )


class PressTask:
    """One press, from an accepted touch to done/aborted/stopped."""

    def __init__(
        self,
        inputs: TaskInputs,
        on_state: Callable[[TaskState], None],
        hold_s: float | None = None,
    ) -> None:
        self.io = inputs
        self.cfg = inputs.config.task
        self.hold_s = self.cfg.hold_s if hold_s is None else hold_s
        self._on_state = on_state
        self.state: TaskState = "selecting"
        self.started_s = inputs.clock.now()
        self._cancel_reason: str | None = None
        self._halt_reason: str | None = None
        self._start_q: np.ndarray | None = None
        self._pressed_at_s: float | None = None
        self._peak_force_n = 0.0
        self._surface_error_m: float | None = None
        self._lost_since_s: float | None = None
        self.busy = False  # the computer runs this stage well below its usual pace
        self._sonar_margin_m = STROKE_SONAR_SEARCH_M
        self._echo_surface: EchoSurface = "unknown"
        self._light = LightTouch()
        # The sonar's surface of the button and where it ended the search (m of stroke).
        self._sonar_search: tuple[float, float] | None = None

    # control from outside ------------------------------------------------------------------

    def halted(self, reason: str) -> None:
        """The app halted the arm for a failure (not a STOP): end aborted with this reason."""
        self._halt_reason = reason

    def cancel(self, reason: str = CANCELLED) -> None:
        """Ask the task to retract and end aborted (takes effect within one poll)."""
        self._cancel_reason = reason

    # the run -------------------------------------------------------------------------------

    async def run(self) -> TaskResult:
        joints = self.io.joints.latest()
        self._start_q = None if joints is None else joints.positions_rad.copy()
        try:
            await self._steps()
        except TaskAbort as abort:
            log.debug("press task aborted: %s", abort.reason)
            if abort.retract:
                await self._safe_retract()
            return self._result("aborted", abort.reason)
        except MotionRefusedError:
            # The arm faulted (or began backing off) between two of the task's checks.
            backoff = self.io.control.backoff_reason
            fault = self.io.control.fault
            reason = (
                f"{backoff}: {BACKED_OFF}"
                if backoff
                else f"the arm stopped: {fault}; {ARM_STOPPED_NEXT_STEP}"
            )
            log.debug("press task aborted: %s", reason)
            return self._result("aborted", reason)
        except TaskStopped:
            # The app has already halted the arm; nothing moves any more.
            if self._halt_reason is not None:
                return self._result("aborted", self._halt_reason)
            return self._result("stopped", STOPPED)
        finally:
            self.io.vision.clear_target()
        self.io.control.hold()
        return self._result("done", None)

    async def _steps(self) -> None:
        await self._mapping()
        await self._approaching()
        await self._pressing()
        await self._retracting(home=True)

    def _result(self, outcome: Outcome, reason: str | None) -> TaskResult:
        return TaskResult(
            outcome,
            reason,
            self.io.clock.now() - self.started_s,
            self._pressed_at_s,
            self._peak_force_n,
            self._surface_error_m,
        )

    def _enter(self, state: TaskState) -> None:
        self.state = state
        self._on_state(state)

    # states --------------------------------------------------------------------------------

    async def _mapping(self) -> None:
        self._enter("mapping")
        if self._vision_ready():
            return
        started_s = self.io.clock.now()
        poses = self.io.vision.camera_pose
        first_pose = poses.version
        moves = list(EXPLORE_MOVES)
        tilted = TiltedMapCheck(self.io.vision.stats.scale_verdicts)
        lost = LostMapCheck()
        resets = 0
        while not self._vision_ready():
            self._check_common(allow_lost=True)
            if lost.update(self._map_quality() == "lost", self.io.clock.now()):
                log.warning("the map does not find itself in this view: starting a new map")
                self.io.vision.reset_map()
            if resets < MAP_RESETS and tilted.update(self._map_good()):
                # A two-view start on a flat panel can pick the wrong one of its two planes:
                # then the sonar's every echo looks oblique and the scale never converges.
                resets += 1
                log.warning("the map's panel is tilted against the sonar: starting a new map")
                self.io.vision.reset_map()
            # The limit counts the frames the vision looked at, so a slow computer gets as
            # many views as a fast one (within a bound of wall time).
            frames = poses.version - first_pose
            elapsed_s = self.io.clock.now() - started_s
            self.busy = self._mapping_busy()
            if frames > MAPPING_FRAMES or elapsed_s > MAPPING_MAX_S:
                raise TaskAbort(self._mapping_failure(frames, elapsed_s))
            if elapsed_s > SONAR_SILENT_S and self._sonar_silent():
                raise TaskAbort(
                    "the distance sensor gets no echo from the panel: check that nothing "
                    "covers it, and that the panel is 20–50 cm away"
                )
            status = self._control_status()
            if self.io.control.mode != "guarded" or (status and status.move_done):
                if not moves:
                    moves = list(EXPLORE_MOVES)
                move = np.asarray(moves.pop(0))
                self.io.control.guarded_move(
                    move / np.linalg.norm(move),
                    self._explore_speed_mps(),
                    float(np.linalg.norm(move)),
                )
                await self.io.clock.sleep(2 * POLL_S)
            await self.io.clock.sleep(POLL_S)
        self.io.control.hold()
        self.busy = False
        self._check_reach()

    async def _approaching(self) -> None:
        self._enter("approaching")
        self.io.control.approach(self.cfg.standoff_m)
        budget = StageBudget(APPROACH_TIMEOUT_S, PACED_MAX_S, self.io.clock.now())
        settle = SettleTimer()
        while True:
            await self.io.clock.sleep(POLL_S)
            self._check_common(allow_lost=False)
            status = self._control_status()
            now_s = self.io.clock.now()
            waited = status is not None and status.motion in ("slow_vision", "waiting_for_vision")
            # Time the vision held the arm back does not count against the approach, and on a
            # busy computer a second counts only the share of the usual pace it ran at.
            budget.tick(now_s, 0.0 if waited else self._pace_share(status))
            self.busy = budget.busy
            if status is not None and status.mode == "pbvs":
                settled = settle.update(now_s, status.distance_m, status.axis_error_rad)
                if status.converged or settled:
                    self.busy = False
                    return
            if budget.expired(now_s):
                raise TaskAbort(self._approach_timeout_reason(budget, now_s))

    def _mapping_busy(self) -> bool:
        """The mapping's views come slowly because the computer is busy (once said, until the
        pace is well back: the words do not flicker)."""
        fps = self.io.vision.pose_rate.fps(self.io.clock.now())
        status = self._control_status()
        share = self._pace_share(status) if status is not None else 1.0
        slack = NOT_BUSY_SHARE / BUSY_SHARE if self.busy else 1.0
        slow_views = fps is not None and fps < SLOW_VISION_FPS * slack
        return slow_views or share < (NOT_BUSY_SHARE if self.busy else BUSY_SHARE)

    def _pace_share(self, status: ControlStatus | None) -> float:
        """The share of the usual pace the vision and the control loop run at now."""
        rate_hz = None if status is None else status.rate_hz
        return pace_share(
            self.io.vision.target_rate.fps(self.io.clock.now()),
            rate_hz if rate_hz is not None and math.isfinite(rate_hz) else None,
            self.io.config.control.rate_hz,
        )

    def _approach_timeout_reason(self, budget: StageBudget, now_s: float) -> str:
        """Which limit the approach ran out of, and what to do about it."""
        elapsed_s = budget.elapsed_s(now_s)
        if elapsed_s > budget.max_s:
            return (
                f"could not reach the button in {elapsed_s:.0f} s, as the computer was busy: "
                "close other programs or other phones' video and try again"
            )
        return (
            f"could not reach the button in {elapsed_s:.0f} s: move the arm so it is straight "
            "ahead, 20–50 cm away, and try again"
        )

    async def _pressing(self) -> None:
        self._enter("pressing")
        contact = self.io.contacts.latest()
        if contact is not None and contact.contact:
            raise TaskAbort(
                "the finger sensor reports contact although nothing touches it: "
                "check the sensor and its cable",
                retract=False,
            )
        self.io.control.hold()
        await self.io.clock.sleep(POLL_S)
        self._echo_surface = "unknown"
        self._sonar_margin_m = await self._sonar_search_margin_m()
        self._light = LightTouch()
        # With a dead sensor the search is all the travel past the surface there is: it ends
        # contact_search_m past where the vision puts the button. Both it and the push after
        # the first touch leave room for what the servos do on their own if the host stalls.
        push_mps, travel_m = self._push()
        reach_m = self.cfg.standoff_m + min(self.cfg.contact_search_m, travel_m)
        self.io.control.guarded_move(
            None,
            self.cfg.press_speed_mps,
            reach_m,
            self._pressed,
            touched=self._touching,
            after_touch_m=travel_m,
            follow_target=True,
            pushes=True,
            after_touch_speed_mps=push_mps,
            # The surface may be nearer than the vision says: slow before it, so that a touch
            # found early is as gentle and a dead sensor's search overshoots no more.
            slow_from_m=self.cfg.standoff_m - SLOW_BEFORE_SURFACE_M,
        )
        await self._press_stroke(reach_m)
        self._pressed_at_s = self.io.clock.now()
        await self._hold()

    async def _press_stroke(self, reach_m: float) -> None:
        """Until the press force is reached; aborts when the stroke ends without it."""
        frozen = FrozenReading()
        sonar = StrokeSonar(STROKE_SONAR_READINGS)
        self._sonar_search = None
        sonar_seen_s = self.io.clock.now() - SONAR_MAX_AGE_S
        done_since_s: float | None = None
        touch_since_s: float | None = None
        searched_on, searched_on_s = False, math.inf
        stroke_before_m = 0.0  # the first stroke's length, once searching on from its end
        while True:
            await self.io.clock.sleep(POLL_S / 2)
            self._check_stop_or_cancel()
            reading = self._note_force()
            if reading is not None and frozen.update(reading.force):
                raise TaskAbort(
                    "the finger sensor reading is frozen: check the sensor and its cable"
                )
            status = self._control_status()
            if status is None or status.mode != "guarded":
                continue
            # The cycles before the search on started still report the first stroke's end.
            if searched_on and _acted_at_s(status) <= searched_on_s:
                continue
            if status.touched_at_m is None and status.travelled_m is not None and not searched_on:
                # The travel as of the joints' read, not the status's later publication: the
                # sonar's readings are placed on the stroke by their own time.
                sonar.note_travel(_acted_at_s(status), status.travelled_m)
                sonar_seen_s = self._place_sonar(sonar, sonar_seen_s)
                self._end_search_by_sonar(sonar)
            if status.touched_at_m is not None and self._surface_error_m is None:
                touched_m = stroke_before_m + status.touched_at_m
                self._surface_error_m = touched_m - self.cfg.standoff_m
            if status.guard_triggered:
                return
            if status.move_done and status.touched_at_m is not None:
                raise TaskAbort(
                    f"the button did not give way: {self.cfg.press_force_n:.0f} N not reached "
                    f"{self.cfg.press_travel_m * 1000:.0f} mm after the touch; check that it is "
                    "a push button and tap it again"
                )
            if not status.move_done:
                continue
            now_s = self.io.clock.now()
            done_since_s = now_s if done_since_s is None else done_since_s
            if touch_since_s is None and self._touching():
                touch_since_s = now_s
            # A touch at the very end of the move extends it on the next control cycle; a
            # stroke that ended on a light force waits a moment for it to be felt. If nothing
            # extends it, the search is over all the same.
            if touch_since_s is not None:
                waiting = now_s - touch_since_s < 0.2
            else:
                waiting = self._light.loaded and now_s - done_since_s < LIGHT_TOUCH_WAIT_S
            if waiting:
                continue
            further_m = None if searched_on else await self._search_on_m()
            if further_m is None:
                raise TaskAbort(await self._no_touch_reason(reach_m))
            log.info(
                "no touch where the vision put the button; the sonar puts it %.1f mm "
                "further: searching on",
                1000 * further_m,
            )
            searched_on, searched_on_s = True, self.io.clock.now()
            stroke_before_m = status.travelled_m or 0.0
            self._search_on(further_m)
            done_since_s = touch_since_s = None

    def _place_sonar(self, sonar: StrokeSonar, seen_s: float) -> float:
        """Feed the stroke's new sonar readings; returns the newest stamp taken."""
        if self.io.ranges is None:
            return seen_s
        for stamp_s, range_m in self.io.ranges.since(seen_s):
            if not sonar.can_place(stamp_s):
                break
            gap_m = self._gap_at_range(range_m)
            if gap_m is not None:
                sonar.add(stamp_s, gap_m)
            seen_s = stamp_s
        return seen_s

    def _end_search_by_sonar(self, sonar: StrokeSonar) -> None:
        """End the search a margin past where the sonar puts the panel, if that is nearer.

        The vision's surface can be some millimetres off; the sonar's is not tied to it. The
        search ends at the nearer of the two, so a dead sensor costs no more travel than that;
        a touch found late at either end still extends the stroke into a press.
        """
        surface_m = sonar.surface_m()
        if surface_m is None:
            return
        end_m = surface_m + self._sonar_margin_m
        self.io.control.end_search_at(end_m)
        self._sonar_search = (surface_m, end_m)

    async def _sonar_search_margin_m(self) -> float:
        """How far past the sonar's surface the stroke may search: wide where the sonar hears a
        cap as proud as the button's, narrow where it may hear the plate behind the caps."""
        frame, target = self.io.frames.latest(), self.io.vision.target_cam.latest()
        if frame is None or target is None:
            return STROKE_SONAR_SEARCH_M
        mounts = self.io.model.mounts
        spot = sonar_spot_cam(
            invert(mounts["camera"]) @ mounts["sonar"], target.position_cam_m, target.normal_cam
        )
        surface = await self.io.clock.run_blocking(
            echo_surface, to_gray(frame.image), self.io.config.camera_model, spot
        )
        log.info("at the press the sonar hears %s", ECHO_SURFACES[surface])
        self._echo_surface = surface
        return STROKE_SONAR_CAP_SEARCH_M if surface == "cap" else STROKE_SONAR_SEARCH_M

    async def _search_on_m(self) -> float | None:
        """How much further to search when the stroke ended short of where the sonar, read at
        rest, puts the panel (None: it did not, or by implausibly much, or the stroke ended at
        the sonar's own end)."""
        status = self._control_status()
        search = self._sonar_search
        if status is None or status.travelled_m is None:
            return None
        if search is not None and status.travelled_m >= search[1] - SONAR_END_TOLERANCE_M:
            return None
        gap_m = await self._gap_at_rest_m()
        if gap_m is None or not SEARCH_ON_MIN_GAP_M <= gap_m <= SEARCH_ON_MAX_GAP_M:
            return None
        past_m = SEARCH_ON_PAST_CAP_M if self._echo_surface == "cap" else SEARCH_ON_PAST_PLATE_M
        return gap_m + past_m if gap_m + past_m > 0 else None

    def _search_on(self, further_m: float) -> None:
        """One more stroke, slow from the start, as far as ``further_m``; a touch on it is a
        press as on the first."""
        push_mps, travel_m = self._push()
        self._sonar_search = None
        self.io.control.guarded_move(
            None,
            push_mps,
            further_m,
            self._pressed,
            touched=self._touching,
            after_touch_m=travel_m,
            follow_target=False,
            pushes=True,
            after_touch_speed_mps=push_mps,
        )

    async def _gap_at_rest_m(self) -> float | None:
        """The sonar's finger-to-panel gap from readings taken after the finger stopped."""
        stopped_s = self.io.clock.now()
        while self.io.clock.now() - stopped_s < SENSOR_CHECK_S:
            await self.io.clock.sleep(POLL_S)
            self._check_stop_or_cancel()
            gap_m = self.sonar_gap_m(max_age_s=self.io.clock.now() - stopped_s)
            if gap_m is not None:
                return gap_m
        return None

    async def _no_touch_reason(self, reach_m: float) -> str:
        """Why the stroke found nothing: the sensor, when the sonar puts the finger at the panel.

        The sonar reads the panel directly; a few readings taken after the stroke stopped tell
        whether the finger must be touching it although the sensor says nothing.
        """
        status = self._control_status()
        travelled_m = None if status is None else status.travelled_m
        search = self._sonar_search
        if search is not None and travelled_m is not None:
            surface_m, end_m = search
            if travelled_m >= end_m - SONAR_END_TOLERANCE_M:
                log.warning(
                    "no touch %.1f mm past the sonar's surface", 1000 * (travelled_m - surface_m)
                )
                return SENSOR_SILENT
        gap_m = await self._gap_at_rest_m()
        if gap_m is not None and gap_m <= SENSOR_PAST_SURFACE_M:
            log.warning("no touch sensed with the sonar %.1f mm from the panel", 1000 * gap_m)
            return SENSOR_SILENT
        return (
            f"no contact within {reach_m * 100:.1f} cm: the button is not where it looked, or "
            "the finger sensor failed; try again facing it"
        )

    def _push(self) -> tuple[float, float]:
        """The push after the first touch: its speed (m/s) and how far it may go (m), leaving
        room for what the servos do on their own if the host stalls."""
        push_mps = min(self.cfg.push_speed_mps, self.cfg.press_speed_mps)
        return push_mps, self.cfg.press_travel_m - push_mps * self.coast_s()

    def coast_s(self) -> float:
        """How long the servos go on by themselves when the host stops (their watchdog)."""
        return self.io.control.arm.capabilities.coast_s

    async def _hold(self) -> None:
        """Keep the press for ``hold_s``: STOP, cancel, a frozen sensor and a lost camera end it,
        and so does a force that falls out of the press window (the finger slipped or the sensor
        died); the control loop backs off above ``task.max_force_n``."""
        frozen = FrozenReading()
        weak = HoldForceCheck(self.cfg.press_force_n)
        hold_until = self.io.clock.now() + self.hold_s
        while self.io.clock.now() < hold_until:
            await self.io.clock.sleep(POLL_S / 2)
            self._check_stop_or_cancel()
            self._camera_delivering()
            reading = self._note_force()
            if reading is not None and frozen.update(reading.force):
                raise TaskAbort(
                    "the finger sensor reading is frozen: check the sensor and its cable"
                )
            if weak.update(self._force_n(reading), self.io.clock.now()):
                raise TaskAbort(
                    f"the force fell below {self.cfg.press_force_n:.0f} N while holding: the "
                    "finger slipped or its sensor failed; tap the button again"
                )

    def _note_force(self) -> ContactReading | None:
        reading = self.io.contacts.latest()
        self._peak_force_n = max(self._peak_force_n, self._force_n(reading))
        return reading

    async def _retracting(self, home: bool) -> None:
        self._enter("retracting")
        back_m = self.cfg.standoff_m
        self.io.control.guarded_move(
            -self.io.control.finger_axis_cam, self.cfg.press_speed_mps * 3, back_m
        )
        await self._wait_move(RETRACT_TIMEOUT_S)
        if home and self._start_q is not None:
            await self._move_to_start()

    async def _move_to_start(self) -> None:
        """Straight finger line back to where the user left it."""
        joints = self.io.joints.latest()
        if joints is None or self._start_q is None:
            return
        here = self.io.model.forward(joints.positions_rad, "camera")
        start = self.io.model.forward(self._start_q, "finger")[:3, 3]
        now_finger = self.io.model.forward(joints.positions_rad, "finger")[:3, 3]
        delta_base = start - now_finger
        distance = float(np.linalg.norm(delta_base))
        if distance < 0.005:
            return
        direction_cam = here[:3, :3].T @ (delta_base / distance)
        self.io.control.guarded_move(direction_cam, EXPLORE_SPEED_MPS * 2, distance)
        await self._wait_move(RETRACT_TIMEOUT_S)

    async def _safe_retract(self) -> None:
        """After an abort: back off along the finger axis; never raise."""
        try:
            if self.io.control.mode in ("fault", "stopped", "backoff"):
                return
            joints = self.io.joints.latest()
            if joints is None or self._start_q is None:
                self.io.control.hold()
                return
            await self._retracting(home=True)
            self.io.control.hold()
        except (TaskAbort, TaskStopped, MotionRefusedError):
            pass  # the arm halted itself meanwhile: nothing more to move
        except Exception:
            log.exception("retract after abort failed")
            self.io.control.stop()

    async def _wait_move(self, timeout_s: float) -> None:
        deadline = self.io.clock.now() + timeout_s
        await self.io.clock.sleep(2 * POLL_S)
        while True:
            await self.io.clock.sleep(POLL_S)
            self._check_halted()
            status = self._control_status()
            if status is not None and status.mode == "guarded" and status.move_done:
                return
            if self.io.clock.now() > deadline:
                self.io.control.hold()
                return

    # conditions ----------------------------------------------------------------------------

    def _pressed(self) -> bool:
        reading = self.io.contacts.latest()
        return self._force_n(reading) >= self.cfg.press_force_n

    def sonar_gap_m(self, max_age_s: float = SONAR_MAX_AGE_S) -> float | None:
        """Finger-to-panel distance along the panel normal by the sonar, if it has readings
        (the median of at least ``SONAR_MIN_READINGS`` of the last ``max_age_s``)."""
        if self.io.ranges is None:
            return None
        range_m = self.io.ranges.median_m(self.io.clock.now(), max_age_s, SONAR_MIN_READINGS)
        return None if range_m is None else self._gap_at_range(range_m)

    def _gap_at_range(self, range_m: float) -> float | None:
        """The finger-to-panel gap a sonar range means, on the plane the vision fits."""
        target = self.io.vision.target_cam.latest()
        if target is None:
            return None
        mounts = self.io.model.mounts
        to_camera = invert(mounts["camera"])
        sonar = (to_camera @ mounts["sonar"])[:3, 3]
        finger = (to_camera @ mounts["finger"])[:3, 3]
        normal = np.asarray(target.normal_cam, dtype=float)
        normal /= np.linalg.norm(normal)
        # The sonar reads its own perpendicular distance to the plane (nearest echo in its cone).
        return float(range_m + normal @ (finger - sonar))

    def _touching(self) -> bool:
        """The sensor's contact flag, or a light touch it feels below the flag's threshold."""
        reading = self.io.contacts.latest()
        if reading is None:
            return False
        self._light.update(reading.stamp_s, self._force_n(reading))
        return reading.contact or self._light.felt

    def _force_n(self, reading: ContactReading | None) -> float:
        return 0.0 if reading is None else reading_force_n(reading, self.cfg.max_force_n)

    def _vision_ready(self) -> bool:
        ready = self.io.vision.readiness()
        return ready.map_good and ready.scale_converged and self._target_fresh()

    def _map_quality(self) -> str | None:
        pose = self.io.vision.camera_pose.latest()
        return None if pose is None else pose.quality

    def _map_good(self) -> bool:
        return self._map_quality() == "good"

    def _sonar_silent(self) -> bool:
        """No usable sonar reading for ``SONAR_SILENT_S``: the scale cannot converge."""
        if self.io.ranges is None:
            return False
        return self.io.ranges.median_m(self.io.clock.now(), SONAR_SILENT_S, 1) is None

    def _explore_speed_mps(self) -> float:
        """The exploratory motion's speed: at most ``EXPLORE_STEP_M`` between PTAM's frames."""
        fps = self.io.vision.pose_rate.fps(self.io.clock.now())
        if fps is None:
            return EXPLORE_SPEED_MPS
        return max(MIN_EXPLORE_SPEED_MPS, min(EXPLORE_SPEED_MPS, EXPLORE_STEP_M * fps))

    def _target_fresh(self) -> bool:
        target = self.io.vision.target_cam.latest()
        max_age_s = self.io.vision.target_max_age_s()
        return target is not None and self.io.clock.now() - target.stamp_s < max_age_s

    def _mapping_failure(self, frames: int, elapsed_s: float) -> str:
        """Why the mapping gave up, in words that say what to do about it."""
        fps = frames / elapsed_s if elapsed_s > 0 else 0.0
        ready = self.io.vision.readiness()
        if fps < SLOW_VISION_FPS:
            return (
                f"could not build a 3D view of the panel: the computer is too slow ({fps:.0f} "
                "frames/s); close other programs and try again"
            )
        if ready.map_good and not ready.scale_converged:
            if self._sonar_silent():
                return (
                    "could not measure the distance to the panel: no echo from it; check that "
                    "nothing covers the sensor and try again"
                )
            return (
                f"could not measure the distance to the panel ({ready.scale_samples} sonar "
                "readings fit): keep the panel in view and try again"
            )
        if ready.map_good and not self._target_fresh():
            return (
                "lost sight of the button while measuring the wall: keep it in view and tap "
                "it again"
            )
        return (
            "could not build a 3D view of the panel: move the arm so the button is in the "
            "middle, 20–50 cm away, and try again"
        )

    def _check_stop_or_cancel(self) -> None:
        self._check_halted()
        if self._cancel_reason is not None:
            raise TaskAbort(self._cancel_reason)

    def _check_halted(self) -> None:
        """Raise when the arm stopped moving for the task: STOP, a back-off or a fault."""
        if self.io.control.stopped_underneath:
            raise TaskStopped
        backoff = self.io.control.backoff_reason
        if self.io.control.mode == "backoff":
            raise TaskAbort(f"{backoff}: {BACKED_OFF}", retract=False)
        if self.io.control.mode == "fault":
            fault = self.io.control.fault
            raise TaskAbort(f"the arm stopped: {fault}; {ARM_STOPPED_NEXT_STEP}", retract=False)

    def _camera_delivering(self) -> bool:
        """False while no new frame comes; aborts once that lasted ``task.lost_timeout_s``."""
        now = self.io.clock.now()
        frame = self.io.frames.latest()
        if frame is not None and now - frame.stamp_s <= FROZEN_CAMERA_S:
            return True
        self._lost_since_s = self._lost_since_s or now
        if now - self._lost_since_s > self.cfg.lost_timeout_s:
            raise TaskAbort(CAMERA_STOPPED)
        return False

    def _check_common(self, allow_lost: bool) -> None:
        self._check_stop_or_cancel()
        if not self._camera_delivering():
            return
        now = self.io.clock.now()
        ready = self.io.vision.readiness()
        lost = not ready.tracking or (not allow_lost and ready.map_lost)
        if lost:
            self._lost_since_s = self._lost_since_s or now
            if now - self._lost_since_s > self.cfg.lost_timeout_s:
                raise TaskAbort(LOST_SIGHT)
        else:
            self._lost_since_s = None

    def _control_status(self) -> ControlStatus | None:
        return self.io.control.status.latest()

    def _check_reach(self) -> None:
        """Refuse a button the arm cannot press before approaching it."""
        target = self.io.vision.target_cam.latest()
        joints = self.io.joints.latest()
        if target is None or joints is None:
            return
        refuse = press_pose_reason(self.io.model, self.io.config, joints.positions_rad, target)
        if refuse is not None:
            raise TaskAbort(refuse)


def press_pose_reason(
    model: ArmModel, config: Config, q: np.ndarray, target: TargetEstimate
) -> str | None:
    """None when the finger can reach the standoff and the button, else why not."""
    cam = model.forward(q, "camera")
    point = cam[:3, :3] @ np.asarray(target.position_cam_m) + cam[:3, 3]
    normal = cam[:3, :3] @ np.asarray(target.normal_cam)
    normal /= np.linalg.norm(normal)
    margin = config.robot.joint_margin_rad
    for offset in (config.task.standoff_m, 0.0):
        pose = solve_press_pose(model, q, point + offset * normal, -normal, margin)
        if not pose.reachable:
            return f"{pose.reason}: {REACH_NEXT_STEP}"
        q = pose.q
    if not math.isfinite(float(np.linalg.norm(point))):
        return (
            "the button's position is not known: keep it in view, 20–50 cm away, and tap it again"
        )
    return None


def rough_reach_reason(
    model: ArmModel, config: Config, q: np.ndarray, pixel: tuple[float, float], range_m: float
) -> str | None:
    """Before any motion: with the sonar range as depth, is the touched point clearly too far?

    Only a clear miss (several centimetres) refuses; the map-based check after mapping decides
    the close cases.
    """
    cam = config.camera_model
    ray = np.array([(pixel[0] - cam.cx) / cam.fx, (pixel[1] - cam.cy) / cam.fy, 1.0])
    sonar_in_cam = np.linalg.inv(model.mounts["camera"]) @ model.mounts["sonar"]
    depth_m = range_m + float(sonar_in_cam[2, 3])
    pose = model.forward(q, "camera")
    point = pose[:3, :3] @ (ray * depth_m) + pose[:3, 3]
    normal = -pose[:3, 2]
    goal = point + config.task.standoff_m * normal
    solved = solve_press_pose(model, q, goal, -normal, config.robot.joint_margin_rad)
    if solved.position_error_m > 0.03:
        return f"{solved.reason}: {REACH_NEXT_STEP}"
    return None
