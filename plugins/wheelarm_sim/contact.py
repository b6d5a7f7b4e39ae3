"""Finger tip spring contact with the panel, button actuation, and the ground-truth contact log."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from wheelarm_sim.scene import Button, Scene
from wheelarm_sim.sim_config import SimConfig

COLLISION_CLEARANCE_M = 0.01  # camera/flange body closer than this to the wall is a collision
FINGER_OVERTRAVEL_M = 0.005  # finger deeper than the button travel plus this is a collision
RELEASE_FRACTION = 0.5  # a pressed button releases below this fraction of its actuation force
ACTUATION_TRAVEL_FRACTION = 0.6  # a button actuates at this fraction of its travel
# A contact episode starts above this force and ends below the lower one, so that a finger
# resting on a surface through servo jitter is one contact, not many.
CONTACT_START_N = 0.05
CONTACT_END_N = 0.02


@dataclass(frozen=True)
class Touch:
    """The finger tip against the panel at one instant."""

    force_n: float
    button: Button | None  # the cap touched, None for plate or wall (or no contact)
    surface: str  # "none", "cap", "plate", "wall"
    depth_m: float  # finger penetration past the touched surface's rest position
    uv_m: tuple[float, float]
    surface_height_m: float = 0.0  # rest height (wall frame n) of the touched surface


@dataclass
class Press:
    """One push above the actuation force; ``button`` None when it landed off every cap."""

    button: int | None
    label: str | None
    offset_m: float
    peak_force_n: float
    time_s: float
    nearest_button: int
    registered: bool
    duration_s: float = 0.0  # time above the actuation force, up to the last drop below it
    above_since_s: float | None = None  # when the force last rose above actuation, if still

    def held_s(self, now_s: float) -> float:
        """Time above the actuation force so far (s)."""
        if self.above_since_s is None:
            return self.duration_s
        return self.duration_s + max(0.0, now_s - self.above_since_s)

    def as_dict(self, now_s: float) -> dict[str, object]:
        return {
            "button": self.button,
            "label": self.label,
            "offset_m": self.offset_m,
            "peak_force_n": self.peak_force_n,
            "time_s": self.time_s,
            "duration_s": self.held_s(now_s),
            "nearest_button": self.nearest_button,
            "registered": self.registered,
        }


@dataclass
class Contact:
    """One finger contact episode with any surface; the point is where the peak force was."""

    point_base_m: tuple[float, float, float]
    surface: str
    peak_force_n: float
    time_s: float
    end_s: float | None = None

    def as_dict(self, now_s: float) -> dict[str, object]:
        end_s = now_s if self.end_s is None else self.end_s
        return {
            "point_base_m": list(self.point_base_m),
            "surface": self.surface,
            "peak_force_n": self.peak_force_n,
            "time_s": self.time_s,
            "duration_s": max(0.0, end_s - self.time_s),
        }


@dataclass
class ContactLog:
    presses: list[Press] = field(default_factory=list)
    contacts: list[Contact] = field(default_factory=list)
    collisions: list[dict[str, object]] = field(default_factory=list)
    max_force_n: float = 0.0
    max_depth_m: float = 0.0  # deepest the finger tip went past the rest of what it touched


class ContactModel:
    """Series springs: the finger (``contact_stiffness_npm``) and, on a cap, the button spring.

    A cap moves in until its travel bottoms out; the button actuates at its actuation force and
    releases below half of it, so one push is one press.
    """

    def __init__(self, scene: Scene, sim: SimConfig) -> None:
        self.scene = scene
        self.k_finger = sim.contact_stiffness_npm
        self.travel_m = sim.button_travel_m
        self.actuation_n = sim.button_actuation_n
        self.k_button = self.actuation_n / (ACTUATION_TRAVEL_FRACTION * self.travel_m)
        self.log = ContactLog()
        self._episode: Press | None = None
        self._contact: Contact | None = None
        self._finger_collision = False
        self._body_collision = False

    def touch(self, fingertip_base: np.ndarray) -> Touch:
        return self.touch_wall(self.scene.to_wall(fingertip_base))

    def touch_wall(self, fingertip_wall: np.ndarray) -> Touch:
        """The touch for a finger tip given in wall coordinates (u, v, height)."""
        u, v, height = (float(c) for c in fingertip_wall)
        plate = self.scene.plate_thickness_m
        button = self.scene.button_at(u, v) if self.scene.inside_plate(u, v) else None
        if button is not None:
            depth = plate + self.scene.cap_height_m - height
            top = plate + self.scene.cap_height_m
            if depth <= 0:
                return Touch(0.0, None, "none", depth, (u, v), top)
            k_series = self.k_finger * self.k_button / (self.k_finger + self.k_button)
            force = k_series * depth
            if force / self.k_button > self.travel_m:
                force = self.k_finger * (depth - self.travel_m)
            return Touch(force, button, "cap", depth, (u, v), top)
        surface_height, surface = (
            (plate, "plate")
            if self.scene.inside_plate(u, v)
            else (0.0, self.scene.wall_surface(u, v))
        )
        depth = surface_height - height
        if depth <= 0:
            return Touch(0.0, None, "none", depth, (u, v), surface_height)
        return Touch(self.k_finger * depth, None, surface, depth, (u, v), surface_height)

    def update(self, touch: Touch, body_clearance_m: float, time_s: float) -> None:
        """Advance the press/collision bookkeeping by one physics step."""
        log = self.log
        log.max_force_n = max(log.max_force_n, touch.force_n)
        log.max_depth_m = max(log.max_depth_m, touch.depth_m)
        self._log_contact(touch, time_s)
        self._log_press(touch, time_s)
        self._log_collisions(touch, body_clearance_m, time_s)

    def _log_contact(self, touch: Touch, time_s: float) -> None:
        episode = self._contact
        if episode is None:
            if touch.force_n > CONTACT_START_N:
                self._contact = Contact(
                    self._surface_point_base(touch), touch.surface, touch.force_n, time_s
                )
                self.log.contacts.append(self._contact)
            return
        if touch.force_n > episode.peak_force_n:
            episode.peak_force_n = touch.force_n
            episode.point_base_m = self._surface_point_base(touch)
            episode.surface = touch.surface
        if touch.force_n < CONTACT_END_N:
            episode.end_s = time_s
            self._contact = None

    def _surface_point_base(self, touch: Touch) -> tuple[float, float, float]:
        point = self.scene.to_base(np.array([*touch.uv_m, touch.surface_height_m]))
        return (float(point[0]), float(point[1]), float(point[2]))

    def _log_press(self, touch: Touch, time_s: float) -> None:
        log = self.log
        if not self.scene.buttons:
            return  # nothing to press: a door's knocks are contacts only
        if self._episode is None and touch.force_n > self.actuation_n:
            nearest, dist = self.scene.nearest_button(*touch.uv_m)
            on_cap = touch.button is not None
            self._episode = Press(
                button=touch.button.id if touch.button is not None else None,
                label=touch.button.label if touch.button is not None else None,
                offset_m=dist,
                peak_force_n=touch.force_n,
                time_s=time_s,
                nearest_button=nearest.id,
                registered=on_cap,
                above_since_s=time_s,
            )
            log.presses.append(self._episode)
        elif self._episode is not None:
            episode = self._episode
            episode.peak_force_n = max(episode.peak_force_n, touch.force_n)
            above = touch.force_n > self.actuation_n
            if above and episode.above_since_s is None:
                episode.above_since_s = time_s
            elif not above and episode.above_since_s is not None:
                episode.duration_s += time_s - episode.above_since_s
                episode.above_since_s = None
            if touch.force_n < RELEASE_FRACTION * self.actuation_n:
                self._episode = None

    def _log_collisions(self, touch: Touch, body_clearance_m: float, time_s: float) -> None:
        log = self.log
        too_deep = touch.depth_m > self.travel_m + FINGER_OVERTRAVEL_M
        if too_deep and not self._finger_collision:
            log.collisions.append(
                {
                    "time_s": time_s,
                    "kind": "finger",
                    "detail": f"finger tip {touch.depth_m * 1000:.1f} mm into the {touch.surface}",
                    "depth_m": touch.depth_m,
                }
            )
        self._finger_collision = too_deep
        body_hit = body_clearance_m < COLLISION_CLEARANCE_M
        if body_hit and not self._body_collision:
            log.collisions.append(
                {
                    "time_s": time_s,
                    "kind": "body",
                    "detail": f"camera/flange body {body_clearance_m * 1000:.1f} mm from the wall",
                    "clearance_m": body_clearance_m,
                }
            )
        self._body_collision = body_hit

    @property
    def pressing(self) -> bool:
        return self._episode is not None
