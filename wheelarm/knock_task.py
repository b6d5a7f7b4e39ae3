"""The knock task: force-guarded taps at a touched point of a flat surface, no button needed.

States: ``selecting`` → ``approaching`` (a straight finger line to ``task.standoff_m`` in front
of the touched point, which the sonar's range puts on the ray through the touched pixel) →
``knocking`` (each knock a guarded stroke along the finger axis until the contact force reaches
the knock force, then back ``KNOCK_BACK_M``) → ``retracting`` → ``done``. Like the door knock of
the paper it is a low-accuracy task: no button is tracked and the vision is not needed, but STOP,
cancel, the force limit, a frozen or silent finger sensor and a lost camera end it as they end a
press (the rules and the retract are the press task's own).
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np

from wheelarm.geometry import invert
from wheelarm.task import (
    POLL_S,
    SLOW_BEFORE_SURFACE_M,
    SONAR_MIN_READINGS,
    FrozenReading,
    PressTask,
    TaskAbort,
    TaskInputs,
    TaskState,
)

log = logging.getLogger(__name__)

KNOCK_FORCE_N = 1.5  # a knock ends at this contact force (or the press force, when lower)
KNOCK_BACK_M = 0.015  # between two knocks the finger backs off this far from where it stopped
MOVE_SPEED_MPS = 0.05  # the finger's line to the point in front of the knock
MOVE_TIMEOUT_S = 15.0
KNOCK_TIMEOUT_S = 10.0  # one knock's stroke, which is at most a few centimetres long (s)
SONAR_WAIT_S = 1.0  # at the standoff, how long to wait for fresh sonar readings of the gap
LATE_TOUCH_S = 0.2  # a touch just as the stroke ends still extends it (a control cycle later)


class KnockTask(PressTask):
    """Knock ``knocks`` times where pixel ``pixel`` looks at the surface ``range_m`` away."""

    def __init__(
        self,
        inputs: TaskInputs,
        on_state: Callable[[TaskState], None],
        pixel: tuple[float, float],
        range_m: float,
        knocks: int,
    ) -> None:
        super().__init__(inputs, on_state)
        self.pixel = pixel
        self.range_m = range_m
        self.knocks = knocks
        self.knocked = 0
        self._knock_force_n = min(KNOCK_FORCE_N, self.cfg.press_force_n)

    async def _steps(self) -> None:
        await self._to_the_point()
        await self._knocking()
        await self._retracting(home=True)

    # states --------------------------------------------------------------------------------

    async def _to_the_point(self) -> None:
        """A straight finger line to the standoff in front of the touched point."""
        self._enter("approaching")
        goal_cam = self._point_cam() - self.cfg.standoff_m * self.io.control.finger_axis_cam
        delta_cam = goal_cam - self._mount_in_camera("finger")
        distance_m = float(np.linalg.norm(delta_cam))
        if distance_m < 1e-3:
            return
        self.io.control.guarded_move(delta_cam / distance_m, MOVE_SPEED_MPS, distance_m)
        if not await self._move_ends(MOVE_TIMEOUT_S):
            raise TaskAbort(
                "could not get the finger in front of that spot in time: point the camera "
                "straight at it, 20–50 cm away, and try again"
            )

    async def _knocking(self) -> None:
        self._enter("knocking")
        gap_m = await self._gap_by_sonar_m()
        while self.knocked < self.knocks:
            gap_m = await self._knock(gap_m)
            self.knocked += 1
            log.info("knock %d of %d", self.knocked, self.knocks)
            axis = self.io.control.finger_axis_cam
            self.io.control.guarded_move(-axis, self.cfg.press_speed_mps * 3, KNOCK_BACK_M)
            await self._move_ends(MOVE_TIMEOUT_S)

    async def _knock(self, gap_m: float) -> float:
        """One tap from ``gap_m`` in front of the surface; returns the gap once backed off."""
        if self._touching():
            raise TaskAbort(
                "the finger sensor reports contact although nothing touches it: "
                "check the sensor and its cable",
                retract=False,
            )
        # As in the press: a silent sensor's search ends task.contact_search_m past where the
        # sonar put the surface, and both it and the push leave room for the servos' coast.
        push_mps = min(self.cfg.push_speed_mps, self.cfg.press_speed_mps)
        travel_m = self.cfg.press_travel_m - push_mps * self.coast_s()
        reach_m = gap_m + min(self.cfg.contact_search_m, travel_m)
        self.io.control.guarded_move(
            None,
            self.cfg.press_speed_mps,
            reach_m,
            self._knocked,
            touched=self._touching,
            after_touch_m=travel_m,
            pushes=True,
            after_touch_speed_mps=push_mps,
            slow_from_m=max(0.0, gap_m - SLOW_BEFORE_SURFACE_M),
        )
        await self.io.clock.sleep(2 * POLL_S)
        frozen = FrozenReading()
        deadline_s = self.io.clock.now() + KNOCK_TIMEOUT_S
        done_since_s: float | None = None
        while True:
            await self.io.clock.sleep(POLL_S / 2)
            self._check_live(frozen)
            status = self._control_status()
            if self.io.clock.now() > deadline_s:
                raise TaskAbort(
                    "the knock took too long: the arm did not move as asked; check that nothing "
                    "holds the arm back, then try again"
                )
            if status is None or status.mode != "guarded" or status.travelled_m is None:
                continue
            touched_at_m = status.touched_at_m
            if status.guard_triggered and touched_at_m is not None:
                return KNOCK_BACK_M - (status.travelled_m - touched_at_m)
            if status.guard_triggered:
                return KNOCK_BACK_M  # the force came before the contact flag: a hard surface
            if status.move_done and touched_at_m is not None:
                raise TaskAbort(
                    f"the surface gave way: {self._knock_force_n:.1f} N not reached "
                    f"{travel_m * 1000:.0f} mm after touching it; knock on something firm, "
                    "such as a door"
                )
            if status.move_done and done_since_s is None:
                done_since_s = self.io.clock.now()
            late_touch = self._touching() and self.io.clock.now() - (done_since_s or 0.0) < (
                LATE_TOUCH_S
            )
            if status.move_done and not late_touch:
                raise TaskAbort(
                    f"no contact within {reach_m * 100:.1f} cm: the surface is further than it "
                    "looked, or the finger sensor failed; try again facing it"
                )

    # pieces --------------------------------------------------------------------------------

    def _knocked(self) -> bool:
        return self._force_n(self.io.contacts.latest()) >= self._knock_force_n

    def _check_live(self, frozen: FrozenReading) -> None:
        """STOP, cancel, a lost camera, a frozen finger sensor: each ends the knocking."""
        self._check_stop_or_cancel()
        self._camera_delivering()
        reading = self._note_force()
        if reading is not None and frozen.update(reading.force):
            raise TaskAbort("the finger sensor reading is frozen: check the sensor and its cable")

    async def _move_ends(self, timeout_s: float) -> bool:
        """Wait for the guarded move to end, checking what ``_check_live`` checks; False when
        it did not end in time (the arm then holds)."""
        await self.io.clock.sleep(2 * POLL_S)
        deadline_s = self.io.clock.now() + timeout_s
        frozen = FrozenReading()
        while True:
            await self.io.clock.sleep(POLL_S)
            self._check_live(frozen)
            status = self._control_status()
            if status is not None and status.mode == "guarded" and status.move_done:
                return True
            if self.io.clock.now() > deadline_s:
                self.io.control.hold()
                return False

    def _mount_in_camera(self, frame: str) -> np.ndarray:
        mounts = self.io.model.mounts
        return (invert(mounts["camera"]) @ mounts[frame])[:3, 3]

    def _point_cam(self) -> np.ndarray:
        """The touched point: on the ray through the pixel, as deep as the sonar's surface."""
        cam = self.io.config.camera_model
        ray = np.array([(self.pixel[0] - cam.cx) / cam.fx, (self.pixel[1] - cam.cy) / cam.fy, 1.0])
        return ray * (self.range_m + float(self._mount_in_camera("sonar")[2]))

    async def _gap_by_sonar_m(self) -> float:
        """The finger-to-surface gap along its axis by fresh sonar readings at the standoff,
        else the standoff the line was aimed at."""
        ranges = self.io.ranges
        if ranges is None:
            return self.cfg.standoff_m
        arrived_s = self.io.clock.now()
        while self.io.clock.now() - arrived_s < SONAR_WAIT_S:
            await self.io.clock.sleep(POLL_S)
            self._check_stop_or_cancel()
            now_s = self.io.clock.now()
            range_m = ranges.median_m(now_s, now_s - arrived_s, SONAR_MIN_READINGS)
            if range_m is not None:
                ahead_m = self._mount_in_camera("finger")[2] - self._mount_in_camera("sonar")[2]
                return float(range_m - ahead_m)
        return self.cfg.standoff_m
