"""Resolved-rate motion: a Cartesian twist to joint velocities, within every safety limit.

``ResolvedRate.solve`` runs once per control cycle. It turns a :class:`Twist` of the camera or
of the finger tip (axes: camera or base) into joint velocities by a damped least-squares
inverse of the *task* Jacobian, then applies, in order:

1. halts: arm unpowered, newest command older than its timeout;
2. singularity: condition number κ = σ_max/σ_min of the task Jacobian that is inverted; above
   ``control.singularity_slowdown`` the command is slowed linearly, to 10 % just before
   ``control.singularity_halt`` and to a halt at it, while it moves towards the singularity
   (κ would grow along it);
   moving away is never slowed, so the arm can always back out;
3. joint velocity limits, joint position margins (``robot.joint_margin_rad``: no joint moves
   further into its margin, and each slows so it can stop at the margin within its acceleration
   limit), and the finger tip speed limit (``robot.max_tip_speed_mps``, less a headroom for
   model error);
4. joint acceleration limits;
5. contact: with ``blocked_axis_cam`` (the finger axis while the sensor senses contact), the
   twist's finger tip velocity component along it is removed before the inversion (the rest of
   the twist is kept, so the arm does not wander sideways), a previous command moving into the
   touch is dropped instead of blended out (the caller halts the servos), and whatever the
   blending leaves along the axis is removed by the smallest joint velocity change: nothing
   moves further into the touch, while moving away or sideways stays possible.

Every limit in 3 scales the *whole* joint velocity vector by one factor, so the Cartesian
direction is kept. The acceleration limit moves the previous command along the straight line to
the new one, which keeps the direction too when starting, stopping or changing speed.

Task choice for a 5-joint arm: a full 6-D twist is not achievable, and the direction the arm
cannot choose is the roll about the camera's optical axis (at the home pose no joint produces
it at all). So the task is 5-D: the linear velocity of the chosen point and the two pointing
rates ω_x, ω_y (camera axes); ω_z is dropped, never fitted in a least-squares compromise that
would cost position accuracy. The point matters because the free roll moves every point off the
optical axis: the guarded press and PBVS command the finger tip, which then moves exactly as
asked; jogging commands the camera. The angular rows are weighted by a characteristic length
(``control.angular_weight_m``) so that σ and κ do not depend on the choice of units. An arm with
6 or more joints gets the full 6-D task; one with fewer than 5 gets the least-squares solution.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from wheelarm.config import Config, ControlConfig, RobotConfig
from wheelarm.geometry import skew
from wheelarm.kinematics import ArmModel

MotionStatus = Literal[
    "ok",
    "decelerate_singularity",
    "halt_singularity",
    "joint_bound",
    "stale_command",
    "unpowered",
    "contact",
    "slow_vision",
    "waiting_for_vision",
]
Limit = Literal[
    "none", "singularity", "joint_speed", "joint_margin", "tip_speed", "accel", "contact", "halt"
]
Point = Literal["camera", "finger"]
Axes = Literal["camera", "base"]

_PROBE_STEP_RAD = 1e-3  # joint-space step used to see whether κ grows along a command
_TINY = 1e-12
# Speed fraction left just before the halt threshold: slowing all the way to zero would only
# approach the threshold asymptotically and never halt.
_SINGULARITY_CRAWL = 0.1


@dataclass(frozen=True)
class Twist:
    """Wanted velocity of a tool point: linear (m/s) and angular (rad/s), both in ``axes``."""

    linear_mps: np.ndarray
    angular_rps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    axes: Axes = "camera"
    point: Point = "camera"

    @staticmethod
    def zero(point: Point = "camera") -> Twist:
        return Twist(np.zeros(3), np.zeros(3), "camera", point)


@dataclass(frozen=True)
class ServoResult:
    """One cycle's joint command and why it is what it is."""

    qdot_rps: np.ndarray
    status: MotionStatus
    condition: float  # κ of the task Jacobian (inf when not computed: halted before)
    scale: float  # fraction of the requested twist executed by the limits of step 3 (0..1)
    limited_by: Limit
    tip_speed_mps: float  # nominal finger tip speed of ``qdot_rps``
    camera_pose: np.ndarray | None  # nominal base → camera pose at the measured joints


class ResolvedRate:
    """Stateful limiter (it remembers the previous command for the acceleration limit)."""

    def __init__(self, model: ArmModel, robot: RobotConfig, control: ControlConfig) -> None:
        self.model = model
        self.control = control
        self.margin_rad = robot.joint_margin_rad
        self.tip_speed_limit_mps = robot.max_tip_speed_mps * (1.0 - control.speed_headroom)
        n = model.n
        self._rows = np.arange(6) if n >= 6 else np.array([0, 1, 2, 3, 4])
        weights = np.ones(len(self._rows))
        weights[3:] = control.angular_weight_m
        self._weights = weights
        cam_to_finger = np.linalg.inv(model.mounts["camera"]) @ model.mounts["finger"]
        self.finger_in_camera_m = cam_to_finger[:3, 3].copy()
        self.finger_axis_in_camera = cam_to_finger[:3, 2].copy()
        self._finger_m = self.finger_in_camera_m
        self._finger_skew = skew(self.finger_in_camera_m)
        self._prev = np.zeros(n)

    @classmethod
    def from_config(cls, config: Config, model: ArmModel | None = None) -> ResolvedRate:
        return cls(model or ArmModel.from_config(config.robot), config.robot, config.control)

    @property
    def last_qdot(self) -> np.ndarray:
        """The command returned by the previous cycle (what the arm is doing now)."""
        return self._prev.copy()

    def reset(self, qdot_rps: np.ndarray | None = None) -> None:
        """Forget the previous command (after a halt the arm is at rest)."""
        self._prev = np.zeros(self.model.n) if qdot_rps is None else np.array(qdot_rps, float)

    def halt(
        self, status: MotionStatus, q: np.ndarray | None = None, condition: float = np.inf
    ) -> ServoResult:
        """Zero velocity at once, bypassing the acceleration limit: a halt is a halt."""
        self._prev = np.zeros(self.model.n)
        pose = None if q is None else self.model.forward(q, "camera")
        return ServoResult(np.zeros(self.model.n), status, condition, 0.0, "halt", 0.0, pose)

    def tip_jacobian(self, jac_cam: np.ndarray) -> np.ndarray:
        """3×n linear Jacobian of the finger tip, camera axes, from the camera Jacobian."""
        return jac_cam[:3] - self._finger_skew @ jac_cam[3:]

    def solve(
        self,
        q: np.ndarray,
        twist: Twist,
        dt_s: float,
        command_age_s: float = 0.0,
        timeout_s: float | None = None,
        powered: bool = True,
        blocked_axis_cam: np.ndarray | None = None,
    ) -> ServoResult:
        """Joint velocities for ``twist`` at joints ``q`` for the next ``dt_s`` seconds."""
        q = np.asarray(q, dtype=float)
        if not powered:
            return self.halt("unpowered", q)
        limit_s = self.control.command_timeout_s if timeout_s is None else timeout_s
        if not command_age_s <= limit_s:  # also catches NaN ages
            return self.halt("stale_command", q)

        pose, jac_cam = self.model.pose_and_jacobian(q, "camera")
        linear, angular = _in_camera_axes(twist, pose)
        contact = False  # whether the contact took anything away from this command
        if blocked_axis_cam is not None:
            axis = np.asarray(blocked_axis_cam, dtype=float)
            tip = linear if twist.point == "finger" else linear + np.cross(angular, self._finger_m)
            into = float(axis @ tip)
            if into > 0.0:
                linear = linear - into * axis
                contact = True
            if float(axis @ (self.tip_jacobian(jac_cam) @ self._prev)) > 0.0:
                self._prev = np.zeros(self.model.n)
                contact = True
        task_jac = self._task_jacobian(jac_cam, twist.point)
        task = np.concatenate([linear, angular])[self._rows] * self._weights
        if not np.all(np.isfinite(task)) or not np.all(np.isfinite(q)):
            return self.halt("stale_command", q)  # no usable command is no command
        u, sv, vt = np.linalg.svd(task_jac, full_matrices=False)
        condition = _condition(sv)
        if sv[0] < _TINY:
            return self.halt("halt_singularity", q)
        qdot = vt.T @ ((sv / (sv**2 + self._damping_sq(sv))) * (u.T @ task))

        status: MotionStatus = "ok"
        limited_by: Limit = "none"
        scale_sing = 1.0
        speed = float(np.linalg.norm(qdot))
        if condition > self.control.singularity_slowdown and speed > _TINY:
            probe = q + qdot * (_PROBE_STEP_RAD / speed)
            approaching = self._condition_at(probe, twist.point) > condition
            if approaching:
                if condition >= self.control.singularity_halt:
                    return self.halt("halt_singularity", q, condition)
                span = self.control.singularity_halt - self.control.singularity_slowdown
                beyond = (condition - self.control.singularity_slowdown) / span
                scale_sing = 1.0 - (1.0 - _SINGULARITY_CRAWL) * beyond
                status, limited_by = "decelerate_singularity", "singularity"

        tip_jac = self.tip_jacobian(jac_cam)
        limits: list[tuple[Limit, float]] = [
            ("singularity", scale_sing),
            ("joint_speed", _fit(np.abs(qdot), self.model.max_speed)),
            ("joint_margin", _fit_margin(qdot, self._margin_speeds(q, dt_s))),
            ("tip_speed", self._fit_tip(tip_jac, qdot)),
        ]
        binding, scale = min(limits, key=lambda item: item[1])
        if scale < 1.0:
            limited_by = binding
            if binding == "joint_margin":
                status = "joint_bound"
        wanted = qdot * scale

        step = self._accel_fraction(wanted, dt_s)
        out = self._prev + step * (wanted - self._prev)
        if step < 1.0 and limited_by == "none":
            limited_by = "accel"
        # The blend towards the new command may still press a joint into its margin (the margin
        # shrank since the previous cycle) or exceed the tip speed under the new Jacobian.
        recheck = min(_fit_margin(out, self._margin_speeds(q, dt_s)), self._fit_tip(tip_jac, out))
        if recheck < 1.0:
            out = out * recheck
        if blocked_axis_cam is not None:
            toward = np.asarray(blocked_axis_cam, dtype=float) @ tip_jac
            residual = float(toward @ out)
            norm_sq = float(toward @ toward)
            if residual > 0.0 and norm_sq > _TINY:
                out = out - (residual / norm_sq) * toward
        if contact:
            status, limited_by = "contact", "contact"
        self._prev = out
        tip_speed = float(np.linalg.norm(tip_jac @ out))
        return ServoResult(out, status, condition, float(scale), limited_by, tip_speed, pose)

    def condition_at(self, q: np.ndarray, point: Point = "camera") -> float:
        """κ of the task Jacobian at ``q`` (what the singularity thresholds compare with)."""
        return self._condition_at(np.asarray(q, dtype=float), point)

    def _condition_at(self, q: np.ndarray, point: Point) -> float:
        _, jac_cam = self.model.pose_and_jacobian(q, "camera")
        sv = np.linalg.svd(self._task_jacobian(jac_cam, point), compute_uv=False)
        return _condition(sv)

    def _task_jacobian(self, jac_cam: np.ndarray, point: Point) -> np.ndarray:
        jac = jac_cam if point == "camera" else np.vstack([self.tip_jacobian(jac_cam), jac_cam[3:]])
        return jac[self._rows] * self._weights[:, None]

    def _damping_sq(self, sv: np.ndarray) -> float:
        # Exact inverse (eq. 11) while κ is below the slow-down threshold; beyond it the damping
        # grows smoothly (Nakamura–Maciejewski) to σ_max/κ_slowdown at the singularity itself.
        sigma_eps = sv[0] / self.control.singularity_slowdown
        sigma_min = sv[-1]
        if sigma_min >= sigma_eps:
            return 0.0
        return float((1.0 - (sigma_min / sigma_eps) ** 2) * sigma_eps**2)

    def _fit_tip(self, tip_jac: np.ndarray, qdot: np.ndarray) -> float:
        speed = float(np.linalg.norm(tip_jac @ qdot))
        return 1.0 if speed <= self.tip_speed_limit_mps else self.tip_speed_limit_mps / speed

    def _margin_speeds(self, q: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Largest speed each joint may have towards its upper and its lower margin."""
        room_hi = np.maximum(self.model.q_max - self.margin_rad - q, 0.0)
        room_lo = np.maximum(q - (self.model.q_min + self.margin_rad), 0.0)
        accel = self.model.max_accel
        up = np.minimum(room_hi / dt_s, np.sqrt(2.0 * accel * room_hi))
        down = np.minimum(room_lo / dt_s, np.sqrt(2.0 * accel * room_lo))
        return up, down

    def _accel_fraction(self, wanted: np.ndarray, dt_s: float) -> float:
        change = np.abs(wanted - self._prev)
        return _fit(change, self.model.max_accel * dt_s)


def _in_camera_axes(twist: Twist, cam_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    linear = np.asarray(twist.linear_mps, dtype=float)
    angular = np.asarray(twist.angular_rps, dtype=float)
    if twist.axes == "base":
        rot_t = cam_pose[:3, :3].T
        return rot_t @ linear, rot_t @ angular
    return linear, angular


def _condition(sv: np.ndarray) -> float:
    # ``sv`` holds min(rows, joints) values: for a 5-joint arm there is no sixth to read.
    return float(sv[0] / sv[-1]) if sv[-1] > _TINY * max(sv[0], 1.0) else np.inf


def _fit(magnitude: np.ndarray, bound: np.ndarray) -> float:
    """Largest factor in [0, 1] that brings every ``magnitude`` within its ``bound``."""
    over = magnitude > bound
    if not np.any(over):
        return 1.0
    return float(np.min(bound[over] / magnitude[over]))


def _fit_margin(qdot: np.ndarray, speeds: tuple[np.ndarray, np.ndarray]) -> float:
    up, down = speeds
    towards = np.where(qdot > 0.0, up, down)
    return _fit(np.abs(qdot), towards)
