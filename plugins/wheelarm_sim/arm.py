"""The simulated arm: true (perturbed) kinematics and a per-joint servo model."""

from __future__ import annotations

import math

import numpy as np

from wheelarm.geometry import make_pose, rpy_to_matrix
from wheelarm.kinematics import ArmModel
from wheelarm_sim.sim_config import SimConfig


def perturbed_model(nominal: ArmModel, sim: SimConfig, rng: np.random.Generator) -> ArmModel:
    """The arm as built: nominal DH and mounts plus seeded errors of the configured sizes."""
    err = sim.errors
    n = nominal.n

    def mount(name: str, sigma_m: float, sigma_rad: float) -> np.ndarray:
        delta = make_pose(rpy_to_matrix(rng.normal(0.0, sigma_rad, 3)), rng.normal(0.0, sigma_m, 3))
        return nominal.mounts[name] @ delta

    return ArmModel(
        a=nominal.a + rng.normal(0.0, err.link_length_m, n),
        alpha=nominal.alpha.copy(),
        d=nominal.d + rng.normal(0.0, err.link_length_m, n),
        theta_offset=nominal.theta_offset + rng.normal(0.0, err.joint_offset_rad, n),
        q_min=nominal.q_min.copy(),
        q_max=nominal.q_max.copy(),
        max_speed=nominal.max_speed.copy(),
        max_accel=nominal.max_accel.copy(),
        mounts={
            "flange": np.eye(4),
            "camera": mount("camera", err.camera_mount_m, err.camera_mount_rad),
            # The finger is a rigid rod; its mount is machined, so only a small offset.
            "finger": mount("finger", err.finger_mount_m, 0.0),
            "sonar": mount("sonar", err.sonar_mount_m, err.sonar_mount_rad),
        },
    )


class ServoArm:
    """Joint servos in velocity mode with lag, limits, backlash and quantised encoders.

    Like a real bus's watchdog, a velocity command expires ``sim.servo_watchdog_s`` after it
    was given: the servos then stop where they are, whatever the host is doing.

    ``motor`` is the servo output shaft (what the encoder measures), ``link`` the joint angle the
    link actually has after the gear backlash; the true kinematics use ``link``. The state is
    kept in plain floats: for five joints numpy's per-call overhead would dominate each step.
    """

    def __init__(self, model: ArmModel, sim: SimConfig, q0: np.ndarray) -> None:
        self.model = model
        self.n = model.n
        self.lag_s = sim.servo_lag_s
        self.backlash_rad = sim.backlash_rad
        self.tick_rad = 2.0 * np.pi / sim.encoder_ticks_per_rev
        self.watchdog_s = sim.servo_watchdog_s
        self._command_age_s = 0.0
        self.watchdog_trips = 0
        self.torque_on = True
        self._q_min = [float(v) for v in model.q_min]
        self._q_max = [float(v) for v in model.q_max]
        self._v_max = [float(v) for v in model.max_speed]
        self._a_max = [float(v) for v in model.max_accel]
        self._motor = [0.0] * self.n
        self._link = [0.0] * self.n
        self._goal = [0.0] * self.n
        self._vel = [0.0] * self.n
        self._cmd = [0.0] * self.n
        self.teleport(q0)

    @property
    def motor(self) -> np.ndarray:
        return np.array(self._motor)

    @property
    def link(self) -> np.ndarray:
        return np.array(self._link)

    @property
    def goal(self) -> np.ndarray:
        return np.array(self._goal)

    @property
    def velocity(self) -> np.ndarray:
        return np.array(self._vel)

    @property
    def command(self) -> np.ndarray:
        return np.array(self._cmd)

    @property
    def at_rest(self) -> bool:
        """True when nothing would change in a step (lets the world skip idle time)."""
        return not any(self._cmd) and not any(self._vel) and self._goal == self._motor

    def teleport(self, q: np.ndarray) -> None:
        q_list = [float(v) for v in np.asarray(q, dtype=float)]
        if len(q_list) != self.n:
            raise ValueError(f"expected {self.n} joint angles, got {len(q_list)}")
        q_list = [
            min(max(v, lo), hi) for v, lo, hi in zip(q_list, self._q_min, self._q_max, strict=True)
        ]
        self._motor = list(q_list)
        self._link = list(q_list)
        self._goal = list(q_list)
        self._vel = [0.0] * self.n
        self._cmd = [0.0] * self.n

    def set_command(self, qdot_rps: np.ndarray) -> None:
        if self.torque_on:
            self._cmd = [
                min(max(float(v), -vm), vm) for v, vm in zip(qdot_rps, self._v_max, strict=True)
            ]
            self._command_age_s = 0.0

    def set_goal(self, q: np.ndarray) -> None:
        """Position mode (a servo bus's goal registers): goal = clamped q, no velocity command."""
        q_list = [float(v) for v in np.asarray(q, dtype=float)]
        if len(q_list) != self.n:
            raise ValueError(f"expected {self.n} joint angles, got {len(q_list)}")
        if self.torque_on:
            self._cmd = [0.0] * self.n
            self._goal = [
                min(max(v, lo), hi)
                for v, lo, hi in zip(q_list, self._q_min, self._q_max, strict=True)
            ]

    def set_torque(self, on: bool) -> None:
        self.torque_on = on
        self.hold()

    def hold(self) -> None:
        """Stop at once where the motors are: goal = position, no velocity, no command."""
        self._cmd = [0.0] * self.n
        self._vel = [0.0] * self.n
        self._goal = list(self._motor)

    def step(self, dt_s: float) -> None:
        if not self.torque_on:
            return
        self._command_age_s += dt_s
        if self._command_age_s > self.watchdog_s + 1e-9 and any(self._cmd):
            # The host went quiet: stop where the motors are, as a tripped bus watchdog does.
            self.watchdog_trips += 1
            self._cmd = [0.0] * self.n
            self._goal = list(self._motor)
        tau = max(self.lag_s, dt_s)
        half = 0.5 * self.backlash_rad
        for i in range(self.n):
            lo, hi, v_max, a_max = self._q_min[i], self._q_max[i], self._v_max[i], self._a_max[i]
            goal = min(max(self._goal[i] + self._cmd[i] * dt_s, lo), hi)
            motor = self._motor[i]
            err = goal - motor
            # First-order lag, but never faster than a stop within the acceleration limit
            # allows, so the servo brakes into the goal instead of overshooting it.
            speed = min(abs(err) / tau, math.sqrt(2.0 * a_max * abs(err)), v_max)
            wanted = speed if err > 0 else -speed
            vel = self._vel[i]
            dv_max = a_max * dt_s
            vel += min(max(wanted - vel, -dv_max), dv_max)
            motor += vel * dt_s
            if motor <= lo or motor >= hi:
                motor = min(max(motor, lo), hi)
                vel = 0.0
            if abs(goal - motor) <= 1e-12 and self._cmd[i] == 0.0:
                motor, vel = goal, 0.0
            link = min(max(self._link[i], motor - half), motor + half)
            self._goal[i], self._motor[i], self._vel[i], self._link[i] = goal, motor, vel, link

    def encoder(self) -> np.ndarray:
        """Reported joint positions: the motor shaft angle rounded to encoder ticks."""
        return np.round(np.array(self._motor) / self.tick_rad) * self.tick_rad

    def encoder_velocity(self) -> np.ndarray:
        return np.array(self._vel)
